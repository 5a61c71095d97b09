#pragma once
// Airborne objects as small 3-D models (convex parts) projected through the pinhole camera and
// rasterised with supersampling, motion blur and the optics' point spread: the sub-pixel
// aircraft of AOT, a few pixels wide (paper section IV-A: box areas 4 to 1000 px^2).

#include <vector>

#include <opencv2/core.hpp>

#include "data/camera.hpp"

namespace airtrack::data::synth {

/// A convex part: its points in body axes (x forward, y right, z down), metres. `alpha` < 1 for
/// see-through parts (rotor discs).
struct ModelPart {
  std::vector<cv::Vec3d> points;
  float alpha = 1.0f;
};
/// Parts drawn in order (translucent ones first).
using Model = std::vector<ModelPart>;

/// High-wing light aircraft scaled to `span_m` (Cessna 172/182: 11 m span, 8.3 m long).
Model airplane_model(double span_m);
/// Helicopter with main rotor diameter `rotor_m` (Bell 206: 10 m).
Model helicopter_model(double rotor_m);
/// Quadcopter, `span_m` tip to tip.
Model drone_model(double span_m);
/// Bird with wingspan `span_m`, wings raised by `flap_rad` (positive up).
Model bird_model(double span_m, double flap_rad);
/// A box `length` x `width` x `height` m standing on the body origin (z down: from 0 up to
/// -height): vehicles, buildings, masts, and flattened cloud wisps.
Model cuboid_model(double length, double width, double height);

/// A model's projection: one convex hull per part (pixels) and the tight box of all of them.
struct Silhouette {
  std::vector<std::vector<cv::Point2f>> hulls;
  std::vector<float> alpha;
  cv::Rect2d box;         ///< box: x_left, y_top, w, h in pixels (tight projected extent)
  bool in_front = false;  ///< every point at least 1 m in front of the camera
};

/// Projects `model` with body -> world rotation `R_wb` at world position `position`.
Silhouette project_model(const Model& model, const cv::Matx33d& R_wb, const cv::Vec3d& position,
                         const PinholeCamera& camera, const Pose& pose);

/// Composites the silhouette into `image16` (CV_16U, level * 256) at gray `level` (0..255):
/// coverage from an 8x supersampled raster averaged over the exposure (the image moves by
/// `blur_px` during it), blurred by a Gaussian PSF of `psf_sigma_px`.
void draw_silhouette(cv::Mat& image16, const Silhouette& s, cv::Point2d blur_px, double level,
                     double psf_sigma_px);

}  // namespace airtrack::data::synth
