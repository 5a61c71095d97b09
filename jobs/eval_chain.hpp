#pragma once
// `airtrack eval` (the chain run by `track`, then its report: paper Table II) and `airtrack eval
// results` / `eval --results F` (a results file in the AOT challenge format scored against a
// dataset's ground truth).

#include <filesystem>
#include <vector>

#include <c10/core/Device.h>

#include "eval/track_metrics.hpp"
#include "eval/track_report.hpp"
#include "jobs/track.hpp"

namespace airtrack::jobs {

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

}  // namespace airtrack::jobs
