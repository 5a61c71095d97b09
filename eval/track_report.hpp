#pragma once
// How tracking metrics (eval/track_metrics.hpp) are shown: the paper's Table II layout (one row
// per metric, one column per branch: SC off, SC on) as text, the above / below horizon split
// (Table III), P(track) and median range error per range bin (Figs. 4-5, with the ASTM F3442
// lines: P(track) >= 95 %, range error <= 15 %), as a markdown report with PNG plots.

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "core/plot.hpp"
#include "eval/track_metrics.hpp"

namespace airtrack::eval {

/// One column of the tables: a branch of the chain and its metrics.
struct ReportColumn {
  std::string name;  ///< "SC off", "SC on", "results"
  TrackMetrics metrics;
};

/// Table II layout, fixed width: P, R, EDR (each with its 95 % Wilson interval), FPPI, IDSPI,
/// ARE (deg/s), then the AOT metrics (EDR at 300 m, HFAR per hour, AFDR, FPPI), the frame,
/// object, flight and encounter counts; then P(track) per range bin with its interval and the
/// objects and frames behind it. Undefined values as "-".
std::string format_track_table(const std::vector<ReportColumn>& columns);

/// P(track) per range bin, one series per column, the 95 % line; x: the bins as labels.
plot::Chart p_track_chart(const std::vector<ReportColumn>& columns);
/// Median relative range error per range bin, one series per column, the 15 % line.
plot::Chart range_error_chart(const std::vector<ReportColumn>& columns);

/// The file names write_track_report writes.
inline constexpr const char* kReportFile = "report.md";
inline constexpr const char* kPTrackPlot = "p_track_vs_range.png";
inline constexpr const char* kRangeErrorPlot = "range_error_vs_range.png";

/// Markdown: `title`, the `facts` (label, value) as a list (models, data, frames, speed), the
/// Table II layout, the horizon split, the per-bin table and the two plots (linked by file name).
std::string markdown_report(const std::string& title,
                            const std::vector<std::pair<std::string, std::string>>& facts,
                            const std::vector<ReportColumn>& columns);

/// Writes report.md and the two plots into `dir` (each atomically).
void write_track_report(const std::filesystem::path& dir, const std::string& title,
                        const std::vector<std::pair<std::string, std::string>>& facts,
                        const std::vector<ReportColumn>& columns);

}  // namespace airtrack::eval
