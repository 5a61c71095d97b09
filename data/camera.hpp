#pragma once
// Pinhole camera, ownship attitude and the homographies that ego-motion induces between frames
// (the frame-alignment problem of the paper, section III-A).
//
// Conventions used everywhere in the generator and its sidecar files:
// - world: NED (x north, y east, z down), metres; the ground is the plane z = 0, so a camera at
//   altitude h has centre z = -h;
// - camera: OpenCV axes (x right, y down, z forward along the optical axis), metres;
// - body: FRD (x forward, y right, z down); the camera looks along the body x axis;
// - pixels: (u, v) = (column, row), pixel centres at integer coordinates.

#include <opencv2/core.hpp>

#include "core/config.hpp"

namespace airtrack::data {

/// Intrinsics: square pixels, principal point at the image centre. The paper's payload has six
/// Sony IMX264 cameras over about 220 deg horizontally, so one camera sees about 37 deg
/// (section IV-B).
struct CameraConfig {
  int width = 640;
  int height = 512;
  double hfov_deg = 37.0;

  template <class V>
  void fields(V& v) {
    v("width", width, config::in_range(32, 16384));
    v("height", height, config::in_range(32, 16384));
    v("hfov_deg", hfov_deg, config::in_range(1.0, 150.0));
  }
};

class PinholeCamera {
 public:
  PinholeCamera() : PinholeCamera(CameraConfig{}) {}
  explicit PinholeCamera(const CameraConfig& c);
  PinholeCamera(int width, int height, double fx, double cx, double cy);

  int width() const { return width_; }
  int height() const { return height_; }
  double fx() const { return fx_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  /// Degrees per pixel at the image centre (the paper's theta, section III-D).
  double deg_per_px() const;
  double hfov_deg() const;

  cv::Matx33d K() const;
  cv::Matx33d K_inv() const;
  /// Pixel of a camera-frame point; the point must be in front (z > 0).
  cv::Point2d project(const cv::Vec3d& p_cam) const;
  /// Unit ray (camera frame) through a pixel.
  cv::Vec3d ray(const cv::Point2d& px) const;

 private:
  int width_, height_;
  double fx_, cx_, cy_;
};

/// Degrees per pixel of frames `width` px wide, as the tracker and the metrics take it:
/// `deg_per_px` when > 0 (a config's own value), else the pinhole camera's at the image centre
/// for a horizontal field of view of `hfov_deg` at that width (AOT: 37 deg over 2448 px =
/// 0.0156625).
double deg_per_px_or_pinhole(double deg_per_px, int width, double hfov_deg);

/// Body -> world rotation from yaw, pitch, roll (radians; aerospace Z-Y-X order).
cv::Matx33d rotation_zyx(double yaw, double pitch, double roll);
/// Camera axes -> body axes (the camera looks forward, image right = body right).
cv::Matx33d camera_to_body();

/// Where a camera is and how it is turned.
struct Pose {
  cv::Matx33d R_wc = cv::Matx33d::eye();  ///< camera -> world rotation
  cv::Vec3d C = {0, 0, 0};                ///< camera centre, world (NED), metres

  /// A camera on a body with attitude yaw/pitch/roll (radians) at `centre`.
  static Pose from_attitude(double yaw, double pitch, double roll, const cv::Vec3d& centre);
  cv::Vec3d to_camera(const cv::Vec3d& p_world) const { return R_wc.t() * (p_world - C); }
  cv::Vec3d to_world(const cv::Vec3d& p_cam) const { return R_wc * p_cam + C; }
};

/// Points at infinity (sky, clouds): pixel of camera `from` (intrinsics K_from) -> pixel of
/// camera `to`: K_to R_to^T R_from K_from^-1. Independent of translation.
cv::Matx33d rotation_homography(const cv::Matx33d& K_from, const Pose& from,
                                const cv::Matx33d& K_to, const Pose& to);

/// Ground plane z = 0 -> image: (X, Y, 1) -> pixel, K R^T [e1 e2 -C].
cv::Matx33d ground_to_image(const cv::Matx33d& K, const Pose& pose);

/// Plane-induced homography of the ground between two cameras: exact for every ground point,
/// whatever the translation (G_to G_from^-1).
cv::Matx33d ground_homography(const cv::Matx33d& K_from, const Pose& from, const cv::Matx33d& K_to,
                              const Pose& to);

/// The horizon (vanishing line of the ground plane) as l = (a, b, c): l . (u, v, 1) > 0 below the
/// horizon (rays pointing down), < 0 above; normalised so that (a, b) is a unit vector, making
/// l . x the signed distance in pixels.
cv::Vec3d horizon_line(const cv::Matx33d& K, const Pose& pose);

/// Applies a homography to a point.
cv::Point2d apply_homography(const cv::Matx33d& H, const cv::Point2d& p);

}  // namespace airtrack::data
