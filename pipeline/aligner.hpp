#pragma once
// Frame alignment at inference (paper section III-A): FlowNet on the centre-bottom crop of
// (I_t, I_{t-1}), cells under a confidence threshold dropped, a robust (RANSAC) affine fitted to
// the remaining cell flows (then, for `passes` > 1, again on I_{t-1} warped by that estimate,
// adding the residual), I_{t-1} warped onto I_t. Falls back to the Lucas-Kanade + RANSAC
// affine, then to identity, and says which it used. Conventions: data/align_samples.hpp.

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>

#include <c10/core/Device.h>
#include <torch/types.h>
#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "data/align_samples.hpp"
#include "models/flownet.hpp"
#include "models/inference.hpp"

namespace airtrack::pipeline {

struct AlignerParams {
  double confidence_threshold = 0.5;  ///< sigmoid(confidence) a cell needs to enter the fit
  double ransac_threshold_px = 2.0;   ///< estimateAffine2D threshold on cell flows
  int min_cells = 6;                  ///< fewer inlier cells: FlowNet's estimate is not used
  /// FlowNet passes: each pass after the first warps I_{t-1} by the estimate so far and adds
  /// the residual the net sees (coarse to fine: the residual is small, where the net is most
  /// precise).
  int passes = 2;
  /// The first pass runs on the crops resized by this factor (each side to the nearest multiple
  /// of 32 px; INTER_AREA), its estimate brought back to crop pixels, and the later passes at
  /// full size: 0.5 costs the first pass a quarter of its pixels, and the second pass, which
  /// sees I_{t-1} warped by that estimate, refines it as it refines a full-size first pass
  /// (coarse to fine; on held-out pairs the same median corner error, a lower p95:
  /// docs/bench/align.md). 1: every pass at full size (refine "features" needs it).
  double first_pass_scale = 0.5;
  /// What a later pass compares with I_t's features: "image" (the features of I_{t-1} warped by
  /// the estimate: a trunk pass per extra pass) or "features" (I_{t-1}'s features warped by the
  /// estimate at their 1/8 scale, bilinear: no trunk pass; with frame features only).
  std::string refine = "image";
  bool lk_fallback = true;  ///< try LK + RANSAC before identity
  data::LkParams lk;

  template <class V>
  void fields(V& v) {
    v("confidence_threshold", confidence_threshold, config::in_range(0.0, 1.0));
    v("ransac_threshold_px", ransac_threshold_px, config::in_range(0.01, 1000.0));
    v("min_cells", min_cells, config::in_range(3, 1000000));
    v("passes", passes, config::in_range(1, 8));
    v("first_pass_scale", first_pass_scale, config::in_range(0.125, 1.0));
    v("refine", refine, config::one_of({"image", "features"}));
    v("lk_fallback", lk_fallback);
    v("lk", lk);
  }
};

/// Feature maps [N, C, h, w] of a crop at 1/`stride` (cell (u, v) centred on crop pixel
/// (stride u + (stride - 1) / 2, likewise v)) warped by the crop-pixel affine `a` (t-1 -> t) as
/// cv::warpAffine warps the crop: out(q) = features(A^-1 q), bilinear, zero outside; computed
/// in fp32, returned in the features' dtype.
torch::Tensor warp_features(const torch::Tensor& features, const cv::Matx23d& a, int stride = 8);

enum class AlignMethod { kFlowNet, kLucasKanade, kIdentity };
/// "flownet", "lk", "identity".
const char* method_name(AlignMethod m);

struct AlignResult {
  cv::Matx23d affine = cv::Matx23d(1, 0, 0, 0, 1, 0);  ///< full-frame pixels, t-1 -> t
  AlignMethod method = AlignMethod::kIdentity;
  int support = 0;      ///< inlier cells (FlowNet) or inlier tracks (LK)
  cv::Mat warped_prev;  ///< I_{t-1} warped onto I_t (CV_8UC1, frame size); only from `align`
};

/// Thread-safe. Frame t's features are computed once: when the network's matching features
/// depend on one frame alone (models::FlowNetImpl::has_frame_features), the Aligner keeps the
/// last I_t crop with its features, and a later pair whose I_{t-1} crop has the same pixels
/// (the next frame of a sequence) starts from them; the second pass reuses I_t's as well. The
/// flow is the same as without the reuse (tests/pipeline/aligner_test.cpp).
class Aligner {
 public:
  /// `net` may be empty (`models::FlowNet(nullptr)`): then LK, then identity. The net is
  /// readied for `inference` (models::prepare: device, eval mode, channels-last if asked, batch
  /// norm folded) and runs at its precision: give an inference-only copy. A device alone means
  /// fp32 NCHW on it.
  explicit Aligner(AlignerParams params, models::FlowNet net = models::FlowNet(nullptr),
                   models::Inference inference = models::Inference());

  /// The affine mapping frame t-1 (`prev`) to frame t (`cur`), both CV_8UC1 of one size.
  AlignResult estimate(const cv::Mat& prev, const cv::Mat& cur) const;
  /// `estimate` plus `warped_prev` (cv::warpAffine, zero outside).
  AlignResult align(const cv::Mat& prev, const cv::Mat& cur) const;

  /// FlowNet's estimate alone, in full-frame pixels (nothing without a net or too few cells).
  std::optional<cv::Matx23d> flownet_affine(const cv::Mat& prev, const cv::Mat& cur,
                                            int* support = nullptr) const;
  /// The LK + RANSAC estimate on the same crop, in full-frame pixels.
  std::optional<cv::Matx23d> lk_affine(const cv::Mat& prev, const cv::Mat& cur,
                                       int* support = nullptr) const;

  const AlignerParams& params() const { return params_; }
  bool has_net() const { return !net_.is_empty(); }
  /// Trunk passes (frame features computed) and reuses of kept ones so far: two passes per
  /// frame of a sequence with `passes` 2, against four without the reuse.
  std::int64_t feature_passes() const;
  std::int64_t feature_reuses() const;

 private:
  /// One FlowNet pass on crops (I_t, I_{t-1}): the crop-pixel affine t-1 -> t.
  std::optional<cv::Matx23d> net_pass(const cv::Mat& cur, const cv::Mat& prev, int* support) const;
  /// The same from frame features (see the class comment).
  std::optional<cv::Matx23d> feature_pass(const torch::Tensor& cur, const torch::Tensor& prev,
                                          int* support) const;
  /// The features of a crop: the kept ones when `reuse` and the crop's pixels are the kept
  /// crop's, else computed.
  torch::Tensor crop_features(const cv::Mat& crop, bool reuse) const;
  std::optional<cv::Matx23d> fit_cells(const models::FlowNetOutput& out, int* support) const;

  AlignerParams params_;
  mutable models::FlowNet net_;  // forward is not const; inference does not change it
  models::Inference inference_;
  mutable std::mutex mutex_;  ///< guards net_ calls and the kept features
  mutable cv::Mat kept_crop_;
  mutable torch::Tensor kept_features_;
  mutable std::int64_t feature_passes_ = 0, feature_reuses_ = 0;
};

}  // namespace airtrack::pipeline
