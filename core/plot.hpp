#pragma once
// Small line charts as PNG files, drawn with OpenCV (no plotting dependency): the loss curves of
// the trainers and the evaluation plots (P(track) vs range, range error vs range). A chart is a
// value: series of (x, y) points, optional horizontal reference lines, axis labels and ranges.

#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace airtrack::plot {

struct Series {
  std::string name;                 ///< legend entry; empty: none
  std::vector<cv::Point2d> points;  ///< data coordinates; non-finite y values are skipped
  cv::Scalar color{200, 80, 0};     ///< BGR
  bool line = true;                 ///< join the points
  bool markers = true;              ///< a dot at each point
};

/// A horizontal line across the plot at data value `y` (e.g. the 15 % ASTM limit).
struct ReferenceLine {
  double y = 0;
  std::string label;
  cv::Scalar color{0, 0, 220};
};

struct Chart {
  std::string title, x_label, y_label;
  std::vector<Series> series;
  std::vector<ReferenceLine> references;
  /// Axis ranges; unset: the data's (with the references), and [lo - 1, lo + 1] when flat.
  std::optional<double> x_min, x_max, y_min, y_max;
  bool log_y = false;  ///< log10 y axis (non-positive values skipped)
  /// Labels of the x ticks (one per entry at x = index) instead of numbers: for bar-like
  /// categories such as range bins.
  std::vector<std::string> x_tick_labels;
  int width = 800, height = 500;
};

/// The chart as a BGR image of chart.width x chart.height.
cv::Mat render(const Chart& chart);
/// PNG bytes of render(chart), for core/fs.hpp write_file_atomic.
std::string render_png(const Chart& chart);

}  // namespace airtrack::plot
