#include "models/packed_conv.hpp"

#include <algorithm>
#include <atomic>
#include <string>

#include <ATen/autocast_mode.h>
#include <ATen/core/dispatch/Dispatcher.h>
#include <ATen/core/stack.h>
#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/torch.h>

namespace airtrack::models {

namespace {

std::atomic<bool> enabled{true};
std::atomic<std::int64_t> packs{0};

c10::OperatorHandle op(const char* name) {
  return c10::Dispatcher::singleton().findSchemaOrThrow(name, "");
}

std::vector<std::int64_t> vec(const torch::ExpandingArray<2>& a) { return {a->begin(), a->end()}; }

}  // namespace

void set_packed_conv_cpu_enabled(bool on) { enabled = on; }
std::int64_t packed_conv_cpu_packs() { return packs; }

bool PackedConv::applies(const torch::nn::Conv2dImpl& conv, const torch::Tensor& x) {
  const auto& o = conv.options;
  const torch::Tensor& w = conv.weight;
  // The prepacked operators have no autocast rule: under autocast they would run in x's dtype
  // what ATen's conv2d runs in the autocast dtype (fp32 weights and input: the whole network).
  if (at::autocast::is_cpu_enabled() && x.scalar_type() != at::autocast::get_autocast_cpu_dtype())
    return false;
  return enabled && !torch::GradMode::is_enabled() && !torch::jit::tracer::isTracing() &&
         x.defined() && x.device().is_cpu() && x.dim() == 4 && w.defined() && w.device().is_cpu() &&
         x.scalar_type() == w.scalar_type() &&
         (x.scalar_type() == torch::kFloat || x.scalar_type() == torch::kBFloat16) &&
         x.is_contiguous(torch::MemoryFormat::ChannelsLast) && conv.bias.defined() &&
         conv.bias.scalar_type() == w.scalar_type() &&
         c10::get_if<torch::enumtype::kZeros>(&o.padding_mode()) != nullptr &&
         c10::get_if<torch::ExpandingArray<2>>(&o.padding()) != nullptr;
}

torch::Tensor PackedConv::run(const torch::nn::Conv2dImpl& conv, const torch::Tensor& x,
                              bool relu) {
  TORCH_CHECK(applies(conv, x), "PackedConv::run: an input it does not take (", x.sizes(), ", ",
              x.scalar_type(), ")");
  const torch::Tensor &w = conv.weight, &b = conv.bias;
  const std::vector<std::int64_t> sizes = x.sizes().vec();
  c10::IValue context;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto current = [&](const Entry& e) {
      return e.weight.data_ptr() == w.data_ptr() && e.weight_version == w._version() &&
             e.bias.data_ptr() == b.data_ptr() && e.bias_version == b._version();
    };
    for (const Entry& e : entries_) {
      if (e.input_sizes == sizes && e.relu == relu && current(e)) {
        context = e.context;
        break;
      }
    }
    if (context.isNone()) {
      // Primitives of an older weight or bias can never be used again: let them go.
      entries_.erase(std::remove_if(entries_.begin(), entries_.end(),
                                    [&](const Entry& e) { return !current(e); }),
                     entries_.end());
      const auto& o = conv.options;
      static const c10::OperatorHandle prepack = op("mkldnn_prepacked::conv2d_prepack");
      torch::jit::Stack stack{w.contiguous(torch::MemoryFormat::ChannelsLast),
                              b,
                              vec(o.stride()),
                              vec(c10::get<torch::ExpandingArray<2>>(o.padding())),
                              vec(o.dilation()),
                              o.groups(),
                              sizes,
                              std::string(relu ? "relu" : "none")};
      prepack.callBoxed(&stack);
      ++packs;
      context = stack.at(0);
      if (entries_.size() == kMaxEntries) entries_.erase(entries_.begin());
      // detach(): aliases of the current tensors, not of the members (a later set_data on the
      // conv's weight must not change what this entry holds).
      entries_.push_back(
          Entry{sizes, relu, w.detach(), b.detach(), w._version(), b._version(), context});
    }
  }
  static const c10::OperatorHandle run_op = op("mkldnn_prepacked::conv2d_run");
  torch::jit::Stack stack{x, context};
  run_op.callBoxed(&stack);
  return stack.at(0).toTensor();
}

}  // namespace airtrack::models
