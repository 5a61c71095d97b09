#include "pipeline/aligner.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#include <torch/torch.h>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"

namespace airtrack::pipeline {

namespace {

/// A crop-pixel affine in full-frame pixels: T(origin) A T(-origin).
cv::Matx23d crop_to_frame(const cv::Matx23d& a, cv::Point o) {
  cv::Matx23d f = a;
  f(0, 2) = a(0, 2) + o.x - (a(0, 0) * o.x + a(0, 1) * o.y);
  f(1, 2) = a(1, 2) + o.y - (a(1, 0) * o.x + a(1, 1) * o.y);
  return f;
}

void check_pair(const cv::Mat& prev, const cv::Mat& cur) {
  if (prev.type() != CV_8UC1 || cur.type() != CV_8UC1 || prev.size() != cur.size() || prev.empty())
    input_error("Aligner: expected two CV_8UC1 frames of one size, got " +
                std::to_string(prev.cols) + "x" + std::to_string(prev.rows) + " and " +
                std::to_string(cur.cols) + "x" + std::to_string(cur.rows));
}

}  // namespace

torch::Tensor warp_features(const torch::Tensor& features, const cv::Matx23d& a, int stride) {
  TORCH_CHECK(features.dim() == 4, "warp_features: expected [N, C, h, w], got ", features.sizes());
  // Cell -> cell: g(A^-1(c(u))) with c(u) = s u + o and g(p) = (p - o) / s, then in
  // grid_sample's normalised coordinates (align_corners: -1 and 1 are the first and last cell
  // centres), x = k (xn + 1) with k = (w - 1) / 2.
  const double s = stride, o = 0.5 * (stride - 1);
  const std::int64_t h = features.size(2), w = features.size(3);
  cv::Matx23d m;
  cv::invertAffineTransform(a, m);
  const double t0 = (m(0, 0) * o + m(0, 1) * o + m(0, 2) - o) / s;
  const double t1 = (m(1, 0) * o + m(1, 1) * o + m(1, 2) - o) / s;
  const double kx = std::max<std::int64_t>(w - 1, 1) / 2.0;
  const double ky = std::max<std::int64_t>(h - 1, 1) / 2.0;
  const std::vector<double> theta = {
      m(0, 0),           m(0, 1) * ky / kx, (m(0, 0) * kx + m(0, 1) * ky + t0) / kx - 1.0,
      m(1, 0) * kx / ky, m(1, 1),           (m(1, 0) * kx + m(1, 1) * ky + t1) / ky - 1.0};
  torch::NoGradGuard no_grad;
  const torch::Tensor f = features.to(torch::kFloat);
  const torch::Tensor th = torch::tensor(theta, torch::kFloat)
                               .reshape({1, 2, 3})
                               .expand({f.size(0), 2, 3})
                               .to(f.device());
  const torch::Tensor grid = torch::affine_grid_generator(th, f.sizes(), /*align_corners=*/true);
  return torch::grid_sampler(f, grid, /*bilinear=*/0, /*zeros=*/0, /*align_corners=*/true)
      .to(features.scalar_type());
}

const char* method_name(AlignMethod m) {
  switch (m) {
    case AlignMethod::kFlowNet:
      return "flownet";
    case AlignMethod::kLucasKanade:
      return "lk";
    case AlignMethod::kIdentity:
      return "identity";
  }
  return "?";
}

Aligner::Aligner(AlignerParams params, models::FlowNet net, models::Inference inference)
    : params_(std::move(params)), net_(std::move(net)), inference_(inference) {
  if (params_.refine == "features" && params_.first_pass_scale < 1.0)
    usage_error(
        "Aligner: refine \"features\" warps the first pass's features, which "
        "first_pass_scale " +
        std::to_string(params_.first_pass_scale) + " makes coarse: use 1 or refine \"image\"");
  if (!net_.is_empty()) models::prepare(*net_, inference_);
}

namespace {

torch::Tensor to_tensor(const cv::Mat& m) {
  return torch::from_blob(m.data, {m.rows, m.cols}, torch::kUInt8).to(torch::kFloat) / 255.0;
}

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  return !a.empty() && a.size() == b.size() && a.type() == b.type() && a.isContinuous() &&
         b.isContinuous() && std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

/// The crop size of the first pass: each side times `scale`, to the nearest multiple of 32 px
/// (FlowNet's output stride), at least 32; the crop itself at scale 1.
cv::Size coarse_size(cv::Size crop, double scale) {
  if (scale >= 1.0) return crop;
  auto side = [scale](int n) { return std::max(1L, std::lround(n * scale / 32.0)) * 32; };
  return {int(side(crop.width)), int(side(crop.height))};
}

/// The affine of a homography's top two rows (of one composed from affines: its last row is
/// 0 0 1).
cv::Matx23d top_rows(const cv::Matx33d& h) {
  return cv::Matx23d(h(0, 0), h(0, 1), h(0, 2), h(1, 0), h(1, 1), h(1, 2));
}

/// An affine in the pixels of a crop resized from `crop` to `coarse` (cv::resize's pixel
/// centres: coarse x = sx (x + 0.5) - 0.5) as an affine in crop pixels: T^-1 A T.
cv::Matx23d coarse_to_crop(const cv::Matx23d& a, cv::Size coarse, cv::Size crop) {
  const double sx = double(coarse.width) / crop.width, sy = double(coarse.height) / crop.height;
  const cv::Matx33d t(sx, 0, 0.5 * sx - 0.5, 0, sy, 0.5 * sy - 0.5, 0, 0, 1);
  return top_rows(t.inv() * data::to_homography(a) * t);
}

}  // namespace

std::optional<cv::Matx23d> Aligner::fit_cells(const models::FlowNetOutput& out,
                                              int* support) const {
  // [1, 2, h, w] -> CV_32FC2 [h, w]; [1, 1, h, w] -> sigmoid CV_32FC1 [h, w].
  const torch::Tensor f =
      out.flow[0].permute({1, 2, 0}).contiguous().to(torch::kCPU).to(torch::kFloat);
  const torch::Tensor w =
      torch::sigmoid(out.confidence[0][0]).contiguous().to(torch::kCPU).to(torch::kFloat);
  cv::Mat flow(int(f.size(0)), int(f.size(1)), CV_32FC2), conf(flow.size(), CV_32FC1);
  std::memcpy(flow.data, f.data_ptr<float>(), f.numel() * sizeof(float));
  std::memcpy(conf.data, w.data_ptr<float>(), w.numel() * sizeof(float));
  return data::fit_affine_to_cell_flow(flow, conf, params_.confidence_threshold,
                                       params_.ransac_threshold_px, params_.min_cells, support);
}

std::optional<cv::Matx23d> Aligner::net_pass(const cv::Mat& cur, const cv::Mat& prev,
                                             int* support) const {
  const torch::Tensor x = torch::stack({to_tensor(cur), to_tensor(prev)}).unsqueeze(0);
  models::FlowNetOutput out;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    out = models::infer(
        inference_, [this](const torch::Tensor& in) { return net_->forward(in); }, x);
  }
  return fit_cells(out, support);
}

torch::Tensor Aligner::crop_features(const cv::Mat& crop, bool reuse) const {
  std::lock_guard<std::mutex> lock(mutex_);
  if (reuse && same_pixels(kept_crop_, crop)) {
    ++feature_reuses_;
    return kept_features_;
  }
  ++feature_passes_;
  // In the network's dtype and layout: they go into forward_features as they are.
  return models::infer_raw(
      inference_, [this](const torch::Tensor& in) { return net_->frame_features(in); },
      to_tensor(crop).unsqueeze(0).unsqueeze(0));
}

std::optional<cv::Matx23d> Aligner::feature_pass(const torch::Tensor& cur,
                                                 const torch::Tensor& prev, int* support) const {
  models::FlowNetOutput out;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    torch::NoGradGuard no_grad;
    const torch::Tensor c = models::prepare_input(cur, inference_);
    out = models::infer(
        inference_, [this, &c](const torch::Tensor& p) { return net_->forward_features(p, c); },
        prev);
  }
  return fit_cells(out, support);
}

std::int64_t Aligner::feature_passes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return feature_passes_;
}

std::int64_t Aligner::feature_reuses() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return feature_reuses_;
}

std::optional<cv::Matx23d> Aligner::flownet_affine(const cv::Mat& prev, const cv::Mat& cur,
                                                   int* support) const {
  check_pair(prev, cur);
  if (support) *support = 0;
  if (net_.is_empty()) return std::nullopt;
  const cv::Rect crop = data::alignment_crop(prev.cols, prev.rows);
  const cv::Mat c = cur(crop).clone();
  const bool reuse = net_->has_frame_features();
  torch::Tensor cur_features, prev_features;
  // The first pass on (c1, p1): with frame features, I_{t-1}'s kept from the last pair when its
  // crop has the same pixels, I_t's kept for the next.
  auto first_pass = [&](const cv::Mat& c1, const cv::Mat& p1) -> std::optional<cv::Matx23d> {
    if (!reuse) return net_pass(c1, p1, support);
    prev_features = crop_features(p1, /*reuse=*/true);
    cur_features = crop_features(c1, /*reuse=*/false);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      kept_crop_ = c1;
      kept_features_ = cur_features;
    }
    return feature_pass(cur_features, prev_features, support);
  };
  std::optional<cv::Matx23d> a;
  const cv::Size coarse = coarse_size(crop.size(), params_.first_pass_scale);
  if (coarse != crop.size()) {
    cv::Mat c1, p1;
    cv::resize(c, c1, coarse, 0, 0, cv::INTER_AREA);
    cv::resize(prev(crop), p1, coarse, 0, 0, cv::INTER_AREA);
    a = first_pass(c1, p1);
    if (a) a = coarse_to_crop(*a, coarse, crop.size());
    // The later passes compare with I_t's features at full size.
    if (a && reuse && params_.passes > 1) cur_features = crop_features(c, /*reuse=*/false);
  }
  if (!a) a = first_pass(c, prev(crop).clone());  // at full size (also when the coarse one failed)
  if (!a) return std::nullopt;
  for (int pass = 1; pass < params_.passes; ++pass) {
    // I_{t-1} warped by the estimate so far (the whole frame, so the crop's borders see image
    // content), then the residual A_r from warped to I_t: A = A_r A.
    cv::Mat warped;
    cv::warpAffine(prev, warped, crop_to_frame(*a, crop.tl()), prev.size(), cv::INTER_LINEAR,
                   cv::BORDER_REPLICATE);
    int residual_support = 0;
    const cv::Mat w = warped(crop).clone();
    std::optional<cv::Matx23d> r;
    if (!reuse)
      r = net_pass(c, w, &residual_support);
    else if (params_.refine == "features")
      r = feature_pass(cur_features, warp_features(prev_features, *a), &residual_support);
    else
      r = feature_pass(cur_features, crop_features(w, /*reuse=*/false), &residual_support);
    if (!r) break;  // keep the coarser estimate
    a = top_rows(data::to_homography(*r) * data::to_homography(*a));
    if (support) *support = residual_support;
  }
  return crop_to_frame(*a, crop.tl());
}

std::optional<cv::Matx23d> Aligner::lk_affine(const cv::Mat& prev, const cv::Mat& cur,
                                              int* support) const {
  check_pair(prev, cur);
  const cv::Rect crop = data::alignment_crop(prev.cols, prev.rows);
  const std::optional<cv::Matx23d> a = data::lk_affine(prev(crop), cur(crop), params_.lk, support);
  if (!a) return std::nullopt;
  return crop_to_frame(*a, crop.tl());
}

AlignResult Aligner::estimate(const cv::Mat& prev, const cv::Mat& cur) const {
  AlignResult r;
  if (auto a = flownet_affine(prev, cur, &r.support)) {
    r.affine = *a;
    r.method = AlignMethod::kFlowNet;
    return r;
  }
  if (params_.lk_fallback)
    if (auto a = lk_affine(prev, cur, &r.support)) {
      r.affine = *a;
      r.method = AlignMethod::kLucasKanade;
      return r;
    }
  r.support = 0;
  r.method = AlignMethod::kIdentity;
  return r;
}

AlignResult Aligner::align(const cv::Mat& prev, const cv::Mat& cur) const {
  AlignResult r = estimate(prev, cur);
  cv::warpAffine(prev, r.warped_prev, r.affine, prev.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                 cv::Scalar(0));
  return r;
}

}  // namespace airtrack::pipeline
