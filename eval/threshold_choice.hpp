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
// A candidate with no detection has no precision and never meets min_precision. With
// each_background, min_precision must also hold on the flights of each kind of sky (the
// sidecar's `background` up to its ':': procedural, photo) on its own, where that kind has
// detections: over a mixture, procedural flights' true positives would otherwise outweigh the
// photographs' false positives.
//
// Size bands (rule.size_edges_px, TrackMetricsParams' bands on a box's longer side): after the
// one-threshold sweep, each band gets a sweep of its own, scoring the chain with only that
// band's detections kept at each candidate (the others dropped) against all the truth, and the
// rule picks that band's threshold from it; a band where the rule is not met takes the
// one-threshold choice. A band's recall falls as its threshold rises, so min_precision takes
// the lowest threshold at which that band's detections are precise enough, and the chain's
// precision at the band thresholds is at least min_precision when each band's is. Why: a near
// aircraft scores lower than the noise dots that make most false positives (48 procedural val
// flights, SC on: boxes of 32 px and more reach P 0.975 at 0.40, those under 32 px P 0.79 there
// and 0.96 at 0.55). On photographs big false positives (clouds, roofs) score like near
// aircraft, so the bands need a val set with photographs (docs/bench/quality_size_bands.md).

#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "eval/interval.hpp"
#include "eval/track_metrics.hpp"

namespace airtrack::eval {

struct ThresholdRule {
  std::string rule = "min_precision";
  /// The paper's operating point (Table II: P 0.9916). With 0.95 the val-chosen thresholds sat
  /// where the classifier buys recall rather than cutting false positives (test FPPI 0.058 against
  /// 0.006 at 0.99: docs/bench/quality_history.md).
  double min_precision = 0.99;
  /// Candidates: every multiple of `step` from the decode threshold up to `max_threshold`. The
  /// tracker's track-mean score packs an aircraft's and a spike's scores close together (val:
  /// none above 0.8), so the grid is fine.
  double step = 0.025;
  double max_threshold = 0.95;
  /// px, strictly ascending: choose one threshold per size band (see the file comment) as well
  /// as the one for every size; empty: the one threshold alone.
  std::vector<double> size_edges_px;
  /// min_precision on each kind of sky's flights as well as over all (see the file comment).
  bool each_background = false;

  template <class V>
  void fields(V& v) {
    v("rule", rule, config::one_of({"min_precision", "max_f1"}));
    v("min_precision", min_precision, config::in_range(0.0, 1.0));
    v("step", step, config::in_range(0.001, 1.0));
    v("max_threshold", max_threshold, config::in_range(0.0, 1.0));
    v("size_edges_px", size_edges_px, config::in_range(1e-9, 1e6));
    v("each_background", each_background);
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
  /// With each_background: the precision on each kind of sky's flights (NaN: no detection).
  std::map<std::string, double> background_precision;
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
  /// With size bands (rule.size_edges_px): the edges, each band's own choice (its sweep scores
  /// that band's detections alone), the threshold each band takes and the chain's figures at
  /// those; empty without.
  std::vector<double> size_edges_px;
  std::vector<ThresholdChoice> bands;
  std::vector<double> size_thresholds;
  ThresholdPoint banded;
};

/// The rule applied to `sweep` (ascending thresholds; see the file comment). A usage error for
/// an empty sweep.
ThresholdChoice choose_threshold(std::vector<ThresholdPoint> sweep, const ThresholdRule& rule);

/// The chain scored with one score threshold per size band (TrackMetricsParams::size_thresholds
/// over rule.size_edges_px); a threshold above 1 drops that band.
using BandScorer = std::function<ThresholdPoint(const std::vector<double>& size_thresholds)>;

/// Adds the size bands' choices to `one` (the one-threshold choice over `candidates`) by the
/// file comment's procedure; `one` unchanged when rule.size_edges_px is empty.
void choose_band_thresholds(ThresholdChoice& one, const std::vector<double>& candidates,
                            const ThresholdRule& rule, const BandScorer& score);

/// {threshold, rule_met, sweep: [{threshold, true_positives, false_positives, truth, precision,
/// recall, fppi, f1, precision_ci, recall_ci}]}, with size bands also size_edges_px,
/// size_thresholds, bands: [{threshold, rule_met, sweep}] and banded: a sweep point; undefined
/// ratios are null.
Json to_json(const ThresholdChoice& c);
/// The sweep as a text table (threshold, P, R, FPPI, F1), the chosen row marked with '*'; with
/// size bands, a line per band and the chain's figures at the band thresholds.
std::string format_sweep(const ThresholdChoice& c);

}  // namespace airtrack::eval
