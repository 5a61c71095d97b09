#pragma once
// The two-frame input of the detectors: frame t and frame t-1 aligned onto it, as one tensor.

#include <utility>
#include <vector>

#include <torch/types.h>
#include <opencv2/core.hpp>

namespace airtrack::models {

/// [n, 2, H, W] float in [0, 1] from n pairs (I_t, aligned I_{t-1}) of CV_8UC1 images of one
/// size, written by OpenCV straight into the tensor's memory. No ATen operator runs here: in a
/// loader thread, ATen's intra-op parallelism would start a second OpenMP team that fights the
/// training step for the cores.
torch::Tensor pair_tensor(const std::vector<std::pair<cv::Mat, cv::Mat>>& pairs);

}  // namespace airtrack::models
