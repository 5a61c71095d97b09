#pragma once
// `airtrack track`: the onboard chain run offline over a dataset (paper III, Fig. 2).
//
// Per flight, every frame in time order through pipeline::Pipeline (pipeline/pipeline.hpp):
// alignment (the detector run's unless overridden: the generator's truth, LK, FlowNet or none)
// -> detections (the single detector decoded, or the cascade with a secondary, paper III-B) ->
// "SC off": OffsetTracker -> IntruderState; "SC on", with a classifier: SecondaryFilter (paper
// III-D) -> a second OffsetTracker -> IntruderState, so that both columns are real tracking
// runs; times from the frames' timestamps. A frame without a pair (the first frame of a flight,
// a frame after a gap over max_frame_gap) has no detections; the trackers and the intruder
// states still see it as an empty frame, so tracks age across it. Frames are read one at a
// time (no cache), so memory does not grow with the sequence.
//
// Outputs, each written atomically into `out` (empty or new unless overwrite):
// - `results.json` (SC on; SC off without a classifier) and `results_sc_off.json`: the AOT
//   challenge results format, a JSON list with one entry per frame of the flights run,
//   `{"img_name": "<flight_id>/<img_name>", "detections": [{"x", "y", "w", "h", "s", "n",
//   "track_id"}]}`, x and y the box CENTRE in frame pixels (core/types.hpp). img_name is the
//   frame image's path relative to the dataset's Images folder, so it names a frame uniquely
//   across flights (the AOT file names are unique too, and jobs/eval_chain.hpp's score_results
//   accepts those bare).
// - `tracks.json`: per frame {img_name, time_s (s since the flight's first frame), time_ns,
//   tracks: [{id, box: [x_left, y_top, w, h], score, position: [x, y], velocity: [vx, vy],
//   angular_rate_deg_s, tcpa_s, range_m}]} from the intruder state (px, px/s; tcpa_s and
//   range_m null when unknown) of the SC-on branch (SC off without a classifier).
// - `annotated/<flight_id>/<frame>.jpg` and `annotated/<flight_id>.avi` when annotate.every > 0
//   (pipeline/annotate.hpp: boxes, ids, zoomed crops, range / angular rate / tCPA; the SC-on
//   branch).
// - `metrics.json`: {"sc_off": TrackMetrics, "sc_on": TrackMetrics or null} (eval/track_metrics),
//   the same as score_results gives for the results files.
// - `tracker_inputs.json`: what each tracking branch was fed, frame by frame, so that
//   `airtrack eval retrack` replays the trackers with other parameters (jobs/retrack.hpp).
// - `config.resolved.json`.

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <c10/core/Device.h>

#include "core/config.hpp"
#include "data/dataset.hpp"
#include "eval/threshold_choice.hpp"
#include "eval/track_metrics.hpp"
#include "eval/track_report.hpp"
#include "models/decode.hpp"
#include "models/inference.hpp"
#include "pipeline/annotate.hpp"
#include "pipeline/cascade.hpp"
#include "pipeline/intruder_state.hpp"
#include "pipeline/offset_tracker.hpp"
#include "pipeline/pipeline.hpp"

namespace airtrack::jobs {

struct TrackConfig {
  static constexpr int kVersion = 1;
  int version = kVersion;
  /// Decoding of the single detector's maps, and of each crop's with a secondary (it replaces
  /// cascade.secondary_decode).
  models::DecodeOptions decode{50, 0.3};
  pipeline::CascadeOptions cascade;  ///< with --secondary
  /// Classifier probability to keep a detection (SC on); -1: the classifier run's operating
  /// threshold.
  double classifier_threshold = -1;
  pipeline::OffsetTrackerParams tracker;
  pipeline::IntruderStateParams intruder;
  /// How the results are scored; metrics.score_threshold is the SC-off column's threshold.
  eval::TrackMetricsParams metrics;
  /// The SC-on column's score threshold; -1: metrics.score_threshold. `eval thresholds` chooses
  /// both on the detector run's val flights (`--thresholds` applies its file).
  double sc_on_score_threshold = -1;
  /// The SC-on column's thresholds per size band of metrics.size_edges_px; empty:
  /// metrics.size_thresholds (eval::TrackMetricsParams).
  std::vector<double> sc_on_size_thresholds;
  /// The rule `airtrack eval thresholds` chooses the score thresholds by
  /// (eval/threshold_choice.hpp).
  eval::ThresholdRule thresholds;
  /// How frame t-1 is aligned (pipeline::resolve_alignment): "onboard" (the default: the
  /// detector run's FlowNet, else LK), "detector" (as the detector was trained, which may be the
  /// generator's truth), or a mode of pipeline::DetectAlignConfig; `--aligner` selects
  /// "flownet" with that checkpoint.
  std::string alignment = "onboard";
  pipeline::AnnotateParams annotate;  ///< annotated frames and video (off by default)
  /// Precision and memory format of the networks (auto: bf16 on a CPU with native bf16).
  models::InferenceConfig inference;
  /// Decode and align frame t+1 on a second thread while frame t is detected, classified and
  /// tracked (pipeline::Pipeline's two stages); the outputs are the same either way.
  bool overlap = false;

  template <class V>
  void fields(V& v) {
    v("version", version);
    v("decode", decode);
    v("cascade", cascade);
    v("classifier_threshold", classifier_threshold, config::in_range(-1.0, 1.0));
    v("tracker", tracker);
    v("intruder", intruder);
    v("metrics", metrics);
    v("sc_on_score_threshold", sc_on_score_threshold, config::in_range(-1.0, 1.0));
    v("sc_on_size_thresholds", sc_on_size_thresholds, config::at_least(0.0));
    v("thresholds", thresholds);
    v("alignment", alignment,
      config::one_of({"onboard", "detector", "truth", "lk", "flownet", "none"}));
    v("annotate", annotate);
    v("inference", inference);
    v("overlap", overlap);
  }
};

/// Cross-field checks (the match parameters, a classifier threshold and sc_on_score_threshold
/// of -1 or in [0, 1]); a config Error naming the field.
void validate(const TrackConfig& config);

/// The metrics parameters of the SC-on column: config.metrics at sc_on_score_threshold and
/// sc_on_size_thresholds.
eval::TrackMetricsParams sc_on_metrics(const TrackConfig& config);

struct TrackInputs {
  std::filesystem::path detector;                   ///< `train detect` checkpoint (primary)
  std::optional<std::filesystem::path> secondary;   ///< secondary detector: run the cascade
  std::optional<std::filesystem::path> classifier;  ///< `train classify` checkpoint: SC on
  std::optional<std::filesystem::path> aligner;     ///< `train align` checkpoint
  std::filesystem::path data;                       ///< AOT-layout dataset root
  std::optional<std::string> flight;                ///< only this flight id (default: all)
  /// "all", or the detector run's "train" or "val" flights (its val_fraction and seed).
  std::string split = "all";
};

struct ChainModels;  // jobs/chain.hpp

/// A frame's img_name in the results files: "<flight_id>/<img_name>".
std::string image_key(const data::Flight& flight, const data::Frame& frame);
/// One frame's entry of a results file: {"img_name", "detections": [AOT detection...]}.
Json results_entry(const std::string& img_name, const std::vector<Detection>& dets);

struct TrackRun {
  std::int64_t flights = 0, frames = 0;
  std::int64_t skipped_frames = 0;       ///< unreadable, reader.missing_images "skip": no output
  double seconds = 0, frames_per_s = 0;  ///< the whole chain, reading and writing included
  /// Wall time of the frames alone (decode to tracks, per-frame outputs kept; no model loading,
  /// no files written): with `overlap` less than times.total(), whose stages then overlap.
  double loop_seconds = 0;
  pipeline::StageTimes times;  ///< summed over frames (decode: reading the PNGs)
  /// Frames with a pair by how their warp was found (pipeline::PairedFrame::align_method).
  std::map<std::string, std::int64_t> align_methods;
  /// Detections the tracker held back per branch: image-fixed (lens dust), unconfirmed.
  pipeline::OffsetTracker::Held held_off, held_on;
  double peak_rss_mb = 0;  ///< of the process, at the end
  /// (frames done, resident MiB) every 100 frames and at the end: flat when nothing grows.
  std::vector<std::pair<std::int64_t, double>> rss_mb;
  bool has_sc = false;  ///< a classifier was given: sc_on is real
  double classifier_threshold = 0;
  std::string backend, inference;
  eval::TrackMetrics sc_off, sc_on;  ///< sc_on equals sc_off without a classifier
};

/// Runs the chain (see the file comment) and writes its outputs into `out`. A config error for
/// a bad config, input errors naming a checkpoint, the dataset or an unknown flight.
/// `models`: already loaded networks to run instead of the checkpoints of `inputs` (whose
/// paths then only describe the run).
TrackRun track(const TrackConfig& config, const TrackInputs& inputs,
               const std::filesystem::path& out, bool overwrite = false,
               c10::Device device = c10::Device(c10::kCPU), const ChainModels* models = nullptr);

/// {flights, frames, seconds, frames_per_s, ms_per_frame: {decode, align, detect, classifier,
/// tracking, total}, peak_rss_mb, rss_mb: [[frames, MiB]...], classifier_threshold (with SC),
/// sc_off, sc_on (null without a classifier)}.
Json to_json(const TrackRun& r);
/// The report's columns of a run: SC off, and SC on with a classifier.
std::vector<eval::ReportColumn> report_columns(const TrackRun& r);
/// The run summary: speed with the per-stage breakdown, memory, and the Table II layout.
std::string format_run(const TrackRun& r);

}  // namespace airtrack::jobs
