#include "eval/track_report.hpp"

#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/fs.hpp"

namespace airtrack::eval {
namespace {

std::string fmt(double v, const char* format = "%.4f") {
  if (!std::isfinite(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, format, v);
  return b;
}

std::string bin_label(const RangeTrackBin& b) {
  char s[48];
  std::snprintf(s, sizeof s, "%g-%g", b.lo, b.hi);
  return s;
}

/// The Table II rows: label and value of a TrackMetrics.
struct Row {
  const char* label;
  std::string (*value)(const TrackMetrics&);
};

const std::vector<Row>& table_rows() {
  static const std::vector<Row> rows = {
      {"P", [](const TrackMetrics& m) { return fmt(m.precision); }},
      {"R", [](const TrackMetrics& m) { return fmt(m.recall); }},
      {"EDR", [](const TrackMetrics& m) { return fmt(m.edr); }},
      {"FPPI", [](const TrackMetrics& m) { return fmt(m.fppi); }},
      {"IDSPI", [](const TrackMetrics& m) { return fmt(m.idspi); }},
      {"ARE (deg/s)", [](const TrackMetrics& m) { return fmt(m.are_deg_s, "%.3f"); }},
      {"AOT EDR@300m", [](const TrackMetrics& m) { return fmt(m.aot.edr_300); }},
      {"AOT HFAR (/h)", [](const TrackMetrics& m) { return fmt(m.aot.hfar, "%.2f"); }},
      {"AOT AFDR", [](const TrackMetrics& m) { return fmt(m.aot.afdr); }},
      {"AOT FPPI", [](const TrackMetrics& m) { return fmt(m.aot.fppi); }},
      {"frames", [](const TrackMetrics& m) { return std::to_string(m.frames); }},
      {"encounters (paper / AOT)",
       [](const TrackMetrics& m) {
         return std::to_string(m.encounters) + " / " + std::to_string(m.aot.encounters);
       }},
  };
  return rows;
}

const cv::Scalar kColors[] = {{200, 80, 0}, {0, 140, 0}, {160, 0, 160}, {0, 120, 220}};

plot::Chart bin_chart(const std::vector<ReportColumn>& columns, const char* title,
                      const char* y_label, double (*value)(const RangeTrackBin&)) {
  plot::Chart c;
  c.title = title;
  c.x_label = "range (m)";
  c.y_label = y_label;
  if (!columns.empty())
    for (const RangeTrackBin& b : columns.front().metrics.by_range)
      c.x_tick_labels.push_back(bin_label(b));
  c.x_min = -0.5;
  c.x_max = double(c.x_tick_labels.size()) - 0.5;
  for (std::size_t i = 0; i < columns.size(); ++i) {
    plot::Series s;
    s.name = columns[i].name;
    s.color = kColors[i % 4];
    const auto& bins = columns[i].metrics.by_range;
    for (std::size_t b = 0; b < bins.size(); ++b) s.points.push_back({double(b), value(bins[b])});
    c.series.push_back(std::move(s));
  }
  return c;
}

}  // namespace

std::string format_track_table(const std::vector<ReportColumn>& columns) {
  std::ostringstream o;
  char line[160];
  std::snprintf(line, sizeof line, "%-26s", "");
  o << line;
  for (const auto& c : columns) {
    std::snprintf(line, sizeof line, " %12s", c.name.c_str());
    o << line;
  }
  o << "\n";
  for (const Row& r : table_rows()) {
    std::snprintf(line, sizeof line, "%-26s", r.label);
    o << line;
    for (const auto& c : columns) {
      std::snprintf(line, sizeof line, " %12s", r.value(c.metrics).c_str());
      o << line;
    }
    o << "\n";
  }
  return o.str();
}

plot::Chart p_track_chart(const std::vector<ReportColumn>& columns) {
  plot::Chart c = bin_chart(columns, "P(track) vs range (planned aircraft)", "P(track)",
                            [](const RangeTrackBin& b) { return b.p_track; });
  c.y_min = 0;
  c.y_max = 1.05;
  c.references.push_back({0.95, "95 % (ASTM F3442)", {0, 0, 220}});
  return c;
}

plot::Chart range_error_chart(const std::vector<ReportColumn>& columns) {
  plot::Chart c = bin_chart(columns, "Median range error vs range", "|r_est - r| / r",
                            [](const RangeTrackBin& b) { return b.median_range_error; });
  c.y_min = 0;
  c.references.push_back({0.15, "15 % (ASTM F3442)", {0, 0, 220}});
  return c;
}

std::string markdown_report(const std::string& title,
                            const std::vector<std::pair<std::string, std::string>>& facts,
                            const std::vector<ReportColumn>& columns) {
  std::ostringstream o;
  o << "# " << title << "\n\n";
  for (const auto& [k, v] : facts) o << "- " << k << ": " << v << "\n";
  if (!facts.empty()) o << "\n";

  auto header = [&](const std::string& first, const std::vector<std::string>& per_column) {
    o << "| " << first;
    for (const auto& c : columns)
      for (const auto& h : per_column) o << " | " << h << (h.empty() ? "" : " ") << c.name;
    o << " |\n|---";
    for (std::size_t i = 0; i < columns.size() * per_column.size(); ++i) o << "|---:";
    o << "|\n";
  };

  o << "## Table II layout (paper metrics, then the AOT challenge's)\n\n";
  header("metric", {""});
  for (const Row& r : table_rows()) {
    o << "| " << r.label;
    for (const auto& c : columns) o << " | " << r.value(c.metrics);
    o << " |\n";
  }

  o << "\n## Above / below the horizon (paper Table III)\n\n";
  header("objects", {"P", "R"});
  for (const auto& [name, pick] :
       std::vector<std::pair<const char*, const HorizonSplit& (*)(const TrackMetrics&)>>{
           {"above", [](const TrackMetrics& m) -> const HorizonSplit& { return m.above; }},
           {"below", [](const TrackMetrics& m) -> const HorizonSplit& { return m.below; }}}) {
    o << "| " << name;
    for (const auto& c : columns)
      o << " | " << fmt(pick(c.metrics).precision) << " | " << fmt(pick(c.metrics).recall);
    o << " |\n";
  }

  o << "\n## By range (planned aircraft; ASTM F3442: P(track) >= 0.95, range error <= 15 %)\n\n";
  header("range (m)", {"objects", "P(track)", "median range error"});
  const std::size_t bins = columns.empty() ? 0 : columns.front().metrics.by_range.size();
  for (std::size_t b = 0; b < bins; ++b) {
    o << "| " << bin_label(columns.front().metrics.by_range[b]);
    for (const auto& c : columns) {
      const RangeTrackBin& r = c.metrics.by_range[b];
      o << " | " << r.truth << " | " << fmt(r.p_track, "%.3f") << " | "
        << fmt(r.median_range_error, "%.3f");
    }
    o << " |\n";
  }
  o << "\n![P(track) vs range](" << kPTrackPlot << ")\n\n![Range error vs range]("
    << kRangeErrorPlot << ")\n";
  return o.str();
}

void write_track_report(const std::filesystem::path& dir, const std::string& title,
                        const std::vector<std::pair<std::string, std::string>>& facts,
                        const std::vector<ReportColumn>& columns) {
  write_file_atomic(dir / kPTrackPlot, plot::render_png(p_track_chart(columns)));
  write_file_atomic(dir / kRangeErrorPlot, plot::render_png(range_error_chart(columns)));
  write_file_atomic(dir / kReportFile, markdown_report(title, facts, columns));
}

}  // namespace airtrack::eval
