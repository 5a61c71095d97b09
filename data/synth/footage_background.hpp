#pragma once
// The frames of real flights (any AOT-layout dataset: hours of a user's own footage, labelled or
// not) as the backgrounds of generated flights (GenerateConfig::background.footage). A footage
// flight takes a run of consecutive frames of one source flight, fits each to the camera
// (scaled to cover, centre-cropped, as a photo is), and draws new intruders into them:
// - the camera's motion is the footage's own, estimated frame to frame with Lucas-Kanade +
//   RANSAC (data/align_samples.hpp lk_affine) and read as a pure rotation (the nearest rotation
//   to K^-1 A K), so the new intruders move with the background as a camera on that aircraft
//   would see them: the sidecar's `homography_sky` is that rotation's, its `homography` (the
//   background's alignment) the LK estimate itself;
// - the camera config's hfov should be the footage's over the fitted crop: the rotation is read
//   with the camera's K;
// - the source's labelled objects are kept, their boxes mapped through the fit, beside the new
//   ones (whose ids begin with "Synth" so that none collides with a source id); a new object is
//   not drawn, nor labelled, in a frame where its box would touch a source object's.

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/types.hpp"
#include "data/align_samples.hpp"
#include "data/dataset.hpp"

namespace airtrack::data::synth {

/// A cover fit of a source image onto a canvas: canvas x = sx x source x - offset.x (and y).
struct CoverFit {
  double sx = 1, sy = 1;  ///< scaled size / source size per axis (equal up to rounding)
  cv::Point offset{0, 0};
  cv::Size scaled;  ///< the source scaled, before the centre crop
};

/// The fit that scales `source` to cover `canvas` (the larger of the two ratios) and crops its
/// centre: the rule of photo_canvas (data/synth/photo_background.hpp).
CoverFit cover_fit(cv::Size source, cv::Size canvas);
/// `gray` (CV_8UC1 of the fit's source size) resized (area averaging down, bicubic up) and
/// cropped to `canvas`.
cv::Mat apply_fit(const cv::Mat& gray, const CoverFit& fit, cv::Size canvas);
/// A source box through the fit, clipped to `canvas`; zero width or height when nothing is left.
Box fit_box(const Box& box, const CoverFit& fit, cv::Size canvas);

/// The camera rotation between two frames whose image motion (frame t-1 -> t pixels) over a
/// `canvas`-sized image is the affine `a`, for a camera of intrinsics K that only rotates: the
/// rotation that best maps the viewing rays of a 9 x 9 grid of pixels onto the rays of their
/// images under `a` (orthogonal Procrustes, by SVD). It is R_t^T R_{t-1} for camera -> world
/// rotations R. (The rotation nearest K^-1 [a; 0 0 1] K itself would be wrong by half the pan:
/// that matrix is a shear, not a rotation, out of the image plane.)
cv::Matx33d rotation_of_affine(const cv::Matx23d& a, const cv::Matx33d& K, cv::Size canvas);

/// A run of consecutive frames of one source flight, as a footage flight uses it.
struct FootageClip {
  const Flight* flight = nullptr;
  int start = 0;  ///< index of the first frame in flight->frames
  CoverFit fit;
  /// Per frame k: the background's motion from frame k-1 (LK + RANSAC affine as a 3x3), and
  /// the camera rotation R_k^T R_{k-1} read from it; identity for k = 0 and where LK found no
  /// estimate.
  std::vector<cv::Matx33d> motions, rotations;
  int lk_failures = 0;       ///< pairs without an LK estimate (taken as no motion)
  double noise_sigma = 0;    ///< the noise of the fitted first frame (Immerkaer)
  std::string name() const;  ///< "footage:<flight id>@<start>", the sidecar's `background`
};

/// The source flights with at least `frames` frames. An input Error naming `field` and the
/// dataset when it has none.
std::vector<const Flight*> footage_flights(const Dataset& footage, int frames,
                                           const std::string& field);

/// Reads frames [start, start + frames) of `flight` (an input Error naming a file that does not
/// decode, or whose size differs from the first's), fits them to `canvas` and estimates the
/// rotations between consecutive ones.
FootageClip read_footage_clip(const Flight& flight, int start, int frames, cv::Size canvas,
                              const cv::Matx33d& K, const LkParams& lk);

/// Frame k of the clip, fitted to the canvas (CV_8UC1).
cv::Mat footage_frame(const FootageClip& clip, int k, cv::Size canvas);

}  // namespace airtrack::data::synth
