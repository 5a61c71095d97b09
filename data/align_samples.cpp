#include "data/align_samples.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/error.hpp"

namespace airtrack::data {

cv::Rect alignment_crop(int width, int height) {
  if (width < kAlignCell || height < kAlignCell)
    input_error("alignment crop: frame " + std::to_string(width) + "x" + std::to_string(height) +
                " is smaller than one " + std::to_string(kAlignCell) + "-px cell");
  // Paper III-A: 2048x1280 of a 2448x2048 frame, centred horizontally, at the bottom.
  int w = int(std::lround(width * 2048.0 / 2448.0)) / kAlignCell * kAlignCell;
  int h = int(std::lround(height * 1280.0 / 2048.0)) / kAlignCell * kAlignCell;
  w = std::max(w, kAlignCell);
  h = std::max(h, kAlignCell);
  return {(width - w) / 2, height - h, w, h};
}

cv::Matx23d make_affine(const AffineParams& p, cv::Point2d c) {
  const double th = p.rotation_deg * CV_PI / 180.0;
  const double cs = std::cos(th), sn = std::sin(th);
  // L = s R Sh, with Sh = [[1, k], [0, 1]].
  const double l00 = p.scale * cs, l01 = p.scale * (cs * p.shear - sn);
  const double l10 = p.scale * sn, l11 = p.scale * (sn * p.shear + cs);
  return {l00, l01, c.x + p.tx_px - (l00 * c.x + l01 * c.y),
          l10, l11, c.y + p.ty_px - (l10 * c.x + l11 * c.y)};
}

cv::Mat affine_cell_flow(const cv::Matx23d& a, int rows, int cols) {
  cv::Mat flow(rows, cols, CV_32FC2);
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) {
      const cv::Point2d p = cell_centre(i, j), q = apply_affine(a, p);
      flow.at<cv::Vec2f>(i, j) = cv::Vec2f(float(q.x - p.x), float(q.y - p.y));
    }
  return flow;
}

std::optional<cv::Matx23d> fit_affine_to_cell_flow(const cv::Mat& flow, const cv::Mat& weight,
                                                   double threshold, double ransac_threshold_px,
                                                   int min_cells, int* used) {
  CV_Assert(flow.type() == CV_32FC2 && weight.type() == CV_32FC1 && flow.size() == weight.size());
  if (used) *used = 0;
  std::vector<cv::Point2f> src, dst;
  for (int i = 0; i < flow.rows; ++i)
    for (int j = 0; j < flow.cols; ++j) {
      if (!(weight.at<float>(i, j) >= threshold)) continue;
      const cv::Point2d p = cell_centre(i, j);
      const cv::Vec2f f = flow.at<cv::Vec2f>(i, j);
      src.emplace_back(float(p.x), float(p.y));
      dst.emplace_back(float(p.x + f[0]), float(p.y + f[1]));
    }
  if (int(src.size()) < std::max(min_cells, 3)) return std::nullopt;
  std::vector<uchar> inl;
  const cv::Mat a = cv::estimateAffine2D(src, dst, inl, cv::RANSAC, ransac_threshold_px);
  if (a.empty()) return std::nullopt;
  const int n = int(std::count(inl.begin(), inl.end(), uchar(1)));
  if (used) *used = n;
  if (n < std::max(min_cells, 3)) return std::nullopt;
  return cv::Matx23d(a);
}

double corner_error(const cv::Matx23d& estimate, const cv::Matx33d& truth, cv::Size size) {
  const double w = size.width - 1, h = size.height - 1;
  double sum = 0;
  for (const cv::Point2d c :
       {cv::Point2d(0, 0), cv::Point2d(w, 0), cv::Point2d(w, h), cv::Point2d(0, h)}) {
    const cv::Vec3d t = truth * cv::Vec3d(c.x, c.y, 1.0);
    const cv::Point2d e = apply_affine(estimate, c);
    sum += std::hypot(e.x - t[0] / t[2], e.y - t[1] / t[2]);
  }
  return sum / 4.0;
}

cv::Matx33d homography_in_region(const cv::Matx33d& h, cv::Point origin) {
  const cv::Matx33d to_full(1, 0, origin.x, 0, 1, origin.y, 0, 0, 1);
  const cv::Matx33d to_region(1, 0, -origin.x, 0, 1, -origin.y, 0, 0, 1);
  return to_region * h * to_full;
}

namespace {

std::optional<cv::Matx23d> lk_once(const cv::Mat& prev, const cv::Mat& cur, const LkParams& params,
                                   int* inliers) {
  if (inliers) *inliers = 0;
  std::vector<cv::Point2f> p0;
  cv::goodFeaturesToTrack(prev, p0, params.max_corners, params.quality, params.min_distance_px);
  if (int(p0.size()) < params.min_inliers) return std::nullopt;
  const cv::Size win(params.window_px, params.window_px);
  const cv::TermCriteria term(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
  std::vector<cv::Point2f> p1, back;
  std::vector<uchar> st1, st2;
  std::vector<float> err;
  cv::calcOpticalFlowPyrLK(prev, cur, p0, p1, st1, err, win, params.levels, term);
  cv::calcOpticalFlowPyrLK(cur, prev, p1, back, st2, err, win, params.levels, term);
  std::vector<cv::Point2f> src, dst;
  const double max_fb2 = params.max_fb_error_px * params.max_fb_error_px;
  for (std::size_t k = 0; k < p0.size(); ++k) {
    if (!st1[k] || !st2[k]) continue;
    const cv::Point2f d = back[k] - p0[k];
    if (double(d.x) * d.x + double(d.y) * d.y > max_fb2) continue;
    src.push_back(p0[k]);
    dst.push_back(p1[k]);
  }
  if (int(src.size()) < params.min_inliers) return std::nullopt;
  std::vector<uchar> inl;
  const cv::Mat a =
      cv::estimateAffine2D(src, dst, inl, cv::RANSAC, params.ransac_threshold_px, 2000, 0.995);
  if (a.empty()) return std::nullopt;
  const int n = int(std::count(inl.begin(), inl.end(), uchar(1)));
  if (inliers) *inliers = n;
  if (n < params.min_inliers || n < params.min_inlier_fraction * double(src.size()))
    return std::nullopt;
  return cv::Matx23d(a);
}

}  // namespace

std::optional<cv::Matx23d> lk_affine(const cv::Mat& prev, const cv::Mat& cur,
                                     const LkParams& params, int* inliers) {
  CV_Assert(prev.type() == CV_8UC1 && cur.type() == CV_8UC1 && prev.size() == cur.size());
  if (auto a = lk_once(prev, cur, params, inliers)) return a;
  if (!params.median_retry) return std::nullopt;
  cv::Mat prev_median, cur_median;
  cv::medianBlur(prev, prev_median, 3);
  cv::medianBlur(cur, cur_median, 3);
  return lk_once(prev_median, cur_median, params, inliers);
}

AlignSampler::AlignSampler(AlignSampleParams params) : params_(std::move(params)) {
  if (params_.patch_width % kAlignCell || params_.patch_height % kAlignCell)
    config_error("align sample: patch " + std::to_string(params_.patch_width) + "x" +
                 std::to_string(params_.patch_height) + " is not a multiple of " +
                 std::to_string(kAlignCell) + " px");
}

AffineParams AlignSampler::draw_affine(std::mt19937_64& rng) const {
  std::normal_distribution<double> n(0.0, 1.0);
  AffineParams a;
  a.tx_px = params_.translation_sigma_px * n(rng);
  a.ty_px = params_.translation_sigma_px * n(rng);
  a.rotation_deg = params_.rotation_sigma_deg * n(rng);
  a.scale = 1.0 + params_.scale_sigma * n(rng);
  a.shear = params_.shear_sigma * n(rng);
  return a;
}

cv::Rect AlignSampler::draw_patch(const cv::Size& frame, std::mt19937_64& rng) const {
  const cv::Rect crop = alignment_crop(frame.width, frame.height);
  const int w = params_.patch_width > 0 ? std::min(params_.patch_width, crop.width) : crop.width;
  const int h =
      params_.patch_height > 0 ? std::min(params_.patch_height, crop.height) : crop.height;
  const int x = crop.x + std::uniform_int_distribution<int>(0, crop.width - w)(rng);
  const int y = crop.y + std::uniform_int_distribution<int>(0, crop.height - h)(rng);
  return {x, y, w, h};
}

cv::Mat AlignSampler::target_validity(const cv::Mat& prev, const cv::Matx23d& affine) const {
  const int rows = prev.rows / kAlignCell, cols = prev.cols / kAlignCell;
  cv::Mat gx, gy, mag;
  cv::Sobel(prev, gx, CV_32F, 1, 0, 3, 1.0 / 8.0);  // 1/8: grey levels per px
  cv::Sobel(prev, gy, CV_32F, 0, 1, 3, 1.0 / 8.0);
  mag = cv::abs(gx) + cv::abs(gy);
  cv::Mat valid(rows, cols, CV_32FC1, cv::Scalar(0));
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) {
      const cv::Point2d q = apply_affine(affine, cell_centre(i, j));
      const bool inside = q.x >= 0 && q.y >= 0 && q.x <= prev.cols - 1 && q.y <= prev.rows - 1;
      const double g =
          cv::mean(mag(cv::Rect(j * kAlignCell, i * kAlignCell, kAlignCell, kAlignCell)))[0];
      valid.at<float>(i, j) = inside && g >= params_.min_cell_gradient ? 1.f : 0.f;
    }
  return valid;
}

AlignSample AlignSampler::synthetic(const cv::Mat& frame, std::mt19937_64& rng,
                                    const std::optional<AffineParams>& affine) const {
  CV_Assert(frame.type() == CV_8UC1);
  const cv::Rect patch = draw_patch(frame.size(), rng);
  const AffineParams ap = affine ? *affine : draw_affine(rng);
  AlignSample s;
  s.kind = AlignSample::Kind::kSynthetic;
  s.origin = patch.tl();
  s.affine = make_affine(ap, {0.5 * (patch.width - 1), 0.5 * (patch.height - 1)});
  s.prev = frame(patch).clone();
  // cur(y) = prev(A^-1 y) = frame(A^-1 y + origin): sample the full frame so border cells see
  // real content where it exists.
  cv::Matx23d inv;
  cv::invertAffineTransform(s.affine, inv);
  inv(0, 2) += patch.x;
  inv(1, 2) += patch.y;
  cv::warpAffine(frame, s.cur, inv, patch.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                 cv::BORDER_REFLECT);
  s.flow = affine_cell_flow(s.affine, patch.height / kAlignCell, patch.width / kAlignCell);
  s.valid = target_validity(s.prev, s.affine);
  ++synthetic_;
  return s;
}

std::optional<AlignSample> AlignSampler::real(const cv::Mat& prev, const cv::Mat& cur,
                                              std::mt19937_64& rng) const {
  CV_Assert(prev.type() == CV_8UC1 && cur.type() == CV_8UC1 && prev.size() == cur.size());
  const cv::Rect patch = draw_patch(prev.size(), rng);
  AlignSample s;
  s.kind = AlignSample::Kind::kReal;
  s.origin = patch.tl();
  s.prev = prev(patch).clone();
  s.cur = cur(patch).clone();
  const std::optional<cv::Matx23d> a = lk_affine(s.prev, s.cur, params_.lk);
  if (!a) {
    ++rejected_;
    return std::nullopt;
  }
  s.affine = *a;
  s.flow = affine_cell_flow(s.affine, patch.height / kAlignCell, patch.width / kAlignCell);
  s.valid = target_validity(s.prev, s.affine);
  ++real_;
  return s;
}

}  // namespace airtrack::data
