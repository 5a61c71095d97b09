#pragma once
// Detector training crops (paper IV): 512x512 crops, a batch of
// 50 % random crops, 25 % around hard false positives (the false-positive bank) and 25 % around
// true aircraft. Geometry only: which rect of which frame; the trainer picks the frames, points
// and objects. Rects are in full-frame pixels, pixel (i, j) covering [j, j + 1) x [i, i + 1).

#include <random>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"

namespace airtrack::data {

enum class CropKind { kRandom, kHardNegative, kPositive };

/// "random", "hard_negative", "positive".
const char* crop_kind_name(CropKind kind);

struct CropParams {
  int width = 512, height = 512;  ///< crop size, px
  /// Shares of a batch (paper IV: 50 / 25 / 25); they must sum to 1.
  double random = 0.5, hard_negative = 0.25, positive = 0.25;
  /// The crop's target point lands uniformly within +-jitter * crop size of the crop centre,
  /// per axis, so the detector does not learn that objects sit in the middle.
  double jitter = 0.25;
  /// Scale augmentation (CenterNet's random scale): with this probability a crop is cut from
  /// the frame resized by a factor drawn log-uniformly from [scale_min, scale_max] (> 1 zooms
  /// in: a 40 px aircraft becomes an 80 px one), so that the size head sees the large, near
  /// aircraft a dataset holds few of. 0: every crop at the frame's own scale.
  double scale_probability = 0;
  double scale_min = 1, scale_max = 1;
  /// Which crops may be scaled: "all", or "positive" (only the crops around true aircraft, so
  /// the random and hard-negative crops keep the background, glare and buildings at the frame's
  /// scale, where the chain meets them).
  std::string scale_crops = "all";
  /// Which aircraft a positive crop is cut around: each with probability proportional to
  /// (its box's longer side, px)^positive_size_power. 0: uniform over the aircraft, so the few
  /// large, near ones (a synthetic or AOT set holds a few % over 64 px) get a few % of the
  /// positive crops; 0.5 doubles their share and halves that of the aircraft under 16 px.
  double positive_size_power = 0;

  template <class V>
  void fields(V& v) {
    v("width", width, config::in_range(8, 16384));
    v("height", height, config::in_range(8, 16384));
    v("random", random, config::in_range(0.0, 1.0));
    v("hard_negative", hard_negative, config::in_range(0.0, 1.0));
    v("positive", positive, config::in_range(0.0, 1.0));
    v("jitter", jitter, config::in_range(0.0, 0.5));
    v("scale_probability", scale_probability, config::in_range(0.0, 1.0));
    v("scale_min", scale_min, config::in_range(0.05, 20.0));
    v("scale_max", scale_max, config::in_range(0.05, 20.0));
    v("scale_crops", scale_crops, config::one_of({"all", "positive"}));
    v("positive_size_power", positive_size_power, config::in_range(0.0, 8.0));
  }
};

/// A config error naming `crops.<field>` for a share outside [0, 1], shares whose sum differs
/// from 1 by more than 1e-6, a jitter outside [0, 0.5], a positive_size_power outside [0, 8], a
/// non-positive size or scale_min above scale_max.
void validate(const CropParams& params);

/// The kinds of the crops of one batch, in the fixed order random, hard negatives, positives.
/// positives = round(batch * positive), hard negatives = min(round(batch * hard_negative),
/// batch - positives), random = the rest (std::round: halves away from zero). An empty
/// false-positive bank gives its share to random, and so does a lack of positives. A config
/// error for a negative batch size.
std::vector<CropKind> batch_composition(int batch_size, const CropParams& params, bool bank_empty,
                                        bool have_positives);

/// A crop of `crop` size with a uniform random origin, inside the frame where it fits. In a
/// dimension where the frame is smaller than the crop the rect starts at 0 and extends past the
/// frame (extract_crop pads with zeros).
cv::Rect random_crop(cv::Size frame, cv::Size crop, std::mt19937_64& rng);

/// A crop of `crop` size containing `point` (frame px), the point placed uniformly within
/// +-jitter * crop size of the crop centre, then shifted to lie inside the frame in each
/// dimension where the frame is at least the crop (starting at 0 where it is smaller). The
/// point always ends inside the crop: rect.x <= point.x < rect.x + rect.width (likewise y). A
/// point outside the frame is first moved to the nearest frame pixel.
cv::Rect crop_around(cv::Point2d point, cv::Size frame, cv::Size crop, double jitter,
                     std::mt19937_64& rng);

/// `rect` of `image` (any type and channel count), zeros where the rect leaves the image; a new
/// continuous Mat of rect.size().
cv::Mat extract_crop(const cv::Mat& image, cv::Rect rect);

/// The scale of one crop of `kind`: 1, or with probability scale_probability a factor
/// log-uniform in [scale_min, scale_max]. Draws nothing from `rng` when the params cannot scale
/// (probability 0 or both bounds 1) or do not scale this kind (scale_crops), so such a config's
/// batches are those of a config without the fields.
double draw_scale(const CropParams& params, CropKind kind, std::mt19937_64& rng);

/// An index drawn with probability weight_i / total from `cumulative`, the running sums of
/// non-negative weights (non-decreasing, the last > 0): one uniform draw u in [0, total) and
/// the first index whose running sum exceeds u, so an item of weight 0 is never drawn.
std::size_t pick_weighted(const std::vector<double>& cumulative, std::mt19937_64& rng);

/// Where a training crop comes from: `rect` in the pixels of the frame resized by `scale`, so
/// that a frame point p (continuous pixel coordinates) lands at scale * p - rect.tl() in the
/// crop. Scale 1 is a plain rect of the frame.
struct CropWindow {
  cv::Rect rect;
  double scale = 1;

  /// The frame of `frame` px resized by the scale (rounded up): the rects' frame.
  cv::Size scaled(cv::Size frame) const;
  cv::Point2d to_crop(cv::Point2d p) const;
  Box to_crop(const Box& b) const;
  Box to_frame(const Box& b) const;
  /// Crop pixel indices to frame pixel indices (OpenCV's convention, a pixel's centre at its
  /// integer index), as cv::warpPerspective's inverse map takes it.
  cv::Matx33d crop_to_frame() const;
};

/// The crop `window` of `image`: extract_crop at scale 1, else the frame resized by bilinear
/// interpolation (zeros outside it).
cv::Mat extract_crop(const cv::Mat& image, const CropWindow& window);

}  // namespace airtrack::data
