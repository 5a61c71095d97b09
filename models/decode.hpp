#pragma once
// CenterNet decoding of the detector's maps into detections (paper III-B): sigmoid, 3x3 max-pool
// NMS, top K, threshold.
//
// Coordinates: cell (x, y) covers input pixels [8x, 8x + 8) (its top-left corner is at 8x, not
// its middle 8x + 3.5), matching the CenterNet target rule: an object centred at c (input px)
// is rendered at cell floor(c / 8) with offset c / 8 - floor(c / 8). So the decoded centre is
// (x + offset_x) * 8, (y + offset_y) * 8 input px, exactly inverting the target.

#include <vector>

#include <torch/types.h>

#include "core/config.hpp"
#include "core/types.hpp"
#include "models/detector.hpp"

namespace airtrack::models {

struct DecodeOptions {
  int top_k = 100;         ///< peaks kept per image, before the threshold
  double threshold = 0.1;  ///< minimum heatmap probability of a detection

  template <class V>
  void fields(V& v) {
    v("top_k", top_k, config::in_range(1, 100000));
    v("threshold", threshold, config::in_range(0.0, 1.0));
  }
};

/// The K highest local maxima of each image's heatmap. A cell is a local maximum when it equals
/// the max of its 3x3 neighbourhood (so both cells of an exact tie survive, as in CenterNet).
struct HeatmapPeaks {
  torch::Tensor score;  ///< [N, K] probability, descending; 0 for a suppressed non-maximum
  torch::Tensor index;  ///< [N, K] int64 flat cell index y * w + x
};

/// `prob`: [N, 1, h, w] probabilities (sigmoid of the heatmap) on any device; K = min(k, h * w).
/// The result stays on `prob`'s device.
HeatmapPeaks heatmap_peaks(const torch::Tensor& prob, int k);

/// Detections per image, by descending score, in input pixels of the maps' input (see the file
/// comment): box = centre +- size * 8 / 2 (negative sizes, possible from an untrained head,
/// clamped to 0), score = heatmap probability, track_dx/dy = track * 8
/// px, range_m = exp(log_distance). Works on any device; only the top-K values move to the CPU.
std::vector<std::vector<Detection>> decode(const DetectorOutput& out, const DecodeOptions& o);

}  // namespace airtrack::models
