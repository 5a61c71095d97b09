#pragma once
// FlowNet: the frame-alignment network of paper section III-A: a ResNet-34 on the pair
// (I_t, I_{t-1}) of the alignment crop, two heads at 1/32: flow offsets and confidence.
// Conventions (cells, flow direction) are those of data/align_samples.hpp.
//
// Two ways of matching the frames (`matching`):
// - "stack" (the paper's): the whole ResNet-34 runs on the 2-channel stack and the heads
//   regress the flow. It has to learn correlation from scratch; on this CPU's budgets it does
//   not get off the ground (at the default preset it stays at identity).
// - "correlation" (ours, the presets'): the ResNet-34's stem and first two stages run on each
//   frame alone with shared weights (1/8 scale), a local cost volume compares them (cosine of
//   the features over +-max_displacement cells, as in PWC-Net), a soft-argmax over it gives a
//   flow per 1/8 cell, averaged to 1/32; the last two stages run on (cost volume, prev features)
//   and their flow head adds a residual, the confidence head reads the match quality. The
//   soft-argmax gives a usable flow from the first steps, so training starts near the answer.
//   Inputs are normalised by local contrast (each frame's box mean and std over
//   contrast_window px), which lifts the faint texture of hazy sky and terrain.

#include <cstdint>
#include <string>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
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
  /// fast with it.
  /// "local": each frame minus its box mean over contrast_window px, over the box std (local
  /// contrast normalisation: invariant to exposure, haze and vignetting).
  std::string input_norm = "fixed";
  double input_mean = 0.5, input_std = 0.25;
  std::int64_t contrast_window = 31;
  /// "stack" or "correlation" (see the top of this file).
  std::string matching = "stack";
  /// correlation: search radius in 1/8 cells (+-4 = +-32 px), channels of the matched features,
  /// and the softmax temperature applied to the cosines.
  std::int64_t max_displacement = 4;
  std::int64_t feature_channels = 64;
  double temperature = 20.0;

  template <class V>
  void fields(V& v) {
    v("trunk", trunk);
    v("head_channels", head_channels, config::in_range<std::int64_t>(1, 4096));
    v("flow_scale", flow_scale, config::in_range(1e-3, 1e4));
    v("input_norm", input_norm, config::one_of({"fixed", "per_sample", "local"}));
    v("input_mean", input_mean, config::in_range(-10.0, 10.0));
    v("input_std", input_std, config::in_range(1e-6, 10.0));
    v("contrast_window", contrast_window, config::in_range<std::int64_t>(3, 255));
    v("matching", matching, config::one_of({"stack", "correlation"}));
    v("max_displacement", max_displacement, config::in_range<std::int64_t>(1, 16));
    v("feature_channels", feature_channels, config::in_range<std::int64_t>(1, 1024));
    v("temperature", temperature, config::in_range(1e-3, 1e4));
  }
};

struct FlowNetOutput {
  torch::Tensor flow;        ///< [N, 2, H/32, W/32] (dx, dy) px, frame t-1 -> t at cell centres
  torch::Tensor confidence;  ///< [N, 1, H/32, W/32] logits of the cell's flow being valid
};

/// Checkpoint keys, "stack": `trunk.*` (torchvision ResNet names); "correlation": `trunk.*`
/// (the ResNet's stem, layer1, layer2 only), `projection.*` (1x1 conv), `post.{0,1}.*` (layer3,
/// layer4 as BasicBlock Sequentials); both: `flow_head.{0,2}.*`, `confidence_head.{0,2}.*`
/// (3x3 conv + ReLU + 1x1 conv each).
class FlowNetImpl : public torch::nn::Module {
 public:
  explicit FlowNetImpl(FlowNetOptions options = {});

  /// `x`: [N, 2, H, W] float in [0, 1], channel 0 = I_t, channel 1 = I_{t-1}, H and W multiples
  /// of 32. Returns flow and confidence logits at [N, *, H/32, W/32].
  FlowNetOutput forward(const torch::Tensor& x);

  /// Whether a frame's matching features depend on that frame alone (correlation matching,
  /// input_norm fixed or local), so that frame t's can serve again as frame t+1's previous ones.
  bool has_frame_features() const;
  /// With has_frame_features(): one frame's matching features [N, C, H/8, W/8] from [N, 1, H, W]
  /// in [0, 1], the features forward computes for each frame of the stack.
  torch::Tensor frame_features(const torch::Tensor& frame);
  /// The rest of forward from frame_features of I_{t-1} (`prev`) and I_t (`cur`):
  /// forward(stack(I_t, I_{t-1})) == forward_features(frame_features(I_{t-1}),
  /// frame_features(I_t)).
  FlowNetOutput forward_features(const torch::Tensor& prev, const torch::Tensor& cur);

  /// correlation: the cost volume [N, (2d+1)^2, h, w] of two feature maps [N, C, h, w]:
  /// channel (dy + d) (2d + 1) + (dx + d) = sum over c of channel_mean[0, c] prev(p)
  /// cur(p + (dx, dy)) (channel_mean = 1 / C: the mean over channels), zero outside cur.
  /// Without gradients on the CPU (and not tracing): models/correlation.hpp's one-pass kernel;
  /// else cost_volume_aten.
  static torch::Tensor cost_volume(const torch::Tensor& prev, const torch::Tensor& cur,
                                   std::int64_t d, const torch::Tensor& channel_mean);
  /// The same in ATen operators, one product and one 1x1 conv per displacement: differentiable,
  /// traceable, on any device.
  static torch::Tensor cost_volume_aten(const torch::Tensor& prev, const torch::Tensor& cur,
                                        std::int64_t d, const torch::Tensor& channel_mean);

  FlowNetOptions options;
  ResNet trunk{nullptr};  ///< stack: the ResNet-34; correlation: its stem + 2 stages
  torch::nn::Conv2d projection{nullptr};
  torch::nn::ModuleList post{nullptr};  ///< correlation: stages 3 and 4 (Sequentials)
  torch::nn::Sequential flow_head{nullptr}, confidence_head{nullptr};

 private:
  torch::Tensor normalise(const torch::Tensor& x) const;
  /// Unit-RMS features over channels (the broadcast over channels is a 1x1 conv with a ones
  /// weight, which every ONNX runtime reads).
  torch::Tensor match_features(const torch::Tensor& frame);
  torch::Tensor ones_, channel_mean_, displacements_;
};
TORCH_MODULE(FlowNet);

}  // namespace airtrack::models
