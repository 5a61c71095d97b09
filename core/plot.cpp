#include "core/plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace airtrack::plot {
namespace {

constexpr int kLeft = 80, kRight = 20, kTop = 40, kBottom = 60;
const cv::Scalar kBlack(0, 0, 0), kGrid(215, 215, 215);

void text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.45,
          const cv::Scalar& color = kBlack) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, color, 1, cv::LINE_AA);
}

int text_width(const std::string& s, double scale = 0.45) {
  int baseline = 0;
  return cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline).width;
}

/// A tick spacing of 1, 2 or 5 x 10^k giving about `target` intervals over [lo, hi].
double nice_step(double lo, double hi, int target) {
  const double raw = (hi - lo) / target;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double m : {1.0, 2.0, 5.0})
    if (m * p >= raw) return m * p;
  return 10 * p;
}

std::string number(double v) {
  char b[32];
  if (v != 0 && (std::abs(v) >= 1e5 || std::abs(v) < 1e-3))
    std::snprintf(b, sizeof b, "%.0e", v);
  else
    std::snprintf(b, sizeof b, "%g", v);
  return b;
}

}  // namespace

cv::Mat render(const Chart& chart) {
  const int W = chart.width, H = chart.height;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  auto ty = [&](double y) { return chart.log_y ? std::log10(y) : y; };
  auto usable = [&](double y) { return std::isfinite(y) && (!chart.log_y || y > 0); };

  double x_lo = 1e300, x_hi = -1e300, y_lo = 1e300, y_hi = -1e300;
  for (const Series& s : chart.series)
    for (const cv::Point2d& p : s.points) {
      if (!std::isfinite(p.x) || !usable(p.y)) continue;
      x_lo = std::min(x_lo, p.x), x_hi = std::max(x_hi, p.x);
      y_lo = std::min(y_lo, ty(p.y)), y_hi = std::max(y_hi, ty(p.y));
    }
  for (const ReferenceLine& r : chart.references)
    if (usable(r.y)) y_lo = std::min(y_lo, ty(r.y)), y_hi = std::max(y_hi, ty(r.y));
  if (chart.x_min) x_lo = *chart.x_min;
  if (chart.x_max) x_hi = *chart.x_max;
  if (chart.y_min) y_lo = ty(*chart.y_min);
  if (chart.y_max) y_hi = ty(*chart.y_max);
  if (!(x_lo < x_hi)) x_lo = std::isfinite(x_lo) && x_lo < 1e299 ? x_lo - 1 : 0, x_hi = x_lo + 2;
  if (!(y_lo < y_hi)) y_lo = std::isfinite(y_lo) && y_lo < 1e299 ? y_lo - 1 : 0, y_hi = y_lo + 2;
  if (chart.log_y) y_lo = std::floor(y_lo), y_hi = std::max(std::ceil(y_hi), y_lo + 1);

  const int pw = W - kLeft - kRight, ph = H - kTop - kBottom;
  auto to_x = [&](double x) { return int(std::lround(kLeft + (x - x_lo) / (x_hi - x_lo) * pw)); };
  auto to_px = [&](double x, double y) {
    return cv::Point(to_x(x), int(std::lround(kTop + (y_hi - ty(y)) / (y_hi - y_lo) * ph)));
  };

  // Grid and tick labels.
  if (chart.log_y) {
    for (double d = y_lo; d <= y_hi + 1e-9; d += 1) {
      const int y = to_px(x_lo, std::pow(10.0, d)).y;
      cv::line(img, {kLeft, y}, {W - kRight, y}, kGrid, 1);
      text(img, "1e" + std::to_string(int(d)), {kLeft - 45, y + 5});
    }
  } else {
    const double step = nice_step(y_lo, y_hi, 6);
    for (double v = std::ceil(y_lo / step) * step; v <= y_hi + 1e-9 * step; v += step) {
      const int y = to_px(x_lo, v).y;
      cv::line(img, {kLeft, y}, {W - kRight, y}, kGrid, 1);
      const std::string s = number(std::abs(v) < 1e-12 * step ? 0.0 : v);
      text(img, s, {kLeft - 8 - text_width(s), y + 5});
    }
  }
  if (!chart.x_tick_labels.empty()) {
    for (std::size_t i = 0; i < chart.x_tick_labels.size(); ++i) {
      const int x = to_x(double(i));
      const std::string& s = chart.x_tick_labels[i];
      text(img, s, {x - text_width(s, 0.4) / 2, H - kBottom + 18}, 0.4);
    }
  } else {
    const double step = nice_step(x_lo, x_hi, 8);
    for (double v = std::ceil(x_lo / step) * step; v <= x_hi + 1e-9 * step; v += step) {
      const int x = to_x(v);
      cv::line(img, {x, kTop}, {x, H - kBottom}, kGrid, 1);
      const std::string s = number(std::abs(v) < 1e-12 * step ? 0.0 : v);
      text(img, s, {x - text_width(s) / 2, H - kBottom + 18});
    }
  }
  cv::rectangle(img, {kLeft, kTop}, {W - kRight, H - kBottom}, kBlack, 1);
  text(img, chart.title, {kLeft, 25}, 0.6);
  text(img, chart.x_label, {kLeft + pw / 2 - text_width(chart.x_label) / 2, H - 18});
  if (!chart.y_label.empty()) {
    // Vertical y label: drawn horizontally, then rotated into place.
    const int tw = text_width(chart.y_label) + 4;
    cv::Mat label(20, tw, CV_8UC3, cv::Scalar(255, 255, 255));
    text(label, chart.y_label, {2, 15});
    cv::rotate(label, label, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int y0 = std::max(0, kTop + ph / 2 - tw / 2);
    if (y0 + label.rows <= H) label.copyTo(img(cv::Rect(4, y0, label.cols, label.rows)));
  }

  // Everything drawn in the data area is clipped to it.
  cv::Mat area = img(cv::Rect(kLeft + 1, kTop + 1, pw - 1, ph - 1));
  const cv::Point shift(-(kLeft + 1), -(kTop + 1));
  for (const ReferenceLine& r : chart.references) {
    if (!usable(r.y)) continue;
    const int y = to_px(x_lo, r.y).y + shift.y;
    for (int x = 0; x < area.cols; x += 12)
      cv::line(area, {x, y}, {std::min(x + 6, area.cols - 1), y}, r.color, 2);
    text(area, r.label, {area.cols - text_width(r.label) - 6, y - 6}, 0.45, r.color);
  }
  for (const Series& s : chart.series) {
    std::vector<cv::Point> pts;
    for (const cv::Point2d& p : s.points)
      if (std::isfinite(p.x) && usable(p.y)) pts.push_back(to_px(p.x, p.y) + shift);
    if (s.line && pts.size() >= 2) cv::polylines(area, pts, false, s.color, 2, cv::LINE_AA);
    if (s.markers)
      for (const cv::Point& p : pts) cv::circle(area, p, 4, s.color, -1, cv::LINE_AA);
  }

  // Legend, in the top margin right of the title, right-aligned: never over the data.
  int lx = W - kRight;
  for (auto it = chart.series.rbegin(); it != chart.series.rend(); ++it) {
    if (it->name.empty()) continue;
    lx -= text_width(it->name) + 28;
    cv::line(img, {lx, 20}, {lx + 22, 20}, it->color, 2, cv::LINE_AA);
    text(img, it->name, {lx + 26, 25}, 0.45, it->color);
    lx -= 16;
  }
  return img;
}

std::string render_png(const Chart& chart) {
  std::vector<uchar> png;
  cv::imencode(".png", render(chart), png);
  return std::string(png.begin(), png.end());
}

}  // namespace airtrack::plot
