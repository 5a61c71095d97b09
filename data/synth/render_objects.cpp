#include "data/synth/render_objects.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "data/synth/render_scene.hpp"

namespace airtrack::data::synth {
namespace {

ModelPart box(cv::Vec3d c, cv::Vec3d half, float alpha = 1.0f,
              const cv::Matx33d& R = cv::Matx33d::eye()) {
  ModelPart p;
  p.alpha = alpha;
  for (int i = 0; i < 8; ++i) {
    const cv::Vec3d o((i & 1 ? 1 : -1) * half[0], (i & 2 ? 1 : -1) * half[1],
                      (i & 4 ? 1 : -1) * half[2]);
    p.points.push_back(c + R * o);
  }
  return p;
}

/// Horizontal disc (rotor) of radius r, drawn see-through.
ModelPart disc(cv::Vec3d c, double r, float alpha) {
  ModelPart p;
  p.alpha = alpha;
  for (int i = 0; i < 16; ++i) {
    const double a = 6.283185307179586 * i / 16;
    p.points.push_back(c + cv::Vec3d(r * std::cos(a), r * std::sin(a), 0));
  }
  return p;
}

cv::Matx33d rot_x(double a) {
  return {1, 0, 0, 0, std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a)};
}
cv::Matx33d rot_z(double a) {
  return {std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1};
}

}  // namespace

Model airplane_model(double s) {
  return {
      box({0.05 * s, 0, 0}, {0.30 * s, 0.055 * s, 0.07 * s}),            // cabin and nose
      box({-0.30 * s, 0, -0.02 * s}, {0.12 * s, 0.025 * s, 0.035 * s}),  // tail cone
      box({0.08 * s, 0, -0.085 * s}, {0.075 * s, 0.5 * s, 0.01 * s}),    // high wing
      box({-0.38 * s, 0, -0.03 * s}, {0.045 * s, 0.16 * s, 0.006 * s}),  // horizontal stabiliser
      box({-0.39 * s, 0, -0.11 * s}, {0.05 * s, 0.006 * s, 0.08 * s}),   // fin
  };
}

Model helicopter_model(double d) {
  return {
      disc({0.02 * d, 0, -0.17 * d}, 0.5 * d, 0.22f),                    // main rotor (blurred)
      box({0.08 * d, 0, 0}, {0.2 * d, 0.08 * d, 0.1 * d}),               // cabin
      box({-0.36 * d, 0, -0.05 * d}, {0.24 * d, 0.018 * d, 0.018 * d}),  // tail boom
      box({-0.58 * d, 0, -0.1 * d}, {0.03 * d, 0.005 * d, 0.07 * d}),    // tail fin
      box({0.08 * d, 0, 0.13 * d}, {0.2 * d, 0.09 * d, 0.008 * d}),      // skids
  };
}

Model drone_model(double s) {
  Model m;
  const double arm = 0.5 * s - 0.12 * s;
  for (int i = 0; i < 4; ++i) {
    const double a = 0.785398 + 1.570796 * i;
    m.push_back(disc({arm * std::cos(a), arm * std::sin(a), -0.04 * s}, 0.12 * s, 0.3f));
  }
  m.push_back(box({0, 0, 0}, {0.36 * s, 0.02 * s, 0.015 * s}, 1.0f, rot_z(0.785398)));
  m.push_back(box({0, 0, 0}, {0.36 * s, 0.02 * s, 0.015 * s}, 1.0f, rot_z(-0.785398)));
  m.push_back(box({0, 0, 0.01 * s}, {0.1 * s, 0.08 * s, 0.05 * s}));
  return m;
}

Model cuboid_model(double length, double width, double height) {
  return {box({0, 0, -0.5 * height}, {0.5 * length, 0.5 * width, 0.5 * height})};
}

Model bird_model(double s, double flap) {
  const double half = 0.25 * s;
  return {
      box({0, 0, 0}, {0.22 * s, 0.05 * s, 0.05 * s}),
      // Each wing hinges at the body; "up" is -z, so a raised right wing rotates by -flap about x.
      box(rot_x(-flap) * cv::Vec3d(0, half, 0), {0.07 * s, half, 0.006 * s}, 1.0f, rot_x(-flap)),
      box(rot_x(flap) * cv::Vec3d(0, -half, 0), {0.07 * s, half, 0.006 * s}, 1.0f, rot_x(flap)),
  };
}

Silhouette project_model(const Model& model, const cv::Matx33d& R_wb, const cv::Vec3d& position,
                         const PinholeCamera& camera, const Pose& pose) {
  Silhouette s;
  s.in_front = true;
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  std::vector<cv::Point2f> pts;
  for (const ModelPart& part : model) {
    pts.clear();
    for (cv::Vec3d p : part.points) {
      const cv::Vec3d pc = pose.to_camera(position + R_wb * p);
      if (pc[2] < 1.0) {
        s.in_front = false;
        return s;
      }
      const cv::Point2d q = camera.project(pc);
      x0 = std::min(x0, q.x), y0 = std::min(y0, q.y), x1 = std::max(x1, q.x),
      y1 = std::max(y1, q.y);
      pts.emplace_back(float(q.x), float(q.y));
    }
    std::vector<cv::Point2f> hull;
    cv::convexHull(pts, hull);
    s.hulls.push_back(std::move(hull));
    s.alpha.push_back(part.alpha);
  }
  s.box = cv::Rect2d(x0, y0, x1 - x0, y1 - y0);
  return s;
}

void draw_silhouette(cv::Mat& image16, const Silhouette& s, cv::Point2d blur, double level,
                     double psf_sigma) {
  if (!s.in_front || s.hulls.empty()) return;
  const double margin = 2.0 + 3.0 * psf_sigma + 0.5 * std::max(std::abs(blur.x), std::abs(blur.y));
  const int ox = int(std::floor(s.box.x - margin)), oy = int(std::floor(s.box.y - margin));
  const int w = int(std::ceil(s.box.x + s.box.width + margin)) - ox + 1;
  const int h = int(std::ceil(s.box.y + s.box.height + margin)) - oy + 1;
  const cv::Rect region = cv::Rect(ox, oy, w, h) & cv::Rect(0, 0, image16.cols, image16.rows);
  if (region.empty() || w > 4096 || h > 4096) return;
  // Fewer sub-samples for big (near) objects: they do not need them and would cost a lot.
  const int ss = std::clamp(int(512 / std::max(w, h)), 2, 8);
  const int steps = std::clamp(int(std::ceil(std::hypot(blur.x, blur.y) * 2)), 1, 8);
  cv::Mat canvas(h * ss, w * ss, CV_8U), accum = cv::Mat::zeros(h * ss, w * ss, CV_32F);
  constexpr int kShift = 4;  // sub-sample vertex precision: 1/16 of a sub-sample
  std::vector<cv::Point> poly;
  for (int k = 0; k < steps; ++k) {
    const double f = steps == 1 ? 0.0 : double(k) / (steps - 1) - 0.5;
    canvas.setTo(0);
    for (std::size_t i = 0; i < s.hulls.size(); ++i) {
      poly.clear();
      for (const cv::Point2f& p : s.hulls[i]) {
        // Pixel centres are at integer coordinates: pixel ox spans [ox - 0.5, ox + 0.5), and so
        // does every sub-sample around its own centre, hence the two half-sample shifts.
        const double x = (p.x + f * blur.x - ox + 0.5) * ss - 0.5;
        const double y = (p.y + f * blur.y - oy + 0.5) * ss - 0.5;
        poly.emplace_back(int(std::lround(x * (1 << kShift))), int(std::lround(y * (1 << kShift))));
      }
      cv::fillConvexPoly(canvas, poly, cv::Scalar(std::round(255 * s.alpha[i])), cv::LINE_8,
                         kShift);
    }
    cv::accumulate(canvas, accum);
  }
  cv::Mat coverage;
  cv::resize(accum, coverage, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  coverage *= 1.0 / (255.0 * steps);
  if (psf_sigma > 0) cv::GaussianBlur(coverage, coverage, cv::Size(0, 0), psf_sigma);
  const float target = float(std::clamp(level, 0.0, 255.0) * kLevelScale);
  for (int y = region.y; y < region.y + region.height; ++y) {
    auto* row = image16.ptr<std::uint16_t>(y);
    const float* a = coverage.ptr<float>(y - oy);
    for (int x = region.x; x < region.x + region.width; ++x) {
      const float c = std::min(1.0f, a[x - ox]);
      row[x] = std::uint16_t(row[x] + (target - row[x]) * c + 0.5f);
    }
  }
}

}  // namespace airtrack::data::synth
