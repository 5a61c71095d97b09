#pragma once
// The detector losses of paper III-B:
//   L_total = w1 L_h + w2 L_size + w3 L_off + w4 L_track + w5 L_dist,
// L_h CenterNet's penalty-reduced focal loss (alpha 2, beta 4) normalised by the positives of the
// batch, the other four L1 at the objects' centre cells normalised by the masked slots (CenterNet
// RegL1Loss). Computed in fp32 whatever the input dtype. Targets are in output cells as
// data/det_targets.hpp renders them; all tensors on one device.

#include <torch/types.h>

#include "core/config.hpp"

namespace airtrack::losses {

/// The weights w1..w5 (paper III-B).
struct DetLossConfig {
  double heatmap = 1, size = 0.1, offset = 1, track = 1, distance = 0.1;

  template <class V>
  void fields(V& v) {
    v("heatmap", heatmap, config::in_range(0.0, 1e6));
    v("size", size, config::in_range(0.0, 1e6));
    v("offset", offset, config::in_range(0.0, 1e6));
    v("track", track, config::in_range(0.0, 1e6));
    v("distance", distance, config::in_range(0.0, 1e6));
  }
};

/// Penalty-reduced focal loss, scalar. `logits`: [N, 1, h, w]; `target`: [N, 1, h, w] in
/// [0, 1], exactly 1 at object centres (the positives). With p = sigmoid(logits), log p and
/// log(1 - p) by logsigmoid and NOT clamped (CenterNet's clamp of p to [1e-4, 1 - 1e-4] zeroes
/// the gradient of saturated cells, a trap a warm restart can fall into; see det_loss.cpp):
///   -( sum_pos (1 - p)^2 log p + sum_neg (1 - target)^4 p^2 log(1 - p) ) / max(num_pos, 1),
/// num_pos counted over the whole batch (CenterNet), so a batch without objects is the plain
/// negative sum.
torch::Tensor focal_loss(const torch::Tensor& logits, const torch::Tensor& target);

/// Masked L1 at gathered cells, scalar. `pred`: [N, C, h, w]; `index`: [N, M] int64 into the
/// flattened h * w map (y * w + x); `mask`: [N, M] float, bool or uint8; `target`: [N, M, C].
///   sum |pred[n, :, index[n, m]] - target[n, m, :]| * mask[n, m] / (C * sum mask + 1e-4),
/// i.e. CenterNet's RegL1Loss with the mask expanded over channels: 0 (not NaN) for an empty
/// mask. Masked-out slots affect neither the value nor the gradient, whatever they hold.
torch::Tensor masked_l1(const torch::Tensor& pred, const torch::Tensor& index,
                        const torch::Tensor& mask, const torch::Tensor& target);

/// A batch of data::DetTargets as tensors (M = max_objects slots per crop).
struct DetLossTargets {
  torch::Tensor heatmap;    ///< [N, 1, h, w] float, Gaussian centres
  torch::Tensor index;      ///< [N, M] int64, y * w + x
  torch::Tensor size;       ///< [N, M, 2] (w, h), cells
  torch::Tensor offset;     ///< [N, M, 2] (x, y), c / stride - cell
  torch::Tensor track;      ///< [N, M, 2] (x, y), previous minus current centre, cells
  torch::Tensor log_range;  ///< [N, M, 1] log metres
  torch::Tensor reg_mask, track_mask, range_mask;  ///< [N, M] {0, 1}
};

/// Each term unweighted, logged separately, plus the weighted total that is backpropagated.
struct DetLoss {
  torch::Tensor total, heatmap, size, offset, track, distance;  ///< scalars, fp32
};

/// The five heads' raw outputs: `heatmap` [N, 1, h, w] logits, `size` [N, 2, h, w] cells,
/// `offset` [N, 2, h, w], `track` [N, 2, h, w] cells, `log_distance` [N, 1, h, w] log metres.
/// size and offset are masked by reg_mask, track by track_mask, distance by range_mask.
DetLoss detection_loss(const torch::Tensor& heatmap, const torch::Tensor& size,
                       const torch::Tensor& offset, const torch::Tensor& track,
                       const torch::Tensor& log_distance, const DetLossTargets& t,
                       const DetLossConfig& w = {});

}  // namespace airtrack::losses
