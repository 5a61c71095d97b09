#include "data/synth/footage_background.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "data/image.hpp"
#include "data/synth/photo_background.hpp"

namespace airtrack::data::synth {

CoverFit cover_fit(cv::Size source, cv::Size canvas) {
  const double s =
      std::max(double(canvas.width) / source.width, double(canvas.height) / source.height);
  CoverFit fit;
  fit.scaled = cv::Size(std::max(canvas.width, int(std::ceil(source.width * s - 1e-9))),
                        std::max(canvas.height, int(std::ceil(source.height * s - 1e-9))));
  fit.sx = double(fit.scaled.width) / source.width;
  fit.sy = double(fit.scaled.height) / source.height;
  fit.offset = {(fit.scaled.width - canvas.width) / 2, (fit.scaled.height - canvas.height) / 2};
  return fit;
}

cv::Mat apply_fit(const cv::Mat& gray, const CoverFit& fit, cv::Size canvas) {
  cv::Mat resized;
  if (fit.scaled == gray.size())
    resized = gray;
  else
    cv::resize(gray, resized, fit.scaled, 0, 0, fit.sx < 1 ? cv::INTER_AREA : cv::INTER_CUBIC);
  return resized(cv::Rect(fit.offset, canvas)).clone();
}

Box fit_box(const Box& box, const CoverFit& fit, cv::Size canvas) {
  const double x0 = std::clamp(box.x * fit.sx - fit.offset.x, 0.0, double(canvas.width));
  const double y0 = std::clamp(box.y * fit.sy - fit.offset.y, 0.0, double(canvas.height));
  const double x1 = std::clamp(box.right() * fit.sx - fit.offset.x, 0.0, double(canvas.width));
  const double y1 = std::clamp(box.bottom() * fit.sy - fit.offset.y, 0.0, double(canvas.height));
  return {x0, y0, x1 - x0, y1 - y0};
}

cv::Matx33d rotation_of_affine(const cv::Matx23d& a, const cv::Matx33d& K, cv::Size canvas) {
  const cv::Matx33d K_inv = K.inv();
  cv::Matx33d cross = cv::Matx33d::zeros();  // sum of (ray of a(p)) (ray of p)^T
  constexpr int kGrid = 9;
  for (int i = 0; i < kGrid; ++i)
    for (int j = 0; j < kGrid; ++j) {
      const cv::Vec3d p(canvas.width * (i + 0.5) / kGrid, canvas.height * (j + 0.5) / kGrid, 1);
      const cv::Vec3d q(a(0, 0) * p[0] + a(0, 1) * p[1] + a(0, 2),
                        a(1, 0) * p[0] + a(1, 1) * p[1] + a(1, 2), 1);
      const cv::Vec3d rp = cv::normalize(K_inv * p), rq = cv::normalize(K_inv * q);
      cross += rq * rp.t();
    }
  cv::Mat w, u, vt;
  cv::SVD::compute(cv::Mat(cross), w, u, vt);
  cv::Mat d = cv::Mat::eye(3, 3, CV_64F);
  d.at<double>(2, 2) = cv::determinant(u * vt) < 0 ? -1 : 1;  // a rotation, not a reflection
  return cv::Matx33d(cv::Mat(u * d * vt));
}

std::string FootageClip::name() const {
  return "footage:" + flight->id + "@" + std::to_string(start);
}

std::vector<const Flight*> footage_flights(const Dataset& footage, int frames,
                                           const std::string& field) {
  std::vector<const Flight*> out;
  for (const Flight& f : footage.flights)
    if (int(f.frames.size()) >= frames) out.push_back(&f);
  if (out.empty())
    input_error(field + ": " +
                (footage.roots.empty() ? std::string("the dataset") : footage.roots[0].string()) +
                " has no flight of at least " + std::to_string(frames) +
                " frames (frames_per_flight)");
  return out;
}

namespace {

cv::Mat read_frame(const Flight& flight, int index) {
  const Frame& frame = flight.frames[std::size_t(index)];
  return read_gray_image(flight.image_path(frame), "footage frame of flight " + flight.id);
}

}  // namespace

FootageClip read_footage_clip(const Flight& flight, int start, int frames, cv::Size canvas,
                              const cv::Matx33d& K, const LkParams& lk) {
  FootageClip clip;
  clip.flight = &flight;
  clip.start = start;
  cv::Mat prev;
  cv::Size source;
  for (int k = 0; k < frames; ++k) {
    const cv::Mat raw = read_frame(flight, start + k);
    if (k == 0) {
      source = raw.size();
      clip.fit = cover_fit(source, canvas);
    } else if (raw.size() != source) {
      input_error("footage frame " +
                  flight.image_path(flight.frames[std::size_t(start + k)]).string() + ": " +
                  std::to_string(raw.cols) + "x" + std::to_string(raw.rows) +
                  ", the flight's first frame is " + std::to_string(source.width) + "x" +
                  std::to_string(source.height));
    }
    const cv::Mat cur = apply_fit(raw, clip.fit, canvas);
    std::optional<cv::Matx23d> a;
    if (k == 0)
      clip.noise_sigma = estimate_noise_sigma(cur);
    else if (!(a = lk_affine(prev, cur, lk)))
      ++clip.lk_failures;
    clip.motions.push_back(a ? cv::Matx33d((*a)(0, 0), (*a)(0, 1), (*a)(0, 2), (*a)(1, 0),
                                           (*a)(1, 1), (*a)(1, 2), 0, 0, 1)
                             : cv::Matx33d::eye());
    clip.rotations.push_back(a ? rotation_of_affine(*a, K, canvas) : cv::Matx33d::eye());
    prev = cur;
  }
  return clip;
}

cv::Mat footage_frame(const FootageClip& clip, int k, cv::Size canvas) {
  return apply_fit(read_frame(*clip.flight, clip.start + k), clip.fit, canvas);
}

}  // namespace airtrack::data::synth
