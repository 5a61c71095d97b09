#pragma once
// Tracking metrics: the paper's Table I (P, R, FPPI, IDSPI, EDR; paper V)
// and the AOT challenge's (encounter EDR at 300 m, HFAR, AFDR, FPPI) as Amazon's evaluator
// computes them (airborne_metrics: calculate_encounters.py, match_groundtruth_results.py,
// compute_airborne_metrics.py with --use-track-fl-dr).
//
// Two kinds of matching, each where its metric's definition wants it:
// - Paper metrics (P, R, FPPI, IDSPI, EDR, the horizon split) use match_frame's greedy
//   one-to-one matching on objects with a non-empty box, exactly as DetectionCounter.
// - AOT metrics (encounter EDR, AFDR) use the evaluator's pairwise rule: an object is matched in
//   a frame by EVERY kept detection with eIoU >= match_iou against it (the evaluator does not
//   assign one-to-one), and every such detection's track id counts in the encounter window.
//   False positives (eIoU < fp_iou against every object of the frame) are the same set under
//   both, so FPPI and HFAR need no second rule.
//
// Rules chosen where the definitions leave room (tested in tests/eval/track_metrics_test.cpp):
// - Track identity. A detection's track is its track_id when >= 0. A detection with
//   track_id -1 is its own one-detection track in the paper metrics. In a results set without
//   any track id >= 0 (all -1), every detection is its own track everywhere, which is what the
//   evaluator does by using detection_id as track_id when the results carry no track_id. In a
//   set that mixes ids and -1, the AOT metrics follow the evaluator literally: HFAR counts
//   (flight, -1) as one track, and the encounter window ignores -1 (its "not matched" marker).
// - IDSPI (MOT convention, CLEAR MOT IDSW): per object (flight, id), remember the track that
//   matched it last; a frame where it is matched by a different track counts one switch, and
//   frames in which it is unmatched in between neither count nor reset the memory.
//   IDSPI = switches / frames.
// - Paper EDR (strict rule). Encounter: a planned object (flight, id) with range < edr_range_m
//   in some frame; f* is the first such frame of the flight. Tracked: in the flight's frames
//   just before f*, the object is present and matched (one-to-one) by ONE track in every frame
//   of a run that ends at frame f* - 1 and spans, by timestamps from its first to its last
//   frame, at least edr_seconds. Any frame of the flight in that run where the object is
//   missing from the truth, unmatched, or matched by another track ends the run (no missed
//   frame is bridged). Observable: the same run with "present (a non-empty box)" alone, i.e.
//   a perfect chain would track it. An encounter that is not observable (the object first
//   labelled less than edr_seconds before f*, or already under edr_range_m in its first frame)
//   cannot be judged by the rule and is left out of the rate: EDR = tracked / observable, and
//   `encounters` still counts them all. (AOT flights are 120 s long, so this is rare there; in
//   10-s synthetic flights it is half the encounters.)
// - Horizon split: objects are split by their own `horizon` (kAbove, kBelow; kUnclear in
//   neither), a true positive takes its object's horizon, and each false positive counts in
//   both splits' precision, having no object (and so no horizon) of its own. FPPI is not split.
// - AOT encounters: the evaluator splits on a blob.frame difference < 0 or > max_gap_frames,
//   or a flight change; it never tests an object change by itself (the sorting by object id
//   usually produces a negative difference there). Here, by design, an object change
//   always splits. Planned objects with a zero-area box stay in the encounters (the evaluator
//   builds encounters from the truth rows) and are never matched.
// - P(track) vs range (paper Fig. 4): planned objects with a non-empty box, binned by their
//   range; tracked when matched (one-to-one) by a detection with track_id >= 0.
// - Range error vs range (paper Fig. 5, ASTM F3442's 15 %): |r_est - r| / r over the true
//   positives of planned objects whose detection carries a range (Detection::range_m); the
//   median and mean per bin.
// - ARE (paper Table I): mean |rate_est - rate_true| (deg/s) over the true positives whose
//   detection carries an angular rate (Detection::angular_rate_deg_s). The true rate is the
//   generator's image rate (data/sidecar.hpp ObjectTruth::image_rate_deg_s: deg/px times the
//   object's pixel speed, ego-rotation included, which is what an image tracker measures) when
//   the flight has a sidecar; otherwise the ground-truth box motion, deg_per_px times the
//   centre's displacement from the flight's previous frame over the time between them (an
//   object absent from the previous frame gives no sample).
// - False positives by source, for flights with a sidecar: the smallest sidecar distractor
//   (data/sidecar.hpp DistractorTruth: vehicle, building, mast, cloud_wisp, lens_dust, glare,
//   hot_pixel, dead_pixel) or unlabelled object ("unlabelled <class>": drawn but too small or
//   cut by the border to be labelled) whose box, grown by 2 px, holds the FP's centre;
//   "other" when none does (the scene's own texture: cloud edges, fields, roads).

#include <cstdint>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "core/config.hpp"
#include "core/types.hpp"
#include "data/dataset.hpp"
#include "data/sidecar.hpp"
#include "eval/interval.hpp"
#include "eval/match.hpp"

namespace airtrack::eval {

/// The AOT evaluator's encounter and metric constants (calculate_encounters.py,
/// compute_airborne_metrics.py defaults).
struct AotEncounterParams {
  double max_range_m = 700;  ///< DEFAULT_MAX_RANGE_M: encounter frames have range <= this
  int max_gap_frames = 3;    ///< DEFAULT_MAX_GAP_: a blob.frame difference above this splits
  int min_frames = 30;       ///< DEFAULT_MIN_LENGTH_: valid encounters have >= this many frames
  double min_range_m = 330;  ///< 1.1 x 300: valid encounters come at least this close
  int window_frames = 30;    ///< DEFAULT_TEMPORAL_WINDOW_FOR_FL_DR_ (also FAST_DETECTION_WINDOW_)
  double min_share = 0.5;    ///< DEFAULT_MIN_FL_DR_
  double detect_range_m = 300;         ///< RANGES_TO_DETECT
  double hours_per_flight = 2.0 / 60;  ///< MINS_PER_FLIGHT x MINS_TO_HOURS

  template <class V>
  void fields(V& v) {
    v("max_range_m", max_range_m, config::at_least(0.0));
    v("max_gap_frames", max_gap_frames, config::at_least(0));
    v("min_frames", min_frames, config::at_least(1));
    v("min_range_m", min_range_m, config::at_least(0.0));
    v("window_frames", window_frames, config::at_least(1));
    v("min_share", min_share, config::in_range(0.0, 1.0));
    v("detect_range_m", detect_range_m, config::at_least(0.0));
    v("hours_per_flight", hours_per_flight, config::at_least(0.0));
  }
};

struct TrackMetricsParams {
  MatchParams match;
  /// Detections scoring below this are ignored (the evaluator keeps s >= threshold).
  double score_threshold = 0.5;
  /// Size bands: edges in px (strictly ascending, > 0) on a detection box's longer side; band i
  /// holds the boxes with edges[i-1] <= side < edges[i] (band 0: side < edges[0]; the last:
  /// side >= edges.back()). Used only with size_thresholds.
  std::vector<double> size_edges_px;
  /// One score threshold per size band (size_edges_px.size() + 1 of them), replacing
  /// score_threshold band by band; empty: score_threshold for every size. Above 1: that band is
  /// never kept. `eval thresholds` chooses them on val (ThresholdRule::size_edges_px): a near
  /// aircraft scores lower than the noise dots that make most false positives.
  std::vector<double> size_thresholds;

  /// The score a detection with box `box` must reach to be kept.
  double threshold_for(const Box& box) const;
  /// Paper EDR: tracked for at least this long before the range falls below edr_range_m.
  double edr_seconds = 3.0;
  double edr_range_m = 609.6;  ///< 2000 ft
  /// Bin edges (m, strictly ascending) of P(track) and range error vs range: [b_i, b_i+1).
  std::vector<double> range_bins_m = {0, 200, 400, 700, 1000, 1500, 2000, 3000};
  /// deg/px of the ARE's fallback truth (box motion) for flights without a sidecar; 0: the
  /// pinhole camera's for the flight's frame width and hfov_deg
  /// (pipeline::IntruderStateParams::deg_per_px).
  double deg_per_px = 0;
  double hfov_deg = 37.0;  ///< deg: the camera's horizontal field of view (AOT: 37)
  /// Draws of the flight bootstrap intervals of P, R and FPPI (eval/interval.hpp); 0: none.
  int bootstrap_resamples = 2000;
  AotEncounterParams aot;

  template <class V>
  void fields(V& v) {
    v("match", match);
    v("score_threshold", score_threshold, config::in_range(0.0, 1.0));
    v("size_edges_px", size_edges_px, config::in_range(1e-9, 1e6));
    v("size_thresholds", size_thresholds, config::at_least(0.0));
    v("edr_seconds", edr_seconds, config::at_least(0.0));
    v("edr_range_m", edr_range_m, config::at_least(0.0));
    v("range_bins_m", range_bins_m, config::at_least(0.0));
    v("deg_per_px", deg_per_px, config::in_range(0.0, 180.0));
    v("hfov_deg", hfov_deg, config::in_range(1e-6, 179.0));
    v("bootstrap_resamples", bootstrap_resamples, config::in_range(0, 1000000));
    v("aot", aot);
  }
};

/// One range bin of P(track) and range error (see the file comment).
struct RangeTrackBin {
  double lo = 0, hi = 0;  ///< m: [lo, hi)
  std::int64_t truth = 0, tracked = 0;
  double p_track = std::numeric_limits<double>::quiet_NaN();  ///< tracked / truth
  std::int64_t range_samples = 0;  ///< true positives with a range estimate
  double median_range_error = std::numeric_limits<double>::quiet_NaN();  ///< relative
  double mean_range_error = std::numeric_limits<double>::quiet_NaN();
  Interval p_track_ci;       ///< 95 % Wilson interval of p_track (over frames)
  std::int64_t objects = 0;  ///< distinct planned objects (flight, id) behind `truth`
};

/// P and R of the objects on one side of the horizon (see the file comment for FPs).
struct HorizonSplit {
  std::int64_t truth = 0, true_positives = 0;
  /// TP / (TP + all FP); NaN without objects on this side
  double precision = std::numeric_limits<double>::quiet_NaN();
  double recall = std::numeric_limits<double>::quiet_NaN();
};

struct AotMetrics {
  std::int64_t encounters = 0;           ///< valid encounters
  std::int64_t detected_encounters = 0;  ///< detected before detect_range_m (or fast)
  double edr_300 = std::numeric_limits<double>::quiet_NaN();
  Interval edr_300_ci;  ///< 95 % Wilson interval of edr_300 (over encounters)
  std::int64_t flights = 0;
  std::int64_t false_tracks = 0;  ///< distinct (flight, track) with >= 1 false positive
  double hfar = std::numeric_limits<double>::quiet_NaN();  ///< false tracks per hour
  std::int64_t false_positives = 0;
  double fppi = std::numeric_limits<double>::quiet_NaN();
  /// Largest range in a valid encounter (NaN without one); AFDR counts planned objects up to it.
  double max_encounter_range_m = std::numeric_limits<double>::quiet_NaN();
  std::int64_t afdr_truth = 0, afdr_detected = 0;
  double afdr = std::numeric_limits<double>::quiet_NaN();
};

/// Cross-field checks: size_edges_px strictly ascending, size_thresholds empty or one per band,
/// and the match parameters; a config Error naming the field.
void validate(const TrackMetricsParams& params);

/// The thresholds of `params` in words: "0.55", or "0.575 < 16 px, 0.45 16-32 px, 0.4 >= 32 px"
/// with size bands.
std::string describe_thresholds(const TrackMetricsParams& params);

struct TrackMetrics {
  double score_threshold = 0;
  /// The size bands scored at (TrackMetricsParams), empty without.
  std::vector<double> size_edges_px, size_thresholds;
  std::int64_t frames = 0;
  std::int64_t truth = 0;    ///< objects with a non-empty box
  std::int64_t objects = 0;  ///< distinct objects (flight, id) behind `truth`: P's and R's sample
  std::int64_t flights = 0;
  std::int64_t true_positives = 0, false_positives = 0;
  std::int64_t id_switches = 0;
  /// Paper EDR: every encounter, those observable for edr_seconds before edr_range_m (the
  /// rate's denominator), and those tracked.
  std::int64_t encounters = 0, observable_encounters = 0, tracked_encounters = 0;
  double precision = std::numeric_limits<double>::quiet_NaN();
  double recall = std::numeric_limits<double>::quiet_NaN();
  double fppi = std::numeric_limits<double>::quiet_NaN();
  double idspi = std::numeric_limits<double>::quiet_NaN();
  double edr = std::numeric_limits<double>::quiet_NaN();
  /// 95 % Wilson intervals (eval/interval.hpp): P over detections, R over object frames, EDR
  /// over observable encounters. Frames of one object are not independent: read them with
  /// `objects`.
  Interval precision_ci, recall_ci, edr_ci;
  /// 95 % flight bootstrap intervals (eval/interval.hpp; bootstrap_resamples draws of the
  /// flights): what another set of as many flights of the same kind might give. False positives
  /// and misses come in runs within a flight, so these are the ones to compare models by.
  Interval precision_ci_flights, recall_ci_flights, fppi_ci_flights;
  HorizonSplit above, below;
  /// deg/s: mean angular rate error (see the file comment), over are_samples true positives.
  double are_deg_s = std::numeric_limits<double>::quiet_NaN();
  std::int64_t are_samples = 0;
  /// Where the true rates came from: "sidecar", "boxes", "sidecar+boxes", "" without samples.
  std::string are_truth;
  std::vector<RangeTrackBin> by_range;  ///< one per bin of range_bins_m
  /// False positives of flights with a sidecar by what caused them (see the file comment).
  std::map<std::string, std::int64_t> false_positives_by_source;
  AotMetrics aot;
};

/// Accumulates flights of tracked detections and reports TrackMetrics. Keeps per flight only
/// counts, the valid AOT encounters (a few ids per frame) and one (range, detected) pair per
/// planned object frame. Not thread-safe.
class TrackMetricsCounter {
 public:
  /// A config error for fp_iou > match_iou or range bins that are not strictly ascending.
  explicit TrackMetricsCounter(TrackMetricsParams params);

  /// One flight: per_frame[i] are the tracked detections of flight.frames[i] (box: x_left,
  /// y_top, w, h, frame pixels; track_id -1 when untracked). `truth`, the flight's sidecar when
  /// it has one, gives the ARE its true rates (frames matched by blob.frame). A usage error
  /// when the sizes differ.
  void add_flight(const data::Flight& flight, const std::vector<std::vector<Detection>>& per_frame,
                  const data::FlightTruth* truth = nullptr);

  TrackMetrics metrics() const;

  const TrackMetricsParams& params() const { return params_; }

 private:
  /// One frame of a valid AOT encounter: the raw track ids of every kept detection matching
  /// the object (pairwise rule), and the frame's range and blob.frame.
  struct EncounterFrame {
    float range_m;
    int index;
    std::vector<std::int64_t> track_ids;
  };
  using Encounter = std::vector<EncounterFrame>;

  bool aot_detected(const Encounter& e) const;
  /// The range bin of `range_m`, or -1 outside the edges.
  int range_bin(double range_m) const;

  TrackMetricsParams params_;
  std::int64_t flights_ = 0, frames_ = 0, truth_ = 0, tp_ = 0, fp_ = 0, id_switches_ = 0;
  std::vector<FlightCounts> per_flight_;  ///< per flight, for the flight bootstrap
  std::int64_t encounters_ = 0, observable_encounters_ = 0, tracked_encounters_ = 0;
  std::int64_t truth_above_ = 0, tp_above_ = 0, truth_below_ = 0, tp_below_ = 0;
  bool any_track_id_ = false;    ///< some kept detection has track_id >= 0
  std::int64_t own_tracks_ = 0;  ///< detections with track_id -1 so far (each its own track)
  std::set<std::pair<std::int64_t, std::int64_t>> fp_tracks_;  ///< (flight, raw track_id)
  std::vector<Encounter> encounters_aot_;
  std::vector<std::pair<float, bool>> planned_frames_;  ///< (range, matched by any detection)
  std::vector<std::int64_t> bin_truth_, bin_tracked_;
  std::set<std::pair<std::int64_t, std::string>> objects_;  ///< (flight, id) with a box
  std::map<std::string, std::int64_t> fp_sources_;
  std::vector<std::set<std::pair<std::int64_t, std::string>>> bin_objects_;
  std::vector<std::vector<float>> bin_range_errors_;
  double are_sum_ = 0;
  std::int64_t are_samples_ = 0;
  bool are_sidecar_ = false, are_boxes_ = false;
};

/// Keys precision, recall, edr, fppi, idspi, precision_ci, recall_ci, edr_ci,
/// precision_ci_flights, recall_ci_flights, fppi_ci_flights ([lo, hi] or null),
/// frames, flights, truth, objects, true_positives, false_positives,
/// id_switches, encounters, observable_encounters, tracked_encounters, score_threshold (and,
/// with size bands, size_edges_px and size_thresholds), horizon:
/// {above, below: {truth, true_positives, precision, recall}}, aot: {edr_300, edr_300_ci, hfar,
/// fppi, afdr, encounters, detected_encounters, flights, false_tracks, false_positives,
/// max_encounter_range_m, afdr_truth, afdr_detected}, are_deg_s, are_samples, are_truth,
/// false_positives_by_source: {source: count}, by_range: [{lo, hi, truth, tracked, p_track,
/// p_track_ci, objects, range_samples, median_range_error, mean_range_error}]; an undefined ratio
/// is null, never NaN.
Json to_json(const TrackMetrics& m);

}  // namespace airtrack::eval
