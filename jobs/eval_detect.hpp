#pragma once
// `airtrack eval detect`: one detector (its `train detect` checkpoint) on full frames, or the
// cascade of it and a secondary detector, matched with the AOT extended IoU, with and without
// the secondary classifier.

#include <filesystem>
#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "core/config.hpp"
#include "eval/detection_metrics.hpp"
#include "pipeline/cascade.hpp"

namespace airtrack::jobs {

struct DetectEvalOptions {
  std::string split = "val";    ///< "val": the checkpoint run's held-out flights; "all"
  int max_frames = 200;         ///< frames evaluated, spread evenly over the pairs (0 = all)
  double score_threshold = -1;  ///< -1: the checkpoint config's validation threshold
  /// A `train classify` checkpoint: also score with the secondary classifier on (paper
  /// III-D, Table II "SC: on"): detections it rejects are dropped.
  std::string classifier;
  double classifier_threshold = -1;  ///< -1: the classifier run's operating threshold
  /// As TrackConfig::alignment: "onboard" (default), "detector", "truth", "lk", "flownet".
  std::string alignment = "onboard";
  std::string aligner;  ///< a `train align` checkpoint: FlowNet
  /// A `train detect` checkpoint: the detections are the cascade's (paper III-B,
  /// pipeline/cascade.hpp: `cascade.top_k` crops of `cascade.crop_size` px around the primary's
  /// peaks, scored by this secondary), as the chain runs it with `--secondary`.
  std::string secondary;
  pipeline::CascadeOptions cascade;  ///< its secondary_decode is the eval's decode
};

struct DetectEvalResult {
  eval::DetectionMetrics metrics;  ///< at the score threshold
  /// P, R, FPPI at thresholds 0.1, 0.2, ..., 0.9 (those >= the decode threshold): the
  /// operating curve, from the same matches (eval/match.hpp: greedy by score).
  std::vector<eval::DetectionMetrics> sweep;
  int flights = 0;
  std::string alignment;    ///< the mode the frames were aligned with (resolved)
  double ms_per_frame = 0;  ///< detector forward + decode on the full frame (with the cascade)
  std::string secondary;    ///< the secondary checkpoint, empty without the cascade
  pipeline::CascadeOptions cascade;
  /// With a classifier: the same at the same detector thresholds, the rejected detections
  /// dropped ("SC: on"); the above is "SC: off".
  bool has_sc = false;
  eval::DetectionMetrics sc_on;
  std::vector<eval::DetectionMetrics> sc_on_sweep;
  double classifier_threshold = 0;
  double classifier_ms_per_frame = 0;  ///< crops + classifier forward
};

/// The detector of `checkpoint` on full frames of `data_root` (each frame t with its aligned
/// t-1, aligned as the run was trained), matched with the AOT extended IoU: P, R, FPPI and
/// recall by range bin (eval/detection_metrics.hpp). With split "val", the flights are those
/// the run held out (its config's split: data::held_out_flights), so no training flight is counted.
DetectEvalResult evaluate_detector(const std::filesystem::path& checkpoint,
                                   const std::filesystem::path& data_root,
                                   const DetectEvalOptions& options,
                                   c10::Device device = c10::Device(c10::kCPU));

/// The metrics at the threshold plus `flights`, `ms_per_frame` and `sweep` (a list of the same
/// objects at each swept threshold); with the cascade, `secondary` and `cascade` (crop_size,
/// top_k, primary_threshold); with a classifier, `sc_on` holds the SC-on metrics with
/// their `sweep`, `classifier_threshold` and `classifier_ms_per_frame`.
Json to_json(const DetectEvalResult& r);
/// The sweep as a small text table: threshold, P, R, FPPI; with `sc_on` (the same
/// thresholds), SC off and SC on side by side.
std::string format_sweep(const std::vector<eval::DetectionMetrics>& sweep,
                         const std::vector<eval::DetectionMetrics>& sc_on = {});

}  // namespace airtrack::jobs
