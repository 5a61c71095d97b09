#pragma once
// The chain's operating threshold, chosen by a fixed rule on held-out TRAINING flights (the
// detector run's val split), never on a test set: `airtrack eval thresholds` runs the chain there
// once, scores its results at every candidate score threshold (the tracker's input does not
// depend on it: the results hold every detection over the decode threshold), and applies the
// rule to SC off and SC on separately (the classifier lets the detector run lower, paper III-D).
//
// Rules:
// - "min_precision": the candidate with the highest recall among those whose precision is at
//   least min_precision (ties: the lowest threshold); when none reaches it, the highest F1
//   instead, and the choice says the rule was not met.
// - "max_f1": the candidate with the highest F1 = 2PR / (P + R) (ties: the lowest threshold).
// A candidate with no detection has no precision and never meets min_precision.

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "eval/interval.hpp"
#include "eval/track_metrics.hpp"

namespace airtrack::eval {

struct ThresholdRule {
  std::string rule = "min_precision";
  double min_precision = 0.95;
  /// Candidates: every multiple of `step` from the decode threshold up to `max_threshold`. The
  /// tracker's track-mean score packs an aircraft's and a spike's scores close together (val:
  /// none above 0.8), so the grid is fine.
  double step = 0.025;
  double max_threshold = 0.95;

  template <class V>
  void fields(V& v) {
    v("rule", rule, config::one_of({"min_precision", "max_f1"}));
    v("min_precision", min_precision, config::in_range(0.0, 1.0));
    v("step", step, config::in_range(0.001, 1.0));
    v("max_threshold", max_threshold, config::in_range(0.0, 1.0));
  }
};

/// The chain's figures at one candidate score threshold.
struct ThresholdPoint {
  double threshold = 0;
  std::int64_t true_positives = 0, false_positives = 0, truth = 0;
  double precision = std::numeric_limits<double>::quiet_NaN();
  double recall = std::numeric_limits<double>::quiet_NaN();
  double fppi = std::numeric_limits<double>::quiet_NaN();
  double f1 = std::numeric_limits<double>::quiet_NaN();  ///< NaN when P or R is
  Interval precision_ci, recall_ci;
};

/// The point of TrackMetrics computed at `m.score_threshold`.
ThresholdPoint threshold_point(const TrackMetrics& m);

/// The candidates of `rule` at or above `lowest` (the decode threshold): k * step for every
/// integer k with lowest <= k * step <= max_threshold (1e-9 slack), ascending; at least
/// `lowest` itself when no multiple lies in range.
std::vector<double> candidate_thresholds(const ThresholdRule& rule, double lowest);

struct ThresholdChoice {
  double threshold = 0;
  bool rule_met = false;  ///< false: the fallback (highest F1) was taken
  std::vector<ThresholdPoint> sweep;
};

/// The rule applied to `sweep` (ascending thresholds; see the file comment). A usage error for
/// an empty sweep.
ThresholdChoice choose_threshold(std::vector<ThresholdPoint> sweep, const ThresholdRule& rule);

/// {threshold, rule_met, sweep: [{threshold, true_positives, false_positives, truth, precision,
/// recall, fppi, f1, precision_ci, recall_ci}]}; undefined ratios are null.
Json to_json(const ThresholdChoice& c);
/// The sweep as a text table (threshold, P, R, FPPI, F1), the chosen row marked with '*'.
std::string format_sweep(const ThresholdChoice& c);

}  // namespace airtrack::eval
