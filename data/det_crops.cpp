#include "data/det_crops.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

void check_share(const char* name, double v) {
  if (!(v >= 0 && v <= 1))
    config_error(std::string("crops.") + name + ": expected a value in [0, 1], got " + number(v));
}

/// The crop origin along one axis for a point at `p` in a frame of `f` px and a crop of `c` px.
int origin_around(double p, int f, int c, double jitter, std::mt19937_64& rng) {
  p = std::max(p, 0.0);
  if (p >= f) p = f - 0.5;
  const double u =
      jitter > 0 ? std::uniform_real_distribution<double>(-jitter * c, jitter * c)(rng) : 0.0;
  const int pixel = int(std::floor(p));
  // Where the point lands in the crop is c / 2 + u; with jitter 0.5 that can reach the far edge,
  // so the origin is clamped to keep the point's pixel inside before it is fitted to the frame.
  int origin = std::clamp(int(std::floor(p - (c / 2.0 + u))), pixel - c + 1, pixel);
  // Shifting towards the frame interior keeps the point inside: it lies in [0, f).
  return f >= c ? std::clamp(origin, 0, f - c) : 0;
}

}  // namespace

const char* crop_kind_name(CropKind kind) {
  switch (kind) {
    case CropKind::kRandom:
      return "random";
    case CropKind::kHardNegative:
      return "hard_negative";
    case CropKind::kPositive:
      return "positive";
  }
  return "unknown";
}

void validate(const CropParams& p) {
  if (p.width < 1) config_error("crops.width: expected a value >= 1, got " + number(p.width));
  if (p.height < 1) config_error("crops.height: expected a value >= 1, got " + number(p.height));
  check_share("random", p.random);
  check_share("hard_negative", p.hard_negative);
  check_share("positive", p.positive);
  const double sum = p.random + p.hard_negative + p.positive;
  if (std::abs(sum - 1) > 1e-6)
    config_error("crops.random + crops.hard_negative + crops.positive: expected a sum of 1, got " +
                 number(sum));
  if (!(p.positive_size_power >= 0 && p.positive_size_power <= 8))
    config_error("crops.positive_size_power: expected a value in [0, 8], got " +
                 number(p.positive_size_power));
  if (!(p.jitter >= 0 && p.jitter <= 0.5))
    config_error("crops.jitter: expected a value in [0, 0.5], got " + number(p.jitter));
  if (!(p.scale_min > 0 && p.scale_min <= p.scale_max))
    config_error("crops.scale_min: expected a value in (0, crops.scale_max = " +
                 number(p.scale_max) + "], got " + number(p.scale_min));
}

std::vector<CropKind> batch_composition(int batch_size, const CropParams& params, bool bank_empty,
                                        bool have_positives) {
  if (batch_size < 0)
    config_error("batch composition: batch size must be >= 0, got " + number(batch_size));
  const int positives = have_positives ? int(std::lround(batch_size * params.positive)) : 0;
  // Two halves rounded up can exceed the batch by one (a batch of 1 at 0 / 0.5 / 0.5).
  const int hard = bank_empty ? 0
                              : std::min(int(std::lround(batch_size * params.hard_negative)),
                                         batch_size - positives);
  std::vector<CropKind> kinds(std::size_t(batch_size - positives - hard), CropKind::kRandom);
  kinds.insert(kinds.end(), std::size_t(hard), CropKind::kHardNegative);
  kinds.insert(kinds.end(), std::size_t(positives), CropKind::kPositive);
  return kinds;
}

cv::Rect random_crop(cv::Size frame, cv::Size crop, std::mt19937_64& rng) {
  CV_Assert(frame.width > 0 && frame.height > 0 && crop.width > 0 && crop.height > 0);
  const auto origin = [&rng](int f, int c) {
    return f >= c ? std::uniform_int_distribution<int>(0, f - c)(rng) : 0;
  };
  const int x = origin(frame.width, crop.width);
  const int y = origin(frame.height, crop.height);
  return {x, y, crop.width, crop.height};
}

cv::Rect crop_around(cv::Point2d point, cv::Size frame, cv::Size crop, double jitter,
                     std::mt19937_64& rng) {
  CV_Assert(frame.width > 0 && frame.height > 0 && crop.width > 0 && crop.height > 0);
  CV_Assert(std::isfinite(point.x) && std::isfinite(point.y) && jitter >= 0 && jitter <= 0.5);
  const int x = origin_around(point.x, frame.width, crop.width, jitter, rng);
  const int y = origin_around(point.y, frame.height, crop.height, jitter, rng);
  return {x, y, crop.width, crop.height};
}

cv::Mat extract_crop(const cv::Mat& image, cv::Rect rect) {
  CV_Assert(rect.width >= 0 && rect.height >= 0);
  cv::Mat out = cv::Mat::zeros(rect.size(), image.type());
  const cv::Rect inside = rect & cv::Rect(0, 0, image.cols, image.rows);
  if (!inside.empty()) image(inside).copyTo(out(inside - rect.tl()));
  return out;
}

double draw_scale(const CropParams& params, CropKind kind, std::mt19937_64& rng) {
  if (params.scale_probability <= 0 || (params.scale_min == 1 && params.scale_max == 1)) return 1;
  if (params.scale_crops == "positive" && kind != CropKind::kPositive) return 1;
  std::uniform_real_distribution<double> u(0, 1);
  if (u(rng) >= params.scale_probability) return 1;
  const double lo = std::log(params.scale_min), hi = std::log(params.scale_max);
  return std::exp(lo + (hi - lo) * u(rng));
}

std::size_t pick_weighted(const std::vector<double>& cumulative, std::mt19937_64& rng) {
  CV_Assert(!cumulative.empty() && cumulative.back() > 0);
  const double u = std::uniform_real_distribution<double>(0, cumulative.back())(rng);
  const auto it = std::upper_bound(cumulative.begin(), cumulative.end(), u);
  // u < total, so `it` is in range but for rounding at the very top: the last item then.
  return std::min(std::size_t(it - cumulative.begin()), cumulative.size() - 1);
}

cv::Size CropWindow::scaled(cv::Size frame) const {
  return {int(std::ceil(frame.width * scale)), int(std::ceil(frame.height * scale))};
}

cv::Point2d CropWindow::to_crop(cv::Point2d p) const {
  return {scale * p.x - rect.x, scale * p.y - rect.y};
}

Box CropWindow::to_crop(const Box& b) const {
  return {scale * b.x - rect.x, scale * b.y - rect.y, scale * b.w, scale * b.h};
}

Box CropWindow::to_frame(const Box& b) const {
  return {(b.x + rect.x) / scale, (b.y + rect.y) / scale, b.w / scale, b.h / scale};
}

cv::Matx33d CropWindow::crop_to_frame() const {
  // Continuous p = (q + tl) / s; an index is the continuous coordinate minus 0.5 on both sides.
  const double a = 1 / scale;
  return {a, 0, (rect.x + 0.5) * a - 0.5, 0, a, (rect.y + 0.5) * a - 0.5, 0, 0, 1};
}

cv::Mat extract_crop(const cv::Mat& image, const CropWindow& window) {
  if (window.scale == 1) return extract_crop(image, window.rect);
  cv::Mat out;
  const cv::Matx33d m = window.crop_to_frame();
  cv::warpAffine(image, out, cv::Matx23d(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2)),
                 window.rect.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT,
                 0);
  return out;
}

}  // namespace airtrack::data
