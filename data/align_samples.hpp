#pragma once
// Training pairs for the frame-alignment network (paper section III-A):
// 75 % a frame paired with itself warped by a random affine (exact per-cell target flow), 25 %
// real successive frames whose target is the affine fitted to Lucas-Kanade tracks. Plain OpenCV,
// no tensors: the trainer turns samples into tensors.
//
// Conventions, used by every alignment component (FlowNet, its loss, the Aligner):
// - The alignment crop is the centre-bottom region of the frame: 2048x1280 of 2448x2048, the
//   same fractions for other sizes, rounded down to a multiple of the 32-px cell.
// - Cells are 32x32 px (FlowNet's output stride). Cell (row i, col j) covers crop pixels
//   [32 j, 32 j + 31] x [32 i, 32 i + 31]; its centre is (32 j + 15.5, 32 i + 15.5) (pixel
//   centres at integer coordinates).
// - Flow direction: F(p) = A(p) - p for the cell centre p in frame t-1, where A maps pixels of
//   frame t-1 to frame t (the same direction as the generator sidecar homography). Pairs are
//   (cur = I_t, prev = I_{t-1}); warping prev with A (cv::warpAffine) aligns it onto cur.

#include <atomic>
#include <cstdint>
#include <optional>
#include <random>

#include <opencv2/core.hpp>

#include "core/config.hpp"

namespace airtrack::data {

/// FlowNet's output stride, px.
constexpr int kAlignCell = 32;

/// The centre-bottom alignment crop of a width x height frame (2048x1280 at 2448x2048), its
/// size a multiple of kAlignCell. An input Error when the frame is smaller than one cell.
cv::Rect alignment_crop(int width, int height);

/// Centre of cell (row, col) in crop pixels: (32 col + 15.5, 32 row + 15.5).
inline cv::Point2d cell_centre(int row, int col) {
  return {kAlignCell * col + 0.5 * (kAlignCell - 1), kAlignCell * row + 0.5 * (kAlignCell - 1)};
}

/// Parameters of an affine about a centre c: x' = c + t + s R(theta) Sh(k) (x - c), with
/// Sh(k) = [[1, k], [0, 1]].
struct AffineParams {
  double tx_px = 0, ty_px = 0;
  double rotation_deg = 0;  ///< counter-clockwise in a y-down image appears clockwise
  double scale = 1;
  double shear = 0;
};

/// The 2x3 affine of `p` about `centre`.
cv::Matx23d make_affine(const AffineParams& p, cv::Point2d centre);

/// Applies a 2x3 affine to a point.
inline cv::Point2d apply_affine(const cv::Matx23d& a, cv::Point2d p) {
  return {a(0, 0) * p.x + a(0, 1) * p.y + a(0, 2), a(1, 0) * p.x + a(1, 1) * p.y + a(1, 2)};
}

/// Per-cell flow of the affine `a` (frame t-1 -> t, crop pixels): CV_32FC2 [rows, cols], each
/// element (dx, dy) = a(p) - p at the cell centre p, px.
cv::Mat affine_cell_flow(const cv::Matx23d& a, int rows, int cols);

/// A robust affine fit to per-cell flows: src = cell centres with weight >= threshold, dst =
/// src + flow, cv::estimateAffine2D with RANSAC. `flow` CV_32FC2 [rows, cols] px, `weight`
/// CV_32FC1 [rows, cols] (a confidence or a 0/1 mask). Nothing when fewer than `min_cells`
/// cells pass or the fit fails. `used` (optional) gets the number of RANSAC inliers.
std::optional<cv::Matx23d> fit_affine_to_cell_flow(const cv::Mat& flow, const cv::Mat& weight,
                                                   double threshold, double ransac_threshold_px,
                                                   int min_cells, int* used = nullptr);

/// Mean distance (px) between where `estimate` and `truth` (both frame t-1 -> t) put the four
/// corners (0, 0), (w-1, 0), (w-1, h-1), (0, h-1) of a w x h region: the corner error of the
/// alignment benchmarks.
double corner_error(const cv::Matx23d& estimate, const cv::Matx33d& truth, cv::Size size);

/// A homography in full-frame pixels restricted to a region whose top-left is `origin`:
/// x_region -> H(x_region + origin) - origin.
cv::Matx33d homography_in_region(const cv::Matx33d& h, cv::Point origin);

/// An affine as a 3x3 homography.
inline cv::Matx33d to_homography(const cv::Matx23d& a) {
  return {a(0, 0), a(0, 1), a(0, 2), a(1, 0), a(1, 1), a(1, 2), 0, 0, 1};
}

/// Lucas-Kanade + RANSAC affine between two images (paper III-A's targets for real pairs).
struct LkParams {
  int max_corners = 400;
  double quality = 0.01;             ///< goodFeaturesToTrack quality level
  double min_distance_px = 8;        ///< between corners
  int window_px = 21;                ///< calcOpticalFlowPyrLK window
  int levels = 3;                    ///< pyramid levels
  double max_fb_error_px = 0.5;      ///< forward-backward check: track back to within this
  double ransac_threshold_px = 1;    ///< estimateAffine2D reprojection threshold
  int min_inliers = 30;              ///< fewer RANSAC inliers: rejected
  double min_inlier_fraction = 0.3;  ///< of the tracks that passed the FB check
  /// When the frames give no estimate, try again on their 3 x 3 medians: in a hazy frame the
  /// sensor's hot and dead pixels are the strongest corners, so `quality` (relative to the
  /// strongest) leaves out the faint ground (roads, buildings) and the FB check rejects what is
  /// left; the median removes one-pixel defects and keeps the ground's edges. On the synthetic
  /// `test` set it aligns 235 of 250 sampled pairs against 216 (corner error 1.7 px against
  /// identity's 4.4 on the 19 it adds), on frames LK already aligned it is 0.1 px less precise.
  bool median_retry = true;

  template <class V>
  void fields(V& v) {
    v("max_corners", max_corners, config::in_range(8, 100000));
    v("quality", quality, config::in_range(1e-6, 1.0));
    v("min_distance_px", min_distance_px, config::in_range(0.0, 1000.0));
    v("window_px", window_px, config::in_range(5, 101));
    v("levels", levels, config::in_range(0, 8));
    v("max_fb_error_px", max_fb_error_px, config::in_range(0.01, 100.0));
    v("ransac_threshold_px", ransac_threshold_px, config::in_range(0.01, 100.0));
    v("min_inliers", min_inliers, config::in_range(3, 100000));
    v("min_inlier_fraction", min_inlier_fraction, config::in_range(0.0, 1.0));
    v("median_retry", median_retry);
  }
};

/// The affine mapping `prev` (frame t-1) pixels to `cur` (frame t) pixels, both CV_8UC1 of one
/// size, from forward-backward-checked LK tracks and RANSAC, then (median_retry) the same on the
/// frames' 3 x 3 medians. Nothing when both have too few corners, tracks or inliers (never an
/// identity stand-in). `inliers` (optional) gets the count of the estimate returned.
std::optional<cv::Matx23d> lk_affine(const cv::Mat& prev, const cv::Mat& cur,
                                     const LkParams& params, int* inliers = nullptr);

/// How training pairs are drawn.
struct AlignSampleParams {
  /// Training patch inside the alignment crop, px, multiples of 32; 0 = the whole crop.
  int patch_width = 0, patch_height = 0;
  /// Share of real successive pairs (paper: 25 %); the rest are synthetic affines.
  double real_fraction = 0.25;
  /// Standard deviations of the random affine's parameters (each drawn from N(0, sigma); the
  /// scale is 1 + N(0, scale_sigma)).
  double translation_sigma_px = 8;
  double rotation_sigma_deg = 1;
  double scale_sigma = 0.01;
  double shear_sigma = 0.01;
  /// A cell's target is valid only where the image has texture: mean |gradient| of frame t-1
  /// inside the cell (grey levels per px) at least this.
  double min_cell_gradient = 1.0;
  LkParams lk;

  template <class V>
  void fields(V& v) {
    v("patch_width", patch_width, config::in_range(0, 8192));
    v("patch_height", patch_height, config::in_range(0, 8192));
    v("real_fraction", real_fraction, config::in_range(0.0, 1.0));
    v("translation_sigma_px", translation_sigma_px, config::in_range(0.0, 500.0));
    v("rotation_sigma_deg", rotation_sigma_deg, config::in_range(0.0, 45.0));
    v("scale_sigma", scale_sigma, config::in_range(0.0, 0.5));
    v("shear_sigma", shear_sigma, config::in_range(0.0, 0.5));
    v("min_cell_gradient", min_cell_gradient, config::in_range(0.0, 255.0));
    v("lk", lk);
  }
};

/// One training pair with its per-cell target.
struct AlignSample {
  enum class Kind { kSynthetic, kReal };
  Kind kind = Kind::kSynthetic;
  cv::Mat cur, prev;  ///< CV_8UC1 [H, W]: I_t and I_{t-1}, H and W multiples of 32
  cv::Mat flow;       ///< CV_32FC2 [H/32, W/32]: target flow (dx, dy), px, t-1 -> t
  cv::Mat valid;      ///< CV_32FC1 [H/32, W/32]: 1 where the target is valid, else 0
  cv::Matx23d affine = cv::Matx23d(1, 0, 0, 0, 1, 0);  ///< target, patch pixels t-1 -> t
  cv::Point origin;  ///< top-left of the patch in full-frame pixels
};

/// Draws alignment samples and counts what it drew. Thread-safe (the counters are atomic; the
/// random generator is the caller's).
class AlignSampler {
 public:
  explicit AlignSampler(AlignSampleParams params);

  /// Random affine parameters from the configured normal distributions.
  AffineParams draw_affine(std::mt19937_64& rng) const;

  /// A synthetic pair from one full frame (CV_8UC1): prev = a patch of its alignment crop, cur =
  /// that patch warped by `affine` (drawn when not given), sampled from the full frame so that
  /// cells near the patch border still see image content.
  AlignSample synthetic(const cv::Mat& frame, std::mt19937_64& rng,
                        const std::optional<AffineParams>& affine = std::nullopt) const;

  /// A real pair from successive full frames; the target is the LK + RANSAC affine on the same
  /// patch of both. Nothing (and counted in `rejected()`) when the fit fails.
  std::optional<AlignSample> real(const cv::Mat& prev, const cv::Mat& cur,
                                  std::mt19937_64& rng) const;

  /// The validity mask of a target affine on a patch: cell centre mapped inside the patch and
  /// textured enough in prev. CV_32FC1 [H/32, W/32].
  cv::Mat target_validity(const cv::Mat& prev, const cv::Matx23d& affine) const;

  const AlignSampleParams& params() const { return params_; }
  std::int64_t synthetic_count() const { return synthetic_.load(); }
  std::int64_t real_count() const { return real_.load(); }
  std::int64_t rejected() const { return rejected_.load(); }

 private:
  /// The patch (full-frame pixels) of a frame's alignment crop at a random position.
  cv::Rect draw_patch(const cv::Size& frame, std::mt19937_64& rng) const;

  AlignSampleParams params_;
  mutable std::atomic<std::int64_t> synthetic_{0}, real_{0}, rejected_{0};
};

}  // namespace airtrack::data
