#include "data/cls_crops.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace airtrack::data {
namespace {

cv::Matx33d translation(double dx, double dy) { return {1, 0, dx, 0, 1, dy, 0, 0, 1}; }

/// The pixels of `image` that the output square [-0.5, size - 0.5]^2 maps onto through
/// `out_to_image`, grown by `margin` and clipped to the image (empty when disjoint).
cv::Rect source_region(const cv::Matx33d& out_to_image, int size, int margin, cv::Size image) {
  double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
  for (double u : {-0.5, size - 0.5})
    for (double v : {-0.5, size - 0.5}) {
      const cv::Vec3d q = out_to_image * cv::Vec3d(u, v, 1);
      x0 = std::min(x0, q[0] / q[2]), x1 = std::max(x1, q[0] / q[2]);
      y0 = std::min(y0, q[1] / q[2]), y1 = std::max(y1, q[1] / q[2]);
    }
  const cv::Rect r(cv::Point(int(std::floor(x0)) - margin, int(std::floor(y0)) - margin),
                   cv::Point(int(std::ceil(x1)) + margin + 1, int(std::ceil(y1)) + margin + 1));
  return r & cv::Rect(cv::Point(0, 0), image);
}

}  // namespace

cv::Rect2d cls_window(const Box& box, const ClsCropParams& p) {
  const double side = std::max(p.min_window, p.context * std::max(box.w, box.h));
  return {box.cx() - side / 2, box.cy() - side / 2, side, side};
}

cv::Mat cut_window(const cv::Mat& image, const cv::Rect2d& window, int size,
                   const cv::Matx33d& image_to_frame) {
  CV_Assert(image.type() == CV_8UC1 && size > 0 && window.width > 0 && window.height > 0);
  const double sx = window.width / size, sy = window.height / size;
  // Output pixel (u, v) -> frame pixel coordinates (the formula of the header), then -> image.
  const cv::Matx33d out_to_frame(sx, 0, window.x + 0.5 * sx - 0.5,  //
                                 0, sy, window.y + 0.5 * sy - 0.5,  //
                                 0, 0, 1);
  cv::Matx33d out_to_image = image_to_frame.inv() * out_to_frame;
  cv::Mat source = image;
  const double scale = std::max(sx, sy);
  if (scale > 2) {
    // Blur only the covered region (+ the kernel's reach); OpenCV reads the pixels around a ROI
    // from the parent image, so this equals blurring the whole frame there.
    const double sigma = (scale - 1) / 2;
    const cv::Rect region =
        source_region(out_to_image, size, int(std::ceil(3 * sigma)) + 2, image.size());
    if (region.empty()) return cv::Mat::zeros(size, size, CV_8UC1);
    cv::GaussianBlur(image(region), source, cv::Size(), sigma);
    out_to_image = translation(-region.x, -region.y) * out_to_image;
  }
  cv::Mat out;
  cv::warpPerspective(source, out, out_to_image, cv::Size(size, size),
                      cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, 0);
  return out;
}

cv::Rect2d jitter_window(const cv::Rect2d& w, double shift, std::mt19937_64& rng) {
  CV_Assert(shift >= 0);
  if (shift == 0) return w;
  std::uniform_real_distribution<double> u(-shift, shift);
  const double dx = u(rng) * w.width, dy = u(rng) * w.height;
  return {w.x + dx, w.y + dy, w.width, w.height};
}

void augment_channels(std::vector<cv::Mat>& channels, const ClsAugmentParams& p,
                      std::mt19937_64& rng) {
  if (channels.empty()) return;
  for (const cv::Mat& c : channels)
    CV_Assert(c.type() == CV_8UC1 && c.size() == channels.front().size());
  // One draw of every sample-level parameter, shared by all channels.
  std::bernoulli_distribution coin(0.5);
  const bool flip_x = p.flip && coin(rng), flip_y = p.flip && coin(rng);
  const double gain =
      p.contrast > 0 ? std::uniform_real_distribution<double>(1 - p.contrast, 1 + p.contrast)(rng)
                     : 1.0;
  const double offset = p.brightness > 0 ? 255 * std::uniform_real_distribution<double>(
                                                     -p.brightness, p.brightness)(rng)
                                         : 0.0;
  std::normal_distribution<float> noise(0.f, float(p.noise));
  for (cv::Mat& c : channels) {
    // A fresh destination: flip into `c`'s own buffer would write pixels other Mats share.
    cv::Mat flipped;
    if (flip_x || flip_y)
      cv::flip(c, flipped, flip_x && flip_y ? -1 : (flip_x ? 1 : 0));
    else
      flipped = c;
    cv::Mat f;
    flipped.convertTo(f, CV_32F, gain, offset);
    if (p.noise > 0)
      for (auto it = f.begin<float>(); it != f.end<float>(); ++it) *it += noise(rng);
    cv::Mat out;
    f.convertTo(out, CV_8U);  // rounds and saturates to [0, 255]
    c = out;
  }
}

}  // namespace airtrack::data
