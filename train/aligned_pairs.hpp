#pragma once
// Frame pairs (t-1, t) of a dataset with frame t-1 aligned onto frame t, as every detector stage
// sees them: detector training and validation (train/detect_job.hpp), `evaluate_detector`, and
// `airtrack mine` (train/mine_job.hpp). The alignment is one of the ablation modes of
// DetectAlignConfig; estimated warps are computed once per pair and cached.

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <c10/core/Device.h>
#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "data/aot.hpp"
#include "data/split.hpp"
#include "pipeline/aligner.hpp"
#include "train/loader.hpp"

namespace airtrack::train {

/// How frame t-1 is aligned onto frame t. "truth": the generator's ground homography from the
/// sidecar (generated data only; the ablation baseline); "lk": Lucas-Kanade + RANSAC affine;
/// "flownet": a trained FlowNet (`checkpoint`), falling back as pipeline::Aligner does; "none":
/// no warp.
struct DetectAlignConfig {
  std::string mode = "truth";
  std::string checkpoint;  ///< `train align` checkpoint, for mode "flownet"
  pipeline::AlignerParams aligner;

  template <class V>
  void fields(V& v) {
    v("mode", mode, config::one_of({"truth", "lk", "flownet", "none"}));
    v("checkpoint", checkpoint);
    v("aligner", aligner);
  }
};

/// The alignment a chain stage runs with: the detector's own (`mode` "detector") or `mode`;
/// an `aligner` checkpoint selects "flownet" with it. A config error for "flownet" without one.
DetectAlignConfig resolve_alignment(const DetectAlignConfig& trained, const std::string& mode,
                                    const std::optional<std::filesystem::path>& aligner);

/// The estimator of modes lk and flownet (null for truth and none).
std::unique_ptr<pipeline::Aligner> make_aligner(const DetectAlignConfig& config,
                                                c10::Device device);

/// One aligned pair of full frames.
struct AlignedFrame {
  cv::Mat cur, warped;  ///< CV_8UC1 I_t and I_{t-1} warped onto I_t (zeros outside)
  cv::Matx33d prev_to_cur = cv::Matx33d::eye();  ///< the warp, frame px of t-1 -> t
};

class AlignedPairs {
 public:
  /// Every (t-1, t) pair of `dataset` (data/split.hpp, `max_frame_gap`). `aligner` is used by
  /// modes lk and flownet and must outlive this object; mode truth reads the sidecars now (a
  /// config error naming the missing file).
  AlignedPairs(const data::Dataset& dataset, const data::ReaderConfig& reader, int cache_mb,
               int max_frame_gap, const DetectAlignConfig& alignment,
               const pipeline::Aligner* aligner);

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

  /// The images of pair `p` (I_t, I_{t-1}); an input error naming the flight when the reader
  /// skipped one (reader.missing_images).
  std::pair<cv::Mat, cv::Mat> images(int p);
  /// t-1 -> t in full-frame pixels, by the configured alignment.
  cv::Matx33d homography(int p, const cv::Mat& prev, const cv::Mat& cur);
  /// The full frames of pair `p` with I_{t-1} warped onto I_t.
  AlignedFrame full(int p);

 private:
  cv::Matx33d truth_homography(const data::FramePair& fp) const;
  void load_truth();

  FrameCache frames_;
  DetectAlignConfig alignment_;
  const pipeline::Aligner* aligner_;
  std::vector<data::FramePair> pairs_;
  std::map<std::pair<int, int>, int> pair_of_frame_;  ///< (flight, cur frame) -> pair
  std::map<int, std::map<int, cv::Matx33d>> truth_;   ///< flight -> blob.frame -> H
  std::mutex warp_mutex_;
  std::map<int, cv::Matx33d> warps_;
};

}  // namespace airtrack::train
