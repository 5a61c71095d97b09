#pragma once
// Frame pairs (t-1, t) of a dataset with frame t-1 aligned onto frame t, as every detector stage
// sees them: detector training and validation (train/), and the detector evaluation and
// `airtrack mine` (jobs/). The alignment is one of the ablation modes of DetectAlignConfig
// (pipeline/alignment.hpp); estimated warps are computed once per pair and cached.

#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <c10/core/Device.h>
#include <torch/types.h>
#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"
#include "data/aot.hpp"
#include "data/frame_cache.hpp"
#include "data/split.hpp"
#include "pipeline/aligner.hpp"
#include "pipeline/alignment.hpp"

namespace airtrack::pipeline {

/// One aligned pair of full frames.
struct AlignedFrame {
  cv::Mat cur, warped;  ///< CV_8UC1 I_t and I_{t-1} warped onto I_t (zeros outside)
  cv::Matx33d prev_to_cur = cv::Matx33d::eye();  ///< the warp, frame px of t-1 -> t
  int flight = -1;                               ///< the dataset's flight index
};

class AlignedPairs {
 public:
  /// Every (t-1, t) pair of `dataset` (data/split.hpp, `max_frame_gap`). `aligner` is used by
  /// modes lk and flownet and must outlive this object; mode truth reads the sidecars now (a
  /// config error naming the missing file).
  AlignedPairs(const data::Dataset& dataset, const data::ReaderConfig& reader, int cache_mb,
               int max_frame_gap, const DetectAlignConfig& alignment, const Aligner* aligner);

  const data::Dataset& dataset() const { return frames_.dataset(); }
  const std::vector<data::FramePair>& pairs() const { return pairs_; }
  std::size_t size() const { return pairs_.size(); }
  /// The index of the pair whose frame t is `frame` of `flight`, or -1.
  int pair_of(int flight, int frame) const;

  const data::Frame& frame(int flight, int index) const {
    return dataset().flights[std::size_t(flight)].frames[std::size_t(index)];
  }
  cv::Size frame_size(int flight) const {
    const data::Flight& f = dataset().flights[std::size_t(flight)];
    return {f.width, f.height};
  }

  /// The images of pair `p` (I_t, I_{t-1}); both empty when the reader skipped one
  /// (reader.missing_images "skip": the pair cannot be used).
  std::pair<cv::Mat, cv::Mat> images(int p);
  /// Distinct frames the reader skipped so far.
  std::int64_t skipped_frames() const { return frames_.skipped(); }
  /// t-1 -> t in full-frame pixels, by the configured alignment.
  cv::Matx33d homography(int p, const cv::Mat& prev, const cv::Mat& cur);
  /// The full frames of pair `p` with I_{t-1} warped onto I_t; `cur` empty when the reader
  /// skipped one of them.
  AlignedFrame full(int p);

 private:
  cv::Matx33d truth_homography(const data::FramePair& fp) const;
  void load_truth();

  data::FrameCache frames_;
  DetectAlignConfig alignment_;
  const Aligner* aligner_;
  std::vector<data::FramePair> pairs_;
  std::map<std::pair<int, int>, int> pair_of_frame_;  ///< (flight, cur frame) -> pair
  std::map<int, std::map<int, cv::Matx33d>> truth_;   ///< flight -> blob.frame -> H
  std::mutex warp_mutex_;
  std::map<int, cv::Matx33d> warps_;
};

/// `n` pair indices spread evenly over `total` pairs: i * total / n for i < n (n <= total).
std::vector<int> evenly_spaced(std::size_t total, std::size_t n);

/// The full-frame loop of detector validation and evaluation: for each pair of `which`, the
/// aligned full frames (AlignedPairs::full) go to `detect` as models/input.hpp's pair_tensor
/// ([1, 2, H, W] on the CPU), and its detections (frame px) to `each` with the objects of frame
/// t. A pair the reader skipped is left out.
void detect_full_frames(AlignedPairs& pairs, const std::vector<int>& which,
                        const std::function<std::vector<Detection>(const torch::Tensor&)>& detect,
                        const std::function<void(const AlignedFrame&, const std::vector<Detection>&,
                                                 const std::vector<data::Object>&)>& each);

}  // namespace airtrack::pipeline
