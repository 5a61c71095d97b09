#include "pipeline/annotate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>

#include <opencv2/imgproc.hpp>

namespace airtrack::pipeline {
namespace {

constexpr int kMinBoxPx = 14;  // output px: a 3-px aircraft still gets a visible box
const cv::Scalar kTrack(0, 215, 255), kUntracked(160, 160, 160), kTruth(0, 200, 0),
    kWhite(255, 255, 255), kBlack(0, 0, 0);

void label(cv::Mat& img, const std::string& s, cv::Point at, const cv::Scalar& color,
           double scale = 0.5) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, kBlack, 3, cv::LINE_AA);
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, color, 1, cv::LINE_AA);
}

cv::Rect scaled_box(const Box& b, double s) {
  const double w = std::max(b.w * s, double(kMinBoxPx)), h = std::max(b.h * s, double(kMinBoxPx));
  return {int(std::lround(b.cx() * s - w / 2)), int(std::lround(b.cy() * s - h / 2)),
          int(std::lround(w)), int(std::lround(h))};
}

std::string number(const char* format, double v) {
  if (!std::isfinite(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, format, v);
  return b;
}

}  // namespace

cv::Mat annotate_frame(const cv::Mat& frame, const std::vector<Detection>& tracked,
                       const std::vector<IntruderEstimate>& estimates,
                       const std::vector<Box>& truth, const std::string& caption,
                       const AnnotateParams& params) {
  const double s = params.scale;
  cv::Mat gray = frame;
  if (frame.channels() == 3) cv::cvtColor(frame, gray, cv::COLOR_BGR2GRAY);
  cv::Mat small;
  cv::resize(gray, small, cv::Size(), s, s, s < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  cv::Mat out;
  cv::cvtColor(small, out, cv::COLOR_GRAY2BGR);

  if (params.truth)
    for (const Box& b : truth) cv::rectangle(out, scaled_box(b, s), kTruth, 1, cv::LINE_AA);

  std::map<std::int64_t, const IntruderEstimate*> by_id;
  for (const IntruderEstimate& e : estimates) by_id[e.track_id] = &e;

  // Tracked detections, the highest-scoring first (they get the insets).
  std::vector<const Detection*> order;
  for (const Detection& d : tracked) order.push_back(&d);
  std::stable_sort(order.begin(), order.end(),
                   [](const Detection* a, const Detection* b) { return a->score > b->score; });
  int insets = 0;
  std::vector<std::string> info;
  for (const Detection* d : order) {
    const bool has_id = d->track_id >= 0;
    const cv::Rect r = scaled_box(d->box, s);
    cv::rectangle(out, r, has_id ? kTrack : kUntracked, 2, cv::LINE_AA);
    if (!has_id) continue;
    label(out, "#" + std::to_string(d->track_id) + " " + number("%.2f", d->score),
          {r.x, std::max(12, r.y - 4)}, kTrack);

    if (insets < params.max_insets) {
      // A zoomed crop of the intruder, zero-padded at the frame edges.
      const int half = params.zoom_px / 2;
      const cv::Rect want(int(std::lround(d->box.cx())) - half,
                          int(std::lround(d->box.cy())) - half, params.zoom_px, params.zoom_px);
      const cv::Rect have = want & cv::Rect(0, 0, gray.cols, gray.rows);
      cv::Mat crop(params.zoom_px, params.zoom_px, CV_8UC1, cv::Scalar(0));
      if (have.area() > 0) gray(have).copyTo(crop(have - want.tl()));
      cv::Mat zoom, zoom_bgr;
      cv::resize(crop, zoom, cv::Size(params.zoom_size, params.zoom_size), 0, 0, cv::INTER_NEAREST);
      cv::cvtColor(zoom, zoom_bgr, cv::COLOR_GRAY2BGR);
      const int margin = 8;
      const cv::Rect place(margin + insets * (params.zoom_size + margin), margin, params.zoom_size,
                           params.zoom_size);
      if ((place & cv::Rect(0, 0, out.cols, out.rows)) == place) {
        zoom_bgr.copyTo(out(place));
        cv::rectangle(out, place, kTrack, 2);
        label(out, "#" + std::to_string(d->track_id), {place.x + 4, place.y + 18}, kTrack);
        cv::line(out, {place.x + place.width / 2, place.y + place.height}, {r.x + r.width / 2, r.y},
                 kTrack, 1, cv::LINE_AA);
        ++insets;
      }
    }
    std::string line = "#" + std::to_string(d->track_id);
    if (auto it = by_id.find(d->track_id); it != by_id.end()) {
      const IntruderEstimate& e = *it->second;
      line += "  range " + number("%.0f m", e.range_m) + "  rate " +
              number("%.2f deg/s", e.updates >= 2 ? e.angular_rate_deg_s : NAN) + "  tCPA " +
              number("%.1f s", e.tcpa_s);
    }
    info.push_back(line);
  }

  // The info box, bottom left, above the caption.
  const int line_h = 20, pad = 6;
  if (!info.empty()) {
    int width = 0, baseline = 0;
    for (const auto& l : info)
      width =
          std::max(width, cv::getTextSize(l, cv::FONT_HERSHEY_SIMPLEX, 0.5, 1, &baseline).width);
    const int h = int(info.size()) * line_h + 2 * pad;
    const cv::Rect box(8, std::max(0, out.rows - h - 36), std::min(width + 2 * pad, out.cols - 8),
                       h);
    cv::Mat roi = out(box & cv::Rect(0, 0, out.cols, out.rows));
    roi *= 0.35;
    for (std::size_t i = 0; i < info.size(); ++i)
      label(out, info[i], {box.x + pad, box.y + pad + 14 + int(i) * line_h}, kWhite);
  }
  if (!caption.empty()) label(out, caption, {8, out.rows - 12}, kWhite);
  return out;
}

}  // namespace airtrack::pipeline
