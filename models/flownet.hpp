#pragma once
// FlowNet: the frame-alignment network of paper section III-A. A ResNet-34 trunk on the
// 2-channel stack (I_t, I_{t-1}) of the alignment crop, two heads at 1/32: flow offsets and
// confidence. Conventions (cells, flow direction) are those of data/align_samples.hpp.

#include <cstdint>
#include <string>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/pimpl.h>

#include "core/config.hpp"
#include "models/resnet.hpp"

namespace airtrack::models {

struct FlowNetOptions {
  FlowNetOptions() { trunk.in_channels = 2; }
  /// The trunk: ResNet-34 by default, on 2 channels (I_t, I_{t-1}).
  ResNetOptions trunk;
  /// Channels of each head's 3x3 conv.
  std::int64_t head_channels = 256;
  /// The flow head predicts flow / flow_scale, so its raw outputs stay O(1) for flows of tens
  /// of pixels; forward returns pixels.
  double flow_scale = 16.0;
  /// Input normalisation applied inside forward. "fixed": (x - input_mean) / input_std, x in
  /// [0, 1]. "per_sample": each sample's stack standardised by its own mean and std (over both
  /// frames, so their relative brightness is kept), which makes the net invariant to exposure
  /// and haze contrast; a PyTorch probe on generated frames learned translation about twice as
  /// fast with it (see the issue 4 notes).
  std::string input_norm = "fixed";
  double input_mean = 0.5, input_std = 0.25;

  template <class V>
  void fields(V& v) {
    v("trunk", trunk);
    v("head_channels", head_channels, config::in_range<std::int64_t>(1, 4096));
    v("flow_scale", flow_scale, config::in_range(1e-3, 1e4));
    v("input_norm", input_norm, config::one_of({"fixed", "per_sample"}));
    v("input_mean", input_mean, config::in_range(-10.0, 10.0));
    v("input_std", input_std, config::in_range(1e-6, 10.0));
  }
};

struct FlowNetOutput {
  torch::Tensor flow;        ///< [N, 2, H/32, W/32] (dx, dy) px, frame t-1 -> t at cell centres
  torch::Tensor confidence;  ///< [N, 1, H/32, W/32] logits of the cell's flow being valid
};

/// Checkpoint keys: `trunk.*` (torchvision ResNet names), `flow_head.{0,2}.*`,
/// `confidence_head.{0,2}.*` (3x3 conv + ReLU + 1x1 conv each).
class FlowNetImpl : public torch::nn::Module {
 public:
  explicit FlowNetImpl(FlowNetOptions options = {});

  /// `x`: [N, 2, H, W] float in [0, 1], channel 0 = I_t, channel 1 = I_{t-1}, H and W multiples
  /// of 32. Returns flow and confidence logits at [N, *, H/32, W/32].
  FlowNetOutput forward(const torch::Tensor& x);

  FlowNetOptions options;
  ResNet trunk{nullptr};
  torch::nn::Sequential flow_head{nullptr}, confidence_head{nullptr};
};
TORCH_MODULE(FlowNet);

}  // namespace airtrack::models
