#pragma once
// The secondary classifier in the onboard chain (paper III-D: "a secondary classifier for
// false-positive rejection ... lets the detector run at a low threshold"): each detection's
// square window (data/cls_crops.hpp) is cut from I_t and from I_{t-1} aligned onto I_t, the
// crops of one frame go through models::SecondaryClassifier as one batch, and detections whose
// P(aircraft) is under the threshold are dropped. Behind a switch in the chain: a pipeline
// without a SecondaryFilter keeps every detection.
//
// Coordinates: frame pixels, boxes x_left, y_top, w, h (core/types.hpp). A checkpoint becomes a
// SecondaryFilter through jobs::load_secondary_filter (jobs/chain.hpp); this layer
// does not read checkpoints.

#include <functional>
#include <vector>

#include <c10/core/Device.h>
#include <torch/types.h>
#include <opencv2/core.hpp>

#include "core/types.hpp"
#include "data/cls_crops.hpp"
#include "models/classifier.hpp"
#include "models/inference.hpp"

namespace airtrack::pipeline {

/// The classifier's channels for one window (frame px of I_t): the crop of `cur`, and when
/// `frames` == 2 the crop of `prev` mapped through `prev_to_cur` (the t-1 -> t homography; the
/// identity when `prev` is already warped onto I_t). CV_8UC1 [size, size] each (cut_window).
/// The same cut for training (train/classify_job.cpp) and inference, so they see one input.
std::vector<cv::Mat> cls_channels(const cv::Mat& cur, const cv::Mat& prev,
                                  const cv::Matx33d& prev_to_cur, const cv::Rect2d& window,
                                  int size, int frames);

/// [N, C, S, S] float in [0, 1] (grey / 255) from N samples of C CV_8UC1 [S, S] crops each,
/// written by OpenCV straight into the tensor's memory. No ATen operator runs (only the
/// allocation), so loader threads may call it: ATen's intra-op parallelism would start a second
/// OpenMP team that fights the training step for the cores (as train/detect_job.cpp's
/// pair_tensor). N = 0 gives [0, 0, 0, 0].
torch::Tensor crops_tensor(const std::vector<std::vector<cv::Mat>>& samples);

class SecondaryFilter {
 public:
  /// Logits [N] of a batch of crops [N, frames, S, S] (on the filter's device): another runtime
  /// of the network, e.g. a bundle's TorchScript file (export/bundle_runtime.hpp).
  using LogitsFn = std::function<torch::Tensor(const torch::Tensor&)>;

  /// `frames` (1: I_t only; 2: I_t and the aligned I_{t-1}) must equal the network's
  /// trunk.in_channels; `threshold` in [0, 1]. The network is prepared for `inference` (its
  /// device, memory format; eval mode) and runs in its precision (models/inference.hpp).
  SecondaryFilter(models::SecondaryClassifier net, data::ClsCropParams crops, int frames,
                  double threshold, const models::Inference& inference = {});
  /// The same with the network behind `logits` (which checks its own channel count).
  SecondaryFilter(LogitsFn logits, data::ClsCropParams crops, int frames, double threshold,
                  const models::Inference& inference = {});

  /// P(aircraft) of each detection (same order), from one batched forward under NoGradGuard.
  /// `cur`: I_t, CV_8UC1, frame size; `warped`: I_{t-1} already warped onto I_t (the aligner's
  /// output, pipeline/aligner.hpp), CV_8UC1 of the same size, cut with the identity; ignored
  /// (may be empty) when frames == 1. An empty `dets` gives an empty result without a forward.
  std::vector<float> scores(const cv::Mat& cur, const cv::Mat& warped,
                            const std::vector<Detection>& dets);

  /// The detections whose probability is >= threshold, in their order, unchanged (their score
  /// stays the detector's; nothing else is set).
  std::vector<Detection> filter(const cv::Mat& cur, const cv::Mat& warped,
                                const std::vector<Detection>& dets);

  double threshold() const { return threshold_; }
  int frames() const { return frames_; }
  const data::ClsCropParams& crops() const { return crops_; }

 private:
  LogitsFn logits_;
  data::ClsCropParams crops_;
  int frames_;
  double threshold_;
  models::Inference inference_;
};

}  // namespace airtrack::pipeline
