#include "models/batchnorm.hpp"

#include <cctype>
#include <map>
#include <memory>
#include <string>

#include <torch/torch.h>

#include "core/error.hpp"
#include "models/batchnorm_cpu.hpp"
#include "models/packed_conv.hpp"

namespace airtrack::models {

namespace {

bool all_digits(const std::string& s) {
  if (s.empty()) return false;
  for (char c : s)
    if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  return true;
}

/// The path of the conv whose output the batch norm at `path` normalises ("" when the name
/// follows neither rule).
std::string conv_path(const std::string& path) {
  const std::size_t dot = path.rfind('.');
  const std::string parent = dot == std::string::npos ? "" : path.substr(0, dot + 1);
  const std::string name = dot == std::string::npos ? path : path.substr(dot + 1);
  if (name.rfind("bn", 0) == 0 && all_digits(name.substr(2)))
    return parent + "conv" + name.substr(2);
  if (all_digits(name) && std::stoll(name) > 0)
    return parent + std::to_string(std::stoll(name) - 1);
  return "";
}

}  // namespace

FoldableBatchNorm2dImpl::FoldableBatchNorm2dImpl(const torch::nn::BatchNormOptions& options)
    : options(options) {
  FoldableBatchNorm2dImpl::reset();
}

void FoldableBatchNorm2dImpl::reset() {
  const std::int64_t c = options.num_features();
  packed_.reset();  // a clone packs its own convs
  if (options.affine()) {
    weight = register_parameter("weight", torch::empty({c}));
    bias = register_parameter("bias", torch::empty({c}));
  } else {
    weight = register_parameter("weight", torch::Tensor(), /*requires_grad=*/false);
    bias = register_parameter("bias", torch::Tensor(), /*requires_grad=*/false);
  }
  if (options.track_running_stats()) {
    running_mean = register_buffer("running_mean", torch::zeros({c}));
    running_var = register_buffer("running_var", torch::ones({c}));
    num_batches_tracked = register_buffer("num_batches_tracked", torch::tensor(0, torch::kLong));
  } else {
    running_mean = register_buffer("running_mean", torch::Tensor());
    running_var = register_buffer("running_var", torch::Tensor());
    num_batches_tracked = register_buffer("num_batches_tracked", torch::Tensor());
  }
  reset_parameters();
}

void FoldableBatchNorm2dImpl::reset_running_stats() {
  if (!options.track_running_stats()) return;
  torch::NoGradGuard no_grad;
  running_mean.zero_();
  running_var.fill_(1);
  num_batches_tracked.zero_();
}

void FoldableBatchNorm2dImpl::reset_parameters() {
  reset_running_stats();
  if (!options.affine()) return;
  torch::NoGradGuard no_grad;
  weight.fill_(1);
  bias.zero_();
}

void FoldableBatchNorm2dImpl::pretty_print(std::ostream& stream) const {
  stream << "airtrack::models::FoldableBatchNorm2d(" << options.num_features()
         << ", eps=" << options.eps() << ", affine=" << std::boolalpha << options.affine()
         << (folded_ ? ", folded" : "") << ")";
}

torch::Tensor FoldableBatchNorm2dImpl::forward(const torch::Tensor& x) {
  return normalise(x, {}, /*relu=*/false);
}

torch::Tensor FoldableBatchNorm2dImpl::forward_relu(const torch::Tensor& x,
                                                    const torch::Tensor& residual) {
  return normalise(x, residual, /*relu=*/true);
}

torch::Tensor FoldableBatchNorm2dImpl::forward_conv(torch::nn::Conv2dImpl& conv,
                                                    const torch::Tensor& x,
                                                    const torch::Tensor& residual, bool relu) {
  if (!folded_ || !packed_ || !PackedConv::applies(conv, x))
    return normalise(conv.forward(x), residual, relu);
  if (!residual.defined()) return packed_->run(conv, x, relu);
  return normalise(packed_->run(conv, x, /*relu=*/false), residual, relu);
}

torch::Tensor FoldableBatchNorm2dImpl::normalise(const torch::Tensor& x,
                                                 const torch::Tensor& residual, bool relu) {
  TORCH_CHECK(x.dim() == 4, "FoldableBatchNorm2d: expected a 4-D input, got ", x.sizes());
  // Eval mode on the CPU without gradients (validation during training; inference unfolded):
  // the running statistics' affine map, add and ReLU in one pass. Once folded, a residual's add
  // and ReLU are that pass with the identity map (one pass instead of ATen's two).
  if (!folded_ && !is_training() && options.track_running_stats() &&
      affine_act_cpu_applies(x, residual)) {
    torch::Tensor scale = (running_var.to(torch::kDouble) + options.eps()).rsqrt();
    if (options.affine()) scale = scale * weight.to(torch::kDouble);
    torch::Tensor shift = -running_mean.to(torch::kDouble) * scale;
    if (options.affine()) shift = shift + bias.to(torch::kDouble);
    return affine_act_cpu(x, scale.to(torch::kFloat), shift.to(torch::kFloat), residual, relu);
  }
  torch::Tensor y;
  if (folded_) {
    if (residual.defined() && affine_act_cpu_applies(x, residual)) {
      const std::int64_t c = x.size(1);
      return affine_act_cpu(x, torch::ones({c}), torch::zeros({c}), residual, relu);
    }
    y = x;
  } else {
    // As torch::nn::BatchNorm2d: the momentum, or a cumulative average when it is unset.
    double factor = options.momentum() ? *options.momentum() : 0.0;
    if (is_training() && options.track_running_stats()) {
      num_batches_tracked += 1;
      if (!options.momentum()) factor = 1.0 / num_batches_tracked.item<double>();
      if (batch_norm_act_cpu_applies(x, residual, weight, bias, running_mean, running_var))
        return batch_norm_act_cpu(x, weight, bias, residual, running_mean, running_var, factor,
                                  options.eps(), relu);
    }
    y = torch::batch_norm(x, weight, bias, running_mean, running_var,
                          is_training() || !options.track_running_stats(), factor, options.eps(),
                          at::globalContext().userEnabledCuDNN());
  }
  if (residual.defined()) y = y + residual;
  return relu ? torch::relu(y) : y;
}

void FoldableBatchNorm2dImpl::fold_into(torch::nn::Conv2dImpl& conv) {
  if (is_training()) usage_error("fold_into: batch norm folding needs eval mode");
  if (folded_) usage_error("fold_into: this batch norm is already folded");
  if (conv.options.out_channels() != options.num_features())
    usage_error("fold_into: a conv with " + std::to_string(conv.options.out_channels()) +
                " output channels cannot take a batch norm over " +
                std::to_string(options.num_features()));
  torch::NoGradGuard no_grad;
  if (!options.track_running_stats())
    usage_error("fold_into: a batch norm without running statistics cannot be folded");
  const torch::Tensor mean = running_mean.to(torch::kDouble);
  torch::Tensor scale = (running_var.to(torch::kDouble) + options.eps()).rsqrt();
  if (options.affine()) scale = scale * weight.to(torch::kDouble);
  torch::Tensor shift = -mean * scale;
  if (options.affine()) shift = shift + bias.to(torch::kDouble);
  if (conv.bias.defined()) shift = shift + conv.bias.to(torch::kDouble) * scale;
  // In place, so the weight keeps its memory format (channels-last stays channels-last).
  conv.weight.mul_(scale.to(conv.weight.dtype()).view({-1, 1, 1, 1}));
  // Not re-registered (a module cannot replace a registered parameter): the conv's forward
  // reads its `bias` member, which is all inference needs.
  conv.bias = shift.to(conv.weight.dtype());
  folded_ = true;
  packed_ = std::make_shared<PackedConv>();
}

torch::Tensor forward_sequential(torch::nn::Sequential& seq, const torch::Tensor& x) {
  const std::size_t n = seq->size();
  if (n == 2 || n == 3) {
    auto* conv = seq[0]->as<torch::nn::Conv2dImpl>();
    auto* bn = seq[1]->as<FoldableBatchNorm2dImpl>();
    const bool relu = n == 3 && seq[2]->as<torch::nn::ReLUImpl>() != nullptr;
    if (conv && bn && (n == 2 || relu)) return bn->forward_conv(*conv, x, {}, relu);
  }
  return seq->forward(x);
}

int fold_batchnorm(torch::nn::Module& module) {
  if (module.is_training()) usage_error("fold_batchnorm: the module must be in eval mode");
  std::map<std::string, std::shared_ptr<torch::nn::Module>> by_path;
  for (const auto& item : module.named_modules("", /*include_self=*/false))
    by_path[item.key()] = item.value();
  int folded = 0;
  for (const auto& [path, m] : by_path) {
    auto* bn = m->as<FoldableBatchNorm2dImpl>();
    if (!bn || bn->folded()) continue;
    const std::string conv = conv_path(path);
    const auto it = by_path.find(conv);
    torch::nn::Conv2dImpl* c =
        it == by_path.end() ? nullptr : it->second->as<torch::nn::Conv2dImpl>();
    if (!c)
      usage_error("fold_batchnorm: batch norm '" + path + "' has no conv before it (expected '" +
                  (conv.empty() ? std::string("convK or the previous Sequential entry") : conv) +
                  "')");
    bn->fold_into(*c);
    ++folded;
  }
  return folded;
}

}  // namespace airtrack::models
