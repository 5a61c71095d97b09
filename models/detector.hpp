#pragma once
// The detector of paper section III-B: an HRNet backbone on the
// aligned pair (I_t, warped I_{t-1}) and a CenterNet / CenterTrack head with five maps at output
// stride 8. The same network serves as the full-frame primary and the crop secondary of the
// cascade (pipeline/cascade.hpp); they differ only in preset and input size.
//
// Output conventions (the target renderer must use the same, see models/decode.hpp): the map
// cell (x, y) covers input pixels [8x, 8x + 8) x [8y, 8y + 8); an object centred at c (input
// px) is the peak of cell floor(c / 8) with offset c / 8 - floor(c / 8); size, offset and track
// are in cells (input px / 8).

#include <cstdint>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/pimpl.h>

#include "core/config.hpp"
#include "models/hrnet.hpp"

namespace airtrack::models {

struct CenterHeadOptions {
  /// Channels of each head's 3x3 conv.
  std::int64_t head_channels = 64;
  /// Initial bias of the heatmap logits: sigmoid(-2.19) = 0.1, CenterNet's prior, so the focal
  /// loss starts stable with almost every cell negative.
  double heatmap_bias = -2.19;
  /// Initial bias of the log-distance map: log(1000 m). Starting at a typical range rather than
  /// 1 m keeps the L1 distance term from dominating the first steps.
  double distance_bias = 6.9;

  template <class V>
  void fields(V& v) {
    v("head_channels", head_channels, config::in_range<std::int64_t>(1, 4096));
    v("heatmap_bias", heatmap_bias, config::in_range(-20.0, 20.0));
    v("distance_bias", distance_bias, config::in_range(-20.0, 20.0));
  }
};

struct DetectorOptions {
  /// W18-small-v2 by default (the primary's); the secondary takes a wider preset.
  HRNetOptions backbone;
  CenterHeadOptions head;
  /// forward normalises (x - input_mean) / input_std, x in [0, 1].
  double input_mean = 0.5, input_std = 0.25;

  template <class V>
  void fields(V& v) {
    v("backbone", backbone);
    v("head", head);
    v("input_mean", input_mean, config::in_range(-10.0, 10.0));
    v("input_std", input_std, config::in_range(1e-6, 10.0));
  }
};

/// The five maps, each [N, C, ceil(H/8), ceil(W/8)] for an [N, 2, H, W] input; cell (x, y) at
/// output stride 8 (see the file comment).
struct DetectorOutput {
  torch::Tensor heatmap;       ///< [N, 1, h, w] centre logits (sigmoid = probability)
  torch::Tensor size;          ///< [N, 2, h, w] box (w, h) in cells (input px / 8)
  torch::Tensor offset;        ///< [N, 2, h, w] (x, y) sub-cell centre offset, cells, in [0, 1)
  torch::Tensor track;         ///< [N, 2, h, w] previous centre minus current centre, cells
  torch::Tensor log_distance;  ///< [N, 1, h, w] log of the range in metres
};

/// All backbone branches brought to stride 8 and concatenated: branch 0 (stride 4) by 2x2
/// average pooling with ceil_mode (ceil(H/4) -> ceil(H/8)), branch 1 as is, branches 2 and 3
/// (strides 16, 32) by nearest upsampling x2, x4 sliced to the stride-8 size.
/// Branch i: [N, C_i, H_i, W_i] -> [N, sum C_i, ceil(H/8), ceil(W/8)].
torch::Tensor features_at_stride8(const std::vector<torch::Tensor>& branches);

/// Five heads on the stride-8 features, each 3x3 conv (head_channels) + ReLU + 1x1 conv. The
/// 1x1 convs start with N(0, 0.01) weights and bias heatmap_bias (heatmap), distance_bias
/// (log distance) or 0 (the others).
/// Checkpoint keys: `heatmap.{0,2}`, `size.{0,2}`, `offset.{0,2}`, `track.{0,2}`,
/// `log_distance.{0,2}`.
class CenterHeadImpl : public torch::nn::Module {
 public:
  /// `in_channels`: the backbone's branch widths (HRNetImpl::out_channels()).
  CenterHeadImpl(const CenterHeadOptions& options, const std::vector<std::int64_t>& in_channels);

  /// `branches`: the backbone's outputs (strides 4, 8, ...).
  DetectorOutput forward(const std::vector<torch::Tensor>& branches);

  CenterHeadOptions options;
  torch::nn::Sequential heatmap{nullptr}, size{nullptr}, offset{nullptr}, track{nullptr},
      log_distance{nullptr};
};
TORCH_MODULE(CenterHead);

/// HRNet + CenterHead. Checkpoint keys: `backbone.*` (models/hrnet.hpp), `head.*`.
class DetectorImpl : public torch::nn::Module {
 public:
  /// Output stride of every map.
  static constexpr int kStride = 8;

  explicit DetectorImpl(const DetectorOptions& options = {});

  /// `x`: [N, 2, H, W] float in [0, 1], any H, W; channel 0 = I_t, channel 1 = I_{t-1} warped
  /// onto I_t. Maps at [N, C, ceil(H/8), ceil(W/8)].
  DetectorOutput forward(const torch::Tensor& x);

  DetectorOptions options;
  HRNet backbone{nullptr};
  CenterHead head{nullptr};
};
TORCH_MODULE(Detector);

}  // namespace airtrack::models
