#pragma once
// The onboard chain, one frame at a time (paper Fig. 2): align I_{t-1} onto I_t (paper III-A)
// -> detection (the primary detector, or the cascade of III-B: any DetectFn) -> two branches,
// each a real tracking run so that SC off and SC on can be compared frame for frame:
//   SC off: OffsetTracker (III-C) -> IntruderState (III-E)
//   SC on:  SecondaryFilter (III-D) -> OffsetTracker -> IntruderState   (with a classifier)
// Tracked detections leave with the intruder state's smoothed range (Detection::range_m) and
// angular rate (NaN on a track's first frame, before any velocity is measured).
//
// A frame that does not continue the previous one (the first of a flight, one after a gap) has
// no pair and so no detections; the trackers and intruder states still see it as an empty
// frame, so tracks age across it. Times are the frames' timestamps (s), not an assumed rate.
// Per-stage wall times are accumulated (StageTimes), for the speed breakdown of the benchmark.
//
// `process` is two stages, which may run on two threads one frame apart: `align` (frame t-1
// onto frame t: needs the frames only) and `finish` (detection, classifier, tracking: needs
// frame t-1's tracks). align(t + 1) may run while finish(t) does (jobs/track.cpp's `overlap`);
// each stage must be called in frame order, and the outputs are those of `process`.

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/types.hpp"
#include "pipeline/aligner.hpp"
#include "pipeline/intruder_state.hpp"
#include "pipeline/offset_tracker.hpp"
#include "pipeline/secondary_filter.hpp"

namespace airtrack::pipeline {

/// Detections (frame px, by descending score) of one aligned pair: I_t and I_{t-1} warped onto
/// I_t, both CV_8UC1 of the frame size.
using DetectFn = std::function<std::vector<Detection>(const cv::Mat& cur, const cv::Mat& warped)>;

/// Seconds spent per stage, summed over frames.
struct StageTimes {
  double decode = 0;  ///< reading the frame (filled by the caller; the chain gets decoded frames)
  double align = 0;   ///< warp estimate and warping I_{t-1}
  double detect = 0;  ///< the detector (primary, and the secondary's crops with a cascade)
  double classifier = 0;
  double tracking = 0;  ///< both offset trackers and intruder states
  StageTimes& operator+=(const StageTimes& o);
  double total() const { return decode + align + detect + classifier + tracking; }
};

struct PipelineParams {
  OffsetTrackerParams tracker;
  IntruderStateParams intruder;
};

/// One tracking branch (SC off, or SC on after the classifier): an OffsetTracker and the
/// IntruderState of its tracks. Its input per frame is a detection list, the frame's warp and
/// time, so a run can be replayed from stored inputs (`airtrack eval retrack`) with other
/// tracker parameters and give what the chain would have given.
class TrackingBranch {
 public:
  explicit TrackingBranch(const PipelineParams& params)
      : tracker_(params.tracker), intruder_(params.intruder) {}

  /// Frame at `t_s`: tracks `dets` (ignored without a pair: the tracks age), estimates each
  /// tracked one and fills its range_m and angular_rate_deg_s (NaN before two updates).
  /// `estimates`: one per returned detection with track_id >= 0, in order.
  std::vector<Detection> update(double t_s, const std::vector<Detection>& dets,
                                const cv::Matx33d& prev_to_cur, bool has_pair,
                                std::vector<IntruderEstimate>& estimates);
  /// The frames' width (px): the angular rate's deg / px (IntruderStateParams::deg_per_px).
  void set_frame_width(int width) { intruder_.set_frame_width(width); }
  /// What the tracker held back at the last update.
  OffsetTracker::Held last_held() const { return tracker_.last_held(); }
  void reset();

 private:
  OffsetTracker tracker_;
  IntruderState intruder_;
};

/// One frame's output.
struct FrameOutput {
  bool has_pair = false;  ///< the frame continued the previous one and was run
  cv::Matx33d prev_to_cur = cv::Matx33d::eye();  ///< the warp used, frame px of t-1 -> t
  cv::Mat warped_prev;                           ///< I_{t-1} on I_t (empty without a pair)
  std::string align_method;                      ///< PairedFrame::align_method
  std::vector<Detection> detections;             ///< the detector's, before tracking
  /// Those the classifier kept: the SC-on branch's input (empty without a classifier).
  std::vector<Detection> classified;
  /// Tracked detections of each branch (track_id >= 0 unless the tracker left one unmatched);
  /// sc_on is empty without a classifier.
  std::vector<Detection> sc_off, sc_on;
  /// The intruder estimates of each branch, one per detection with track_id >= 0, in order.
  std::vector<IntruderEstimate> estimates_off, estimates_on;
  /// Detections of each branch the tracker held back (pipeline/offset_tracker).
  OffsetTracker::Held held_off, held_on;
  StageTimes times;  ///< this frame's (decode 0)
};

/// The align stage's result for one frame: what `finish` needs besides the tracks.
struct PairedFrame {
  cv::Mat frame;  ///< I_t
  double t_s = 0;
  bool has_pair = false;
  cv::Matx33d prev_to_cur = cv::Matx33d::eye();
  cv::Mat warped_prev;
  /// How the warp was found: the aligner's method_name, "given" (known_warp) or "identity"
  /// (no aligner); empty without a pair.
  std::string align_method;
  double align_s = 0;  ///< seconds of the align stage
};

class Pipeline {
 public:
  /// `aligner` (may be null: identity unless a warp is given per frame) and `classifier` (null:
  /// SC off only) must outlive the pipeline.
  Pipeline(PipelineParams params, DetectFn detect, const Aligner* aligner = nullptr,
           SecondaryFilter* classifier = nullptr);

  /// Frame `frame` (CV_8UC1) at time `t_s`. `continues`: it follows the previous frame given,
  /// so the pair is run; `known_warp`: use this t-1 -> t warp (the generator's truth, or the
  /// identity of alignment "none") instead of the aligner.
  FrameOutput process(const cv::Mat& frame, double t_s, bool continues = true,
                      const std::optional<cv::Matx33d>& known_warp = std::nullopt);

  /// process's first stage: pairs `frame` with the previous frame given to `align` and warps
  /// it (same arguments). Touches only the previous frame, and the aligner (thread-safe).
  PairedFrame align(const cv::Mat& frame, double t_s, bool continues = true,
                    const std::optional<cv::Matx33d>& known_warp = std::nullopt);
  /// process's second stage on align's result: detection, classifier, both tracking branches.
  /// Touches only the detector, classifier, trackers and times.
  FrameOutput finish(PairedFrame aligned);

  /// Forgets the previous frame, every track and the times' running sums: a new flight (with
  /// neither stage running).
  void reset();

  bool has_classifier() const { return classifier_ != nullptr; }
  /// The sums over every frame since the last reset.
  const StageTimes& times() const { return times_; }

 private:
  PipelineParams params_;
  DetectFn detect_;
  const Aligner* aligner_;
  SecondaryFilter* classifier_;
  TrackingBranch off_, on_;
  cv::Mat prev_;
  StageTimes times_;
};

}  // namespace airtrack::pipeline
