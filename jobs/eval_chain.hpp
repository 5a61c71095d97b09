#pragma once
// `airtrack eval` (the chain run by `track`, then its report: paper Table II), `airtrack eval
// results` / `eval --results F` (a results file in the AOT challenge format scored against a
// dataset's ground truth) and `airtrack eval thresholds` (the score thresholds chosen by a rule on
// the detector run's val flights, eval/threshold_choice.hpp).

#include <filesystem>
#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "core/config.hpp"
#include "eval/threshold_choice.hpp"
#include "eval/track_metrics.hpp"
#include "eval/track_report.hpp"
#include "jobs/track.hpp"

namespace airtrack::jobs {

/// A JSON file the user gave; an input error naming it when it does not parse.
Json read_json_input(const std::filesystem::path& file);

/// Scores an AOT results file (jobs/track.hpp's results format; a bare AOT img_name is looked up
/// across the flights) against the ground truth of `data`. Only flights with at least one entry are
/// scored; their frames without an entry count as frames without detections. An input error
/// naming the file, and the entry for a malformed one (`results.json: [3]/detections/0/w: ...`),
/// an unknown image or an image listed twice.
eval::TrackMetrics score_results(const std::filesystem::path& results_json,
                                 const std::filesystem::path& data,
                                 const eval::TrackMetricsParams& params);

/// `airtrack eval`: track() into `out`, then `report.md` with the Table II layout (SC off /
/// SC on), the horizon split and the per-range tables, and the plots `p_track_vs_range.png`,
/// `range_error_vs_range.png` (eval/track_report.hpp).
TrackRun evaluate_chain(const TrackConfig& config, const TrackInputs& inputs,
                        const std::filesystem::path& out, bool overwrite = false,
                        c10::Device device = c10::Device(c10::kCPU),
                        const ChainModels* models = nullptr);

/// `airtrack eval --results F`: score_results into `out` (`metrics.json`: the TrackMetrics keys
/// of the one file, and the report with one column).
eval::TrackMetrics evaluate_results(const std::filesystem::path& results_json,
                                    const std::filesystem::path& data,
                                    const eval::TrackMetricsParams& params,
                                    const std::filesystem::path& out, bool overwrite = false);

inline constexpr const char* kThresholdsFile = "thresholds.json";
inline constexpr const char* kThresholdSweepPlot = "threshold_sweep.png";

struct ThresholdTuning {
  eval::ThresholdRule rule;
  TrackRun run;                         ///< the chain on the flights of inputs.split
  eval::ThresholdChoice sc_off, sc_on;  ///< sc_on: with a classifier only
};

/// `airtrack eval thresholds`: track() into `out` (normally on the detector run's val flights:
/// inputs.split "val"), then config.thresholds applied to its results at every candidate from
/// the decode threshold up, SC off and SC on separately. Writes `thresholds.json` (to_json plus
/// detector, classifier, data, split) and `threshold_sweep.png` (P and R vs threshold) beside
/// the chain's outputs.
ThresholdTuning tune_thresholds(const TrackConfig& config, const TrackInputs& inputs,
                                const std::filesystem::path& out, bool overwrite = false,
                                c10::Device device = c10::Device(c10::kCPU),
                                const ChainModels* models = nullptr);

/// `airtrack eval thresholds --inputs`: the same choice on a replay of an earlier run's
/// tracker_inputs.json (jobs/retrack.hpp: the tracker and intruder settings of `config`, no
/// network, seconds) into `out`, which then also holds that file. For another rule, other size
/// bands or a retuned tracker without running the detector again; the classifier's threshold is
/// the one that run used (written as null: the inputs do not record it).
ThresholdTuning retune_thresholds(const TrackConfig& config,
                                  const std::filesystem::path& inputs_json,
                                  const std::filesystem::path& data,
                                  const std::filesystem::path& out, bool overwrite = false);

/// TrackRun::classifier_threshold of a replay: not known.
inline constexpr double kUnknownClassifierThreshold = -1;

/// {rule, flights, frames, classifier_threshold (null without SC or unknown), sc_off, sc_on
/// (null without SC): eval::to_json(ThresholdChoice)}.
Json to_json(const ThresholdTuning& t);
/// The choice per column and its sweep table.
std::string format_tuning(const ThresholdTuning& t);

/// Sets config.metrics.score_threshold from a thresholds file's sc_off/threshold and
/// config.sc_on_score_threshold from its sc_on/threshold (-1 when it has none), and with size
/// bands metrics.size_edges_px, metrics.size_thresholds and sc_on_size_thresholds from their
/// size_edges_px and size_thresholds (cleared without). An input error naming the file and the
/// field for a file that is not one.
void apply_thresholds(const std::filesystem::path& file, TrackConfig& config);

}  // namespace airtrack::jobs
