#include "models/flownet.hpp"

#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/nn/functional/conv.h>
#include <torch/nn/functional/padding.h>
#include <torch/nn/init.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/conv.h>

#include "models/correlation.hpp"
#include "models/cpu_kernels.hpp"

namespace airtrack::models {

namespace nn = torch::nn;

namespace {

nn::Sequential make_head(std::int64_t in, std::int64_t mid, std::int64_t out) {
  return nn::Sequential(nn::Conv2d(nn::Conv2dOptions(in, mid, 3).padding(1)), nn::ReLU(),
                        nn::Conv2d(nn::Conv2dOptions(mid, out, 1)));
}

/// Box mean over k x k px, the divisor the number of pixels inside the image (separable).
/// Inference on the CPU: models/cpu_kernels.hpp's running sums. Else each pass pools image rows
/// as channels ([N, C H, 1, W], then the transpose): ATen runs avg_pool2d in parallel over
/// channels, and a frame is one channel. The same values as pooling [N, C, H, W] directly,
/// which tracing keeps (the exported graphs).
torch::Tensor box_mean(const torch::Tensor& x, std::int64_t k) {
  const std::int64_t p = k / 2;
  if (x.device().is_cpu() && x.scalar_type() == torch::kFloat && !torch::GradMode::is_enabled() &&
      !torch::jit::tracer::isTracing())
    return box_mean_cpu(x, k);
  if (torch::jit::tracer::isTracing()) {
    const torch::Tensor r = torch::avg_pool2d(x, {1, k}, {1, 1}, {0, p}, false, false);
    return torch::avg_pool2d(r, {k, 1}, {1, 1}, {p, 0}, false, false);
  }
  const std::int64_t n = x.size(0), c = x.size(1), h = x.size(2), w = x.size(3);
  auto pool_rows = [&](const torch::Tensor& rows) {  // [N, C R, 1, L]: along L
    return torch::avg_pool2d(rows, {1, k}, {1, 1}, {0, p}, false, false);
  };
  const torch::Tensor r = pool_rows(x.reshape({n, c * h, 1, w})).reshape({n, c, h, w});
  const torch::Tensor t = r.transpose(2, 3).contiguous().reshape({n, c * w, 1, h});
  return pool_rows(t).reshape({n, c, w, h}).transpose(2, 3).contiguous();
}

void check_cost_volume(const torch::Tensor& prev, const torch::Tensor& cur,
                       const torch::Tensor& channel_mean) {
  TORCH_CHECK(prev.sizes() == cur.sizes() && prev.dim() == 4, "FlowNet: cost volume of ",
              prev.sizes(), " and ", cur.sizes());
  TORCH_CHECK(channel_mean.dim() == 4 && channel_mean.size(1) == prev.size(1),
              "FlowNet: cost volume: channel_mean ", channel_mean.sizes(), " for ", prev.sizes());
}

/// Inference on the CPU (no gradients, not tracing) of fp32 or bf16 maps: the CPU kernel of
/// models/correlation.hpp.
bool correlation_kernel_applies(const torch::Tensor& prev, const torch::Tensor& cur) {
  const auto t = prev.scalar_type();
  return prev.device().is_cpu() && cur.device().is_cpu() && !torch::GradMode::is_enabled() &&
         !torch::jit::tracer::isTracing() && cur.scalar_type() == t &&
         (t == torch::kFloat || t == torch::kBFloat16);
}

}  // namespace

FlowNetImpl::FlowNetImpl(FlowNetOptions o) : options(std::move(o)) {
  TORCH_CHECK(options.trunk.blocks.size() == 4,
              "FlowNet: the trunk needs 4 stages for output stride 32, got ",
              options.trunk.blocks.size());
  TORCH_CHECK(options.input_norm == "fixed" || options.input_norm == "per_sample" ||
                  options.input_norm == "local",
              "FlowNet: input_norm must be fixed, per_sample or local, got ", options.input_norm);
  TORCH_CHECK(options.matching == "stack" || options.matching == "correlation",
              "FlowNet: matching must be stack or correlation, got ", options.matching);
  TORCH_CHECK(options.contrast_window % 2 == 1, "FlowNet: contrast_window must be odd, got ",
              options.contrast_window);
  TORCH_CHECK(options.trunk.in_channels == 2,
              "FlowNet: the trunk takes the 2-channel stack (I_t, I_{t-1}), got in_channels ",
              options.trunk.in_channels);
  std::int64_t c = 0;
  if (options.matching == "stack") {
    trunk = register_module("trunk", ResNet(options.trunk));
    c = trunk->out_channels();
  } else {
    const ResNetOptions& t = options.trunk;
    ResNetOptions front;
    front.in_channels = 1;
    front.blocks = {t.blocks[0], t.blocks[1]};
    front.widths = {t.widths[0], t.widths[1]};
    front.stem_channels = t.stem_channels;
    trunk = register_module("trunk", ResNet(front));
    projection = register_module(
        "projection", nn::Conv2d(nn::Conv2dOptions(t.widths[1], options.feature_channels, 1)));
    const std::int64_t d = options.max_displacement, k = (2 * d + 1) * (2 * d + 1);
    post = register_module(
        "post",
        nn::ModuleList(resnet_stage(k + options.feature_channels, t.widths[2], t.blocks[2], 2),
                       resnet_stage(t.widths[2], t.widths[3], t.blocks[3], 2)));
    for (auto& m : post->modules(/*include_self=*/false))
      if (auto* conv = m->as<nn::Conv2d>())
        nn::init::kaiming_normal_(conv->weight, 0.0, torch::kFanOut, torch::kReLU);
    c = t.widths[3];
    // Constants of the forward as buffers, so they follow .to(device) and the tracer sees them
    // as weights: ones [C, 1, 1, 1] (broadcast over channels), 1 / C [1, C, 1, 1] (mean over
    // channels) and the displacement (dx, dy) px of each cost-volume channel [2, K, 1, 1] (the
    // soft-argmax). All three are 1x1 convs, which every ONNX runtime reads.
    const std::int64_t fc = options.feature_channels;
    ones_ = register_buffer("ones", torch::ones({fc, 1, 1, 1}));
    channel_mean_ = register_buffer("channel_mean", torch::full({1, fc, 1, 1}, 1.0 / double(fc)));
    torch::Tensor disp = torch::zeros({2, k, 1, 1});
    for (std::int64_t dy = -d; dy <= d; ++dy)
      for (std::int64_t dx = -d; dx <= d; ++dx) {
        const std::int64_t i = (dy + d) * (2 * d + 1) + (dx + d);
        disp[0][i][0][0] = double(8 * dx);
        disp[1][i][0][0] = double(8 * dy);
      }
    displacements_ = register_buffer("displacements", disp);
  }
  flow_head = register_module("flow_head", make_head(c, options.head_channels, 2));
  confidence_head = register_module("confidence_head", make_head(c, options.head_channels, 1));
  // Start from "no motion" (stack) or "the soft-argmax's flow" (correlation), and "unsure": the
  // last convs begin at (near) zero output.
  for (auto* head : {&flow_head, &confidence_head}) {
    auto last = (*head)->ptr(2)->as<nn::Conv2d>();
    torch::NoGradGuard g;
    last->weight.mul_(0.01);
    last->bias.zero_();
  }
}

torch::Tensor FlowNetImpl::normalise(const torch::Tensor& x) const {
  if (options.input_norm == "per_sample") {
    const torch::Tensor mean = x.mean({1, 2, 3}, /*keepdim=*/true);
    // The floor keeps a blank (constant) stack finite; image stacks have std >> 1e-3.
    const torch::Tensor std =
        x.std({1, 2, 3}, /*unbiased=*/false, /*keepdim=*/true).clamp_min(1e-3);
    return (x - mean) / std;
  }
  if (options.input_norm == "local") {
    // Per channel (frame): (x - box mean) / sqrt(box variance + eps); eps = (1 / 255)^2, one
    // grey level, so flat regions stay near zero rather than amplified noise.
    const torch::Tensor centred = x - box_mean(x, options.contrast_window);
    const torch::Tensor var = box_mean(centred * centred, options.contrast_window);
    return centred / (var + 1.0 / (255.0 * 255.0)).sqrt();
  }
  return (x - options.input_mean) / options.input_std;
}

torch::Tensor FlowNetImpl::match_features(const torch::Tensor& frame) {
  const torch::Tensor f = projection(trunk(frame));
  if (unit_rms_cpu_applies(f)) return unit_rms_cpu(f, 1e-6);  // inference: one pass
  const torch::Tensor rms = (torch::conv2d(f * f, channel_mean_) + 1e-6).sqrt();
  return f / torch::conv2d(rms, ones_);
}

torch::Tensor FlowNetImpl::cost_volume(const torch::Tensor& prev, const torch::Tensor& cur,
                                       std::int64_t d, const torch::Tensor& channel_mean) {
  // Inference on the CPU: the one-pass kernel; gradients, tracing and other devices: ATen.
  if (correlation_kernel_applies(prev, cur)) {
    check_cost_volume(prev, cur, channel_mean);
    return correlation_cpu(prev, cur, d, channel_mean.flatten()).cost;
  }
  return cost_volume_aten(prev, cur, d, channel_mean);
}

torch::Tensor FlowNetImpl::cost_volume_aten(const torch::Tensor& prev, const torch::Tensor& cur,
                                            std::int64_t d, const torch::Tensor& channel_mean) {
  check_cost_volume(prev, cur, channel_mean);
  const std::int64_t h = prev.size(2), w = prev.size(3);
  const torch::Tensor padded = torch::constant_pad_nd(cur, {d, d, d, d}, 0.0);
  std::vector<torch::Tensor> costs;
  costs.reserve((2 * d + 1) * (2 * d + 1));
  for (std::int64_t dy = 0; dy <= 2 * d; ++dy)
    for (std::int64_t dx = 0; dx <= 2 * d; ++dx)
      costs.push_back(
          torch::conv2d(prev * padded.slice(2, dy, dy + h).slice(3, dx, dx + w), channel_mean));
  return torch::cat(costs, 1);
}

FlowNetOutput FlowNetImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == 2, "FlowNet: expected [N, 2, H, W], got ", x.sizes());
  TORCH_CHECK(x.size(2) % 32 == 0 && x.size(3) % 32 == 0,
              "FlowNet: H and W must be multiples of 32, got ", x.sizes());
  if (options.matching == "stack") {
    const torch::Tensor f = trunk(normalise(x));
    return {flow_head->forward(f) * options.flow_scale, confidence_head->forward(f)};
  }
  // Each frame alone through the shared trunk (two calls, not one batch of 2N: the exported
  // graph then needs no batch slicing).
  if (has_frame_features())
    return forward_features(frame_features(x.slice(1, 1, 2)), frame_features(x.slice(1, 0, 1)));
  const torch::Tensor normalised = normalise(x);  // per_sample: over both frames
  return forward_features(match_features(normalised.slice(1, 1, 2)),
                          match_features(normalised.slice(1, 0, 1)));
}

bool FlowNetImpl::has_frame_features() const {
  return options.matching == "correlation" && options.input_norm != "per_sample";
}

torch::Tensor FlowNetImpl::frame_features(const torch::Tensor& frame) {
  TORCH_CHECK(has_frame_features(),
              "FlowNet: frame features need correlation matching and input_norm fixed or local");
  TORCH_CHECK(frame.dim() == 4 && frame.size(1) == 1, "FlowNet: expected [N, 1, H, W], got ",
              frame.sizes());
  return match_features(normalise(frame));  // fixed and local normalise each channel alone
}

FlowNetOutput FlowNetImpl::forward_features(const torch::Tensor& prev, const torch::Tensor& cur) {
  // Soft-argmax: the expected displacement under softmax(temperature x cosine), per 1/8 cell;
  // the mean of the 4 x 4 of them in each 1/32 cell is the base flow. Inference on the CPU:
  // the cost volume and the soft-argmax in one kernel (models/correlation.hpp), in fp32 whatever
  // the maps' dtype; else ATen (as cost_volume).
  torch::Tensor cost, expected;
  if (correlation_kernel_applies(prev, cur)) {
    check_cost_volume(prev, cur, channel_mean_);
    Correlation c = correlation_cpu(prev, cur, options.max_displacement, channel_mean_.flatten(),
                                    displacements_.flatten(1), options.temperature);
    cost = std::move(c.cost);
    expected = std::move(c.expected);
  } else {
    cost = cost_volume(prev, cur, options.max_displacement, channel_mean_);
    expected = torch::conv2d(torch::softmax(cost * options.temperature, 1), displacements_);
  }
  const torch::Tensor base = torch::avg_pool2d(expected, {4, 4}, {4, 4});
  torch::Tensor g = torch::cat({cost, prev}, 1);
  for (const auto& stage : *post) g = stage->as<nn::Sequential>()->forward(g);
  return {base + flow_head->forward(g) * options.flow_scale, confidence_head->forward(g)};
}

}  // namespace airtrack::models
