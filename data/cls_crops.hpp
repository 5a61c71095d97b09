#pragma once
// The secondary classifier's input (paper III-D: "a fixed-size crop (padded and resized) around
// the bounding boxes detected by the object detectors"): a square window around each detection,
// cut from I_t and from I_{t-1} aligned onto I_t, resized to size x size, plus the training
// augmentation. OpenCV only; the trainer stacks the two crops as the classifier's channels.
//
// Coordinates: frame pixels, pixel (i, j) covering [j, j + 1) x [i, i + 1) (its centre at
// j + 0.5); boxes are x_left, y_top, w, h (core/types.hpp). Homographies act on OpenCV pixel
// coordinates, as cv::warpPerspective applies them (the aligner's and the detector's inputs).

#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"

namespace airtrack::data {

struct ClsCropParams {
  int size = 64;           ///< the classifier's input is size x size px
  double context = 3.0;    ///< window side = context * the box's longer side ...
  double min_window = 24;  ///< ... but at least this many frame px (tiny boxes keep context)

  template <class V>
  void fields(V& v) {
    v("size", size, config::in_range(8, 1024));
    v("context", context, config::in_range(1.0, 100.0));
    v("min_window", min_window, config::in_range(1.0, 4096.0));
  }
};

/// The square window centred on the box centre with side max(min_window, context * max(w, h)),
/// frame px. Square, so resizing it keeps the box's aspect ratio. It may leave the frame.
cv::Rect2d cls_window(const Box& box, const ClsCropParams& p);

/// `window` of the frame resampled to size x size: CV_8UC1 `image` in, CV_8UC1 [size, size] out.
/// Output pixel (u, v) samples the frame at
///   x = window.x + (u + 0.5) * window.width / size - 0.5   (likewise y, OpenCV pixel coords),
/// mapped into `image` by image_to_frame^-1, bilinearly, in one cv::warpPerspective. For I_t
/// the mapping is the identity; for I_{t-1} it is its t-1 -> t homography H, which gives the
/// aligned crop directly. Where the window leaves the image the crop is zero (padded, never
/// shifted back inside: a detection at the border stays centred).
/// Anti-aliasing: when the window is more than 2x larger than the output, the image region it
/// covers is first blurred with a Gaussian of sigma (scale - 1) / 2 (scikit-image's rescale rule;
/// scale = window side / size, the homography between consecutive frames being close to rigid).
cv::Mat cut_window(const cv::Mat& image, const cv::Rect2d& window, int size,
                   const cv::Matx33d& image_to_frame = cv::Matx33d::eye());

/// Training augmentation of the classifier's crops.
struct ClsAugmentParams {
  bool flip = true;         ///< horizontal and vertical flips, each with p = 0.5
  double shift = 0.1;       ///< max window-centre jitter, fraction of the window side, per axis
  double brightness = 0.1;  ///< max additive offset, fraction of 255
  double contrast = 0.2;    ///< gain uniform in [1 - contrast, 1 + contrast]
  double noise = 3.0;       ///< Gaussian pixel noise sigma, grey levels

  template <class V>
  void fields(V& v) {
    v("flip", flip);
    v("shift", shift, config::in_range(0.0, 0.5));
    v("brightness", brightness, config::in_range(0.0, 1.0));
    v("contrast", contrast, config::in_range(0.0, 1.0));
    v("noise", noise, config::in_range(0.0, 255.0));
  }
};

/// `w` moved by uniform offsets in [-shift, shift] * its side, per axis; same size.
cv::Rect2d jitter_window(const cv::Rect2d& w, double shift, std::mt19937_64& rng);

/// Augments the crops of one sample in place: the SAME flips and out = gain * in + offset on
/// every channel (I_t and the aligned I_{t-1} stay registered), then independent Gaussian noise
/// per pixel, rounded and saturated to [0, 255]. Channels: CV_8UC1 of one size; each Mat is
/// replaced by a new one (pixels shared with other Mats are not written).
void augment_channels(std::vector<cv::Mat>& channels, const ClsAugmentParams& p,
                      std::mt19937_64& rng);

}  // namespace airtrack::data
