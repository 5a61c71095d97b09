#pragma once
// Frame-level detection metrics (paper Table I: P, R, FPPI): detections of
// each frame matched to its objects with the AOT extended IoU (eval/match.hpp), counted over a
// dataset, and recall by range bin (P(detect) vs range).
//
//   P    = TP / (TP + FP)        undefined (NaN, JSON null) when no detection counted as either
//   R    = matched truth / truth undefined when there is no truth
//   FPPI = FP / frames           undefined when no frame was added
//
// Detections that are neither (eIoU in [fp_iou, match_iou), or duplicates of a matched object)
// count in neither TP nor FP, as in the AOT evaluator.
//
// Frames added with their flight also give P, R and FPPI a flight bootstrap interval
// (eval/interval.hpp): false positives and misses come in runs within a flight.

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "core/types.hpp"
#include "data/dataset.hpp"
#include "eval/interval.hpp"
#include "eval/match.hpp"

namespace airtrack::eval {

struct DetectionMetricsParams {
  MatchParams match;
  /// Detections scoring below this are ignored (the AOT evaluator keeps s >= threshold).
  double score_threshold = 0.5;
  /// Edges of the range bins [edges[i], edges[i+1]) in metres, ascending; objects without a
  /// range or outside every bin count only in the overall recall. Empty: no bins.
  std::vector<double> range_bins_m = {0, 300, 600, 1000, 2000, 1e9};
  /// Edges of the size bins in px, on the object box's longer side, the same way (COCO's
  /// small / medium / large, at the scale of aircraft a few px wide). Empty: no bins.
  std::vector<double> size_bins_px = {0, 16, 32, 64, 128, 1e9};
  /// Draws of the flight bootstrap intervals; 0: none.
  int bootstrap_resamples = 2000;

  template <class V>
  void fields(V& v) {
    v("match", match);
    v("score_threshold", score_threshold, config::in_range(0.0, 1.0));
    v("range_bins_m", range_bins_m, config::at_least(0.0));
    v("size_bins_px", size_bins_px, config::at_least(0.0));
    v("bootstrap_resamples", bootstrap_resamples, config::in_range(0, 1000000));
  }
};

/// Recall of the objects whose range (metres) or size (px) is in [lo, hi).
struct RangeBin {
  double lo = 0, hi = 0;
  std::int64_t truth = 0, matched = 0;
  double recall = std::numeric_limits<double>::quiet_NaN();  ///< NaN when truth == 0
};

struct DetectionMetrics {
  double score_threshold = 0;
  std::int64_t frames = 0;
  std::int64_t truth = 0;       ///< objects with a non-empty box
  std::int64_t detections = 0;  ///< scoring >= score_threshold: TP + FP + neither
  std::int64_t true_positives = 0, false_positives = 0;
  /// Objects matched by a detection; equals true_positives, the matching being one-to-one.
  std::int64_t matched_truth = 0;
  double precision = std::numeric_limits<double>::quiet_NaN();
  double recall = std::numeric_limits<double>::quiet_NaN();
  double fppi = std::numeric_limits<double>::quiet_NaN();
  std::vector<RangeBin> recall_by_range;  ///< one per bin of range_bins_m
  std::vector<RangeBin> recall_by_size;   ///< one per bin of size_bins_px
  /// Flights behind the frames (0 when frames came without one) and the 95 % flight bootstrap
  /// intervals of P, R and FPPI over them (undefined without flights).
  std::int64_t flights = 0;
  Interval precision_ci_flights, recall_ci_flights, fppi_ci_flights;
};

/// Accumulates frames and reports metrics at the configured threshold or any higher one. It
/// keeps one small record per counted detection (score, status, range bin of its object), so
/// metrics(t) is a pass over those records, never a rematch (see match_frame). Not thread-safe;
/// use one counter per thread.
class DetectionCounter {
 public:
  /// A config error for fp_iou > match_iou or range_bins_m / size_bins_px not strictly
  /// ascending (or of one edge).
  explicit DetectionCounter(DetectionMetricsParams params);

  /// One frame: `detections` (box: x_left, y_top, w, h, frame pixels) against the frame's
  /// objects. Detections below score_threshold are ignored; objects with a zero-area box are
  /// not objects (the evaluator's `_remove_invalid_groundtruth` drops them). `flight` (>= 0,
  /// e.g. the dataset's flight index) groups frames for the flight intervals; -1: none.
  void add_frame(const std::vector<Detection>& detections, const std::vector<data::Object>& truth,
                 int flight = -1);

  /// Metrics at params().score_threshold.
  DetectionMetrics metrics() const;
  /// Metrics at `score_threshold`, which must be >= params().score_threshold (a usage error
  /// otherwise: lower-scoring detections were not kept).
  DetectionMetrics metrics(double score_threshold) const;

  const DetectionMetricsParams& params() const { return params_; }

 private:
  struct Counted {
    float score;
    MatchStatus status;
    int bin;       ///< range bin of the matched object, -1 when none or unmatched
    int size_bin;  ///< its size bin, likewise
    int group;     ///< index into groups_ of its frame's flight, -1 without one
  };
  struct Group {
    int flight;
    std::int64_t frames = 0, truth = 0;
  };

  DetectionMetricsParams params_;
  std::int64_t frames_ = 0, truth_ = 0;
  std::vector<std::int64_t> truth_by_bin_, truth_by_size_;
  std::vector<Counted> counted_;
  std::vector<Group> groups_;  ///< one per flight given to add_frame, in order of first sight
};

/// Keys score_threshold, frames, truth, detections, true_positives, false_positives,
/// matched_truth, precision, recall, fppi, recall_by_range and recall_by_size (each `[{lo, hi,
/// truth, matched, recall}]`), flights, precision_ci_flights, recall_ci_flights and
/// fppi_ci_flights ([lo, hi] or null); an undefined ratio is null, never NaN.
Json to_json(const DetectionMetrics& m);

/// A small aligned text table of the same numbers, undefined ratios shown as "-".
std::string format_metrics(const DetectionMetrics& m);

}  // namespace airtrack::eval
