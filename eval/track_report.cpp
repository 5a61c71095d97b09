#include "eval/track_report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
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

/// "lo-hi" of a defined interval, "-" otherwise.
std::string fmt(const Interval& i, const char* format = "%.3f") {
  if (!std::isfinite(i.lo)) return "-";
  return fmt(i.lo, format) + "-" + fmt(i.hi, format);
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
      {"  95 % interval", [](const TrackMetrics& m) { return fmt(m.precision_ci); }},
      {"  95 % over flights", [](const TrackMetrics& m) { return fmt(m.precision_ci_flights); }},
      {"R", [](const TrackMetrics& m) { return fmt(m.recall); }},
      {"  95 % interval", [](const TrackMetrics& m) { return fmt(m.recall_ci); }},
      {"  95 % over flights", [](const TrackMetrics& m) { return fmt(m.recall_ci_flights); }},
      {"EDR", [](const TrackMetrics& m) { return fmt(m.edr); }},
      {"  95 % interval", [](const TrackMetrics& m) { return fmt(m.edr_ci); }},
      {"FPPI", [](const TrackMetrics& m) { return fmt(m.fppi); }},
      {"  95 % over flights", [](const TrackMetrics& m) { return fmt(m.fppi_ci_flights); }},
      {"IDSPI", [](const TrackMetrics& m) { return fmt(m.idspi); }},
      {"ARE (deg/s)", [](const TrackMetrics& m) { return fmt(m.are_deg_s, "%.3f"); }},
      {"AOT EDR@300m", [](const TrackMetrics& m) { return fmt(m.aot.edr_300); }},
      {"AOT HFAR (/h)", [](const TrackMetrics& m) { return fmt(m.aot.hfar, "%.2f"); }},
      {"AOT AFDR", [](const TrackMetrics& m) { return fmt(m.aot.afdr); }},
      {"AOT FPPI", [](const TrackMetrics& m) { return fmt(m.aot.fppi); }},
      {"frames", [](const TrackMetrics& m) { return std::to_string(m.frames); }},
      {"objects / flights",
       [](const TrackMetrics& m) {
         return std::to_string(m.objects) + " / " + std::to_string(m.flights);
       }},
      {"encounters (paper, observable / AOT)",
       [](const TrackMetrics& m) {
         return std::to_string(m.encounters) + ", " + std::to_string(m.observable_encounters) +
                " / " + std::to_string(m.aot.encounters);
       }},
  };
  return rows;
}

/// The false-positive sources, most first (ties by name).
std::vector<std::pair<std::string, std::int64_t>> sources_by_count(const TrackMetrics& m) {
  std::vector<std::pair<std::string, std::int64_t>> v(m.false_positives_by_source.begin(),
                                                      m.false_positives_by_source.end());
  std::stable_sort(v.begin(), v.end(),
                   [](const auto& a, const auto& b) { return a.second > b.second; });
  return v;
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
  // What the false positives lie on, where the data's sidecars say.
  for (const auto& c : columns) {
    if (c.metrics.false_positives_by_source.empty()) continue;
    o << "false positives by source (" << c.name << "):";
    const char* sep = " ";
    for (const auto& [source, n] : sources_by_count(c.metrics)) {
      o << sep << source << " " << n;
      sep = ", ";
    }
    o << "\n";
  }
  // P(track) by range with its interval; objects and frames are the truth's (every column's).
  if (columns.empty() || columns.front().metrics.by_range.empty()) return o.str();
  auto row = [&](std::string s) {  // one line, without trailing blanks
    s.erase(s.find_last_not_of(' ') + 1);
    o << s << "\n";
  };
  std::snprintf(line, sizeof line, "%-18s %8s %8s", "P(track) by range", "objects", "frames");
  std::string head = line;
  for (const auto& c : columns) {
    std::snprintf(line, sizeof line, "  %-19s", c.name.c_str());
    head += line;
  }
  row(head);
  const auto& bins = columns.front().metrics.by_range;
  for (std::size_t b = 0; b < bins.size(); ++b) {
    std::snprintf(line, sizeof line, "%-18s %8lld %8lld", (bin_label(bins[b]) + " m").c_str(),
                  (long long)bins[b].objects, (long long)bins[b].truth);
    std::string r = line;
    for (const auto& c : columns) {
      const RangeTrackBin& m = c.metrics.by_range[b];
      const std::string v =
          fmt(m.p_track, "%.3f") +
          (std::isfinite(m.p_track_ci.lo) ? " [" + fmt(m.p_track_ci, "%.2f") + "]" : "");
      std::snprintf(line, sizeof line, "  %-19s", v.c_str());
      r += line;
    }
    row(r);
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

  std::set<std::string> sources;
  for (const auto& c : columns)
    for (const auto& [s, n] : c.metrics.false_positives_by_source) sources.insert(s);
  if (!sources.empty()) {
    o << "\n## False positives by source (the sidecars' distractors and unlabelled objects)\n\n";
    header("source", {""});
    for (const std::string& s : sources) {
      o << "| " << s;
      for (const auto& c : columns) {
        const auto it = c.metrics.false_positives_by_source.find(s);
        o << " | " << (it == c.metrics.false_positives_by_source.end() ? 0 : it->second);
      }
      o << " |\n";
    }
  }

  o << "\n## By range (planned aircraft; ASTM F3442: P(track) >= 0.95, range error <= 15 %)\n\n";
  header("range (m)", {"objects", "frames", "P(track)", "95 % interval", "median range error"});
  const std::size_t bins = columns.empty() ? 0 : columns.front().metrics.by_range.size();
  for (std::size_t b = 0; b < bins; ++b) {
    o << "| " << bin_label(columns.front().metrics.by_range[b]);
    for (const auto& c : columns) {
      const RangeTrackBin& r = c.metrics.by_range[b];
      o << " | " << r.objects << " | " << r.truth << " | " << fmt(r.p_track, "%.3f") << " | "
        << fmt(r.p_track_ci) << " | " << fmt(r.median_range_error, "%.3f");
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
