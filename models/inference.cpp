#include "models/inference.hpp"

#include <torch/torch.h>

#include "models/batchnorm.hpp"

namespace airtrack::models {

Inference Inference::resolve(const InferenceConfig& config, c10::Device device,
                             const std::string& field) {
  return Inference(device, resolve_precision(config.precision, device, field + ".precision"),
                   config.channels_last, config.fold_batchnorm);
}

std::string Inference::describe() const {
  return precision_name(precision) + (channels_last ? ", channels-last" : ", NCHW") +
         (fold_batchnorm ? ", BN folded" : "") + " on " + device.str();
}

torch::Tensor channels_last(const torch::Tensor& t) {
  if (t.dim() != 4 || t.suggest_memory_format() == at::MemoryFormat::ChannelsLast) return t;
  return torch::empty(t.sizes(), t.options().memory_format(at::MemoryFormat::ChannelsLast))
      .copy_(t);
}

void to_channels_last(torch::nn::Module& module) {
  for (torch::Tensor& t : module.parameters())
    if (t.dim() == 4) t.set_data(channels_last(t.data()));
  for (torch::Tensor& t : module.buffers())
    if (t.dim() == 4) t.set_data(channels_last(t.data()));
}

void prepare(torch::nn::Module& module, const Inference& inference) {
  module.to(inference.device);
  if (inference.channels_last) to_channels_last(module);
  module.eval();
  if (inference.fold_batchnorm) fold_batchnorm(module);
  if (inference.precision == Precision::kFp32) return;
  // Autocast casts each conv's and linear's fp32 weights to the low precision on every forward
  // (its cast cache lasts one autocast region: one infer call; FlowNet's layer3 and layer4 are
  // 5M weights a pass); cast once here, to the same values.
  const torch::Dtype low =
      inference.precision == Precision::kBf16 ? torch::kBFloat16 : torch::kHalf;
  torch::NoGradGuard no_grad;
  for (const auto& m : module.modules(/*include_self=*/true)) {
    std::vector<torch::Tensor*> weights;
    if (auto* conv = m->as<torch::nn::Conv2dImpl>()) weights = {&conv->weight, &conv->bias};
    if (auto* linear = m->as<torch::nn::LinearImpl>()) weights = {&linear->weight, &linear->bias};
    for (torch::Tensor* t : weights)
      if (t->defined() && t->is_floating_point()) t->set_data(t->data().to(low));
  }
}

torch::Tensor prepare_input(const torch::Tensor& x, const Inference& inference) {
  const torch::Tensor on = x.to(inference.device);
  if (!inference.channels_last || on.dim() != 4) return on;
  return channels_last(on);
}

torch::Tensor to_float(const torch::Tensor& t) {
  if (!t.defined()) return t;
  return t.to(torch::kFloat).contiguous();
}

DetectorOutput to_float(DetectorOutput o) {
  return {to_float(o.heatmap), to_float(o.size), to_float(o.offset), to_float(o.track),
          to_float(o.log_distance)};
}

FlowNetOutput to_float(FlowNetOutput o) { return {to_float(o.flow), to_float(o.confidence)}; }

}  // namespace airtrack::models
