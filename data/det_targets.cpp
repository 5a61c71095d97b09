#include "data/det_targets.hpp"

#include <algorithm>
#include <cmath>

namespace airtrack::data {

double gaussian_radius(double height, double width, double min_overlap) {
  // CenterNet's three cases (a corner pair displaced by r): both corners moved outward, both
  // inward, one in and one out. Each solves a r^2 + b r + c = 0 and takes (b + sqrt(disc)) / 2.
  const double sum = height + width, area = height * width;
  const double b1 = sum, c1 = area * (1 - min_overlap) / (1 + min_overlap);
  const double r1 = (b1 + std::sqrt(b1 * b1 - 4 * c1)) / 2;
  const double a2 = 4, b2 = 2 * sum, c2 = (1 - min_overlap) * area;
  const double r2 = (b2 + std::sqrt(b2 * b2 - 4 * a2 * c2)) / 2;
  const double a3 = 4 * min_overlap, b3 = -2 * min_overlap * sum, c3 = (min_overlap - 1) * area;
  const double r3 = (b3 + std::sqrt(b3 * b3 - 4 * a3 * c3)) / 2;
  return std::min({r1, r2, r3});
}

void draw_gaussian(cv::Mat& heatmap, cv::Point centre, int radius) {
  draw_gaussian(heatmap, centre, radius, radius);
}

void draw_gaussian(cv::Mat& heatmap, cv::Point centre, int radius_x, int radius_y) {
  CV_Assert(heatmap.type() == CV_32FC1);
  if (radius_x < 0 || radius_y < 0) return;
  const double sx = (2 * radius_x + 1) / 6.0, sy = (2 * radius_y + 1) / 6.0;
  const int x0 = std::max(centre.x - radius_x, 0),
            x1 = std::min(centre.x + radius_x, heatmap.cols - 1);
  const int y0 = std::max(centre.y - radius_y, 0),
            y1 = std::min(centre.y + radius_y, heatmap.rows - 1);
  for (int y = y0; y <= y1; ++y) {
    float* row = heatmap.ptr<float>(y);
    const int dy = y - centre.y;
    for (int x = x0; x <= x1; ++x) {
      const int dx = x - centre.x;
      // exp(-0) is exactly 1, so the centre is a positive of the focal loss (target == 1).
      const float g = float(std::exp(-(dx * dx) / (2 * sx * sx) - (dy * dy) / (2 * sy * sy)));
      row[x] = std::max(row[x], g);
    }
  }
}

DetTargets render_targets(const std::vector<TargetObject>& objects, cv::Size crop_size,
                          const TargetParams& params) {
  CV_Assert(crop_size.width > 0 && crop_size.height > 0 && params.stride > 0 &&
            params.max_objects > 0);
  const int s = params.stride;
  const int w8 = (crop_size.width + s - 1) / s, h8 = (crop_size.height + s - 1) / s;
  const std::size_t m = std::size_t(params.max_objects);
  DetTargets t;
  t.heatmap = cv::Mat::zeros(h8, w8, CV_32FC1);
  t.index.assign(m, 0);
  t.size.assign(2 * m, 0.f);
  t.offset.assign(2 * m, 0.f);
  t.track.assign(2 * m, 0.f);
  t.log_range.assign(m, 0.f);
  t.reg_mask.assign(m, 0);
  t.track_mask.assign(m, 0);
  t.range_mask.assign(m, 0);

  for (const TargetObject& o : objects) {
    const double cx = o.box.cx(), cy = o.box.cy();
    if (!(cx >= 0 && cx < crop_size.width && cy >= 0 && cy < crop_size.height)) continue;
    // Paper III-B: a minimum box for rendering; the size target uses the same box so that the
    // decoded box of a tiny object is the box the heatmap was drawn for.
    const double w = std::max(o.box.w, params.min_box_px) / s;
    const double h = std::max(o.box.h, params.min_box_px) / s;
    int rx, ry;
    if (params.shape == "elliptical") {
      rx = std::max(params.min_radius, int(std::floor(params.alpha * w / 2)));
      ry = std::max(params.min_radius, int(std::floor(params.alpha * h / 2)));
    } else {
      rx = ry =
          std::max(params.min_radius, int(std::floor(gaussian_radius(h, w, params.min_overlap))));
    }
    const double fx = cx / s, fy = cy / s;
    // Clamped only against the rounding of c / s for c just under the crop edge.
    const int gx = std::min(int(std::floor(fx)), w8 - 1),
              gy = std::min(int(std::floor(fy)), h8 - 1);
    draw_gaussian(t.heatmap, {gx, gy}, rx, ry);
    if (t.count == params.max_objects) continue;

    const std::size_t k = std::size_t(t.count++);
    t.index[k] = std::int64_t(gy) * w8 + gx;
    t.size[2 * k] = float(w);
    t.size[2 * k + 1] = float(h);
    t.offset[2 * k] = float(fx - gx);
    t.offset[2 * k + 1] = float(fy - gy);
    t.reg_mask[k] = 1;
    if (o.prev_centre) {
      t.track[2 * k] = float((o.prev_centre->x - cx) / s);
      t.track[2 * k + 1] = float((o.prev_centre->y - cy) / s);
      t.track_mask[k] = 1;
    }
    if (std::isfinite(o.range_m) && o.range_m > 0) {
      t.log_range[k] = std::log(o.range_m);
      t.range_mask[k] = 1;
    }
  }
  return t;
}

}  // namespace airtrack::data
