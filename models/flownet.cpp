#include "models/flownet.hpp"

#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/conv.h>

namespace airtrack::models {

namespace nn = torch::nn;

namespace {

nn::Sequential make_head(std::int64_t in, std::int64_t mid, std::int64_t out) {
  return nn::Sequential(nn::Conv2d(nn::Conv2dOptions(in, mid, 3).padding(1)), nn::ReLU(),
                        nn::Conv2d(nn::Conv2dOptions(mid, out, 1)));
}

}  // namespace

FlowNetImpl::FlowNetImpl(FlowNetOptions o) : options(std::move(o)) {
  TORCH_CHECK(options.trunk.blocks.size() == 4,
              "FlowNet: the trunk needs 4 stages for output stride 32, got ",
              options.trunk.blocks.size());
  TORCH_CHECK(options.input_norm == "fixed" || options.input_norm == "per_sample",
              "FlowNet: input_norm must be fixed or per_sample, got ", options.input_norm);
  TORCH_CHECK(options.trunk.in_channels == 2,
              "FlowNet: the trunk takes the 2-channel stack (I_t, I_{t-1}), got in_channels ",
              options.trunk.in_channels);
  trunk = register_module("trunk", ResNet(options.trunk));
  const std::int64_t c = trunk->out_channels();
  flow_head = register_module("flow_head", make_head(c, options.head_channels, 2));
  confidence_head = register_module("confidence_head", make_head(c, options.head_channels, 1));
  // Start from "no motion" and "unsure": the last convs begin at zero output.
  for (auto* head : {&flow_head, &confidence_head}) {
    auto last = (*head)->ptr(2)->as<nn::Conv2d>();
    torch::NoGradGuard g;
    last->weight.mul_(0.01);
    last->bias.zero_();
  }
}

FlowNetOutput FlowNetImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == 2, "FlowNet: expected [N, 2, H, W], got ", x.sizes());
  TORCH_CHECK(x.size(2) % 32 == 0 && x.size(3) % 32 == 0,
              "FlowNet: H and W must be multiples of 32, got ", x.sizes());
  torch::Tensor normalised;
  if (options.input_norm == "per_sample") {
    const torch::Tensor mean = x.mean({1, 2, 3}, /*keepdim=*/true);
    // The floor keeps a blank (constant) stack finite; image stacks have std >> 1e-3.
    const torch::Tensor std =
        x.std({1, 2, 3}, /*unbiased=*/false, /*keepdim=*/true).clamp_min(1e-3);
    normalised = (x - mean) / std;
  } else {
    normalised = (x - options.input_mean) / options.input_std;
  }
  const torch::Tensor f = trunk(normalised);
  return {flow_head->forward(f) * options.flow_scale, confidence_head->forward(f)};
}

}  // namespace airtrack::models
