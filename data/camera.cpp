#include "data/camera.hpp"

#include <cmath>

#include "core/error.hpp"

namespace airtrack::data {

namespace {
constexpr double kPi = 3.14159265358979323846;
}

PinholeCamera::PinholeCamera(const CameraConfig& c)
    : width_(c.width), height_(c.height), cx_((c.width - 1) / 2.0), cy_((c.height - 1) / 2.0) {
  if (!(c.hfov_deg > 0 && c.hfov_deg < 180))
    config_error("camera.hfov_deg: expected a value in (0, 180), got " +
                 std::to_string(c.hfov_deg));
  // The horizontal FOV spans the outer pixel edges: width / 2 pixels from the centre line.
  fx_ = (c.width / 2.0) / std::tan(c.hfov_deg * kPi / 360.0);
}

PinholeCamera::PinholeCamera(int width, int height, double fx, double cx, double cy)
    : width_(width), height_(height), fx_(fx), cx_(cx), cy_(cy) {}

double PinholeCamera::deg_per_px() const { return std::atan(1.0 / fx_) * 180.0 / kPi; }
double PinholeCamera::hfov_deg() const { return 2.0 * std::atan(width_ / 2.0 / fx_) * 180.0 / kPi; }

cv::Matx33d PinholeCamera::K() const { return {fx_, 0, cx_, 0, fx_, cy_, 0, 0, 1}; }
cv::Matx33d PinholeCamera::K_inv() const {
  return {1 / fx_, 0, -cx_ / fx_, 0, 1 / fx_, -cy_ / fx_, 0, 0, 1};
}

cv::Point2d PinholeCamera::project(const cv::Vec3d& p) const {
  return {fx_ * p[0] / p[2] + cx_, fx_ * p[1] / p[2] + cy_};
}

cv::Vec3d PinholeCamera::ray(const cv::Point2d& px) const {
  return cv::normalize(cv::Vec3d((px.x - cx_) / fx_, (px.y - cy_) / fx_, 1.0));
}

double deg_per_px_or_pinhole(double deg_per_px, int width, double hfov_deg) {
  if (deg_per_px > 0) return deg_per_px;
  CameraConfig camera;
  camera.width = width;
  camera.hfov_deg = hfov_deg;
  return PinholeCamera(camera).deg_per_px();
}

cv::Matx33d rotation_zyx(double yaw, double pitch, double roll) {
  const double cy = std::cos(yaw), sy = std::sin(yaw), cp = std::cos(pitch), sp = std::sin(pitch),
               cr = std::cos(roll), sr = std::sin(roll);
  const cv::Matx33d Rz(cy, -sy, 0, sy, cy, 0, 0, 0, 1);
  const cv::Matx33d Ry(cp, 0, sp, 0, 1, 0, -sp, 0, cp);
  const cv::Matx33d Rx(1, 0, 0, 0, cr, -sr, 0, sr, cr);
  return Rz * Ry * Rx;
}

cv::Matx33d camera_to_body() {
  // Columns: camera x (right) -> body y, camera y (down) -> body z, camera z (fwd) -> body x.
  return {0, 0, 1, 1, 0, 0, 0, 1, 0};
}

Pose Pose::from_attitude(double yaw, double pitch, double roll, const cv::Vec3d& centre) {
  Pose p;
  p.R_wc = rotation_zyx(yaw, pitch, roll) * camera_to_body();
  p.C = centre;
  return p;
}

cv::Matx33d rotation_homography(const cv::Matx33d& K_from, const Pose& from,
                                const cv::Matx33d& K_to, const Pose& to) {
  return K_to * to.R_wc.t() * from.R_wc * K_from.inv();
}

cv::Matx33d ground_to_image(const cv::Matx33d& K, const Pose& pose) {
  const cv::Matx33d Rt = pose.R_wc.t();
  const cv::Vec3d t = -(Rt * pose.C);
  // Columns: R^T e1, R^T e2, -R^T C (a ground point is X e1 + Y e2).
  const cv::Matx33d M(Rt(0, 0), Rt(0, 1), t[0], Rt(1, 0), Rt(1, 1), t[1], Rt(2, 0), Rt(2, 1), t[2]);
  return K * M;
}

cv::Matx33d ground_homography(const cv::Matx33d& K_from, const Pose& from, const cv::Matx33d& K_to,
                              const Pose& to) {
  return ground_to_image(K_to, to) * ground_to_image(K_from, from).inv();
}

cv::Vec3d horizon_line(const cv::Matx33d& K, const Pose& pose) {
  // A pixel's world ray is R K^-1 x; it points down when its z (NED) component is positive.
  const cv::Matx33d M = pose.R_wc * K.inv();
  cv::Vec3d l(M(2, 0), M(2, 1), M(2, 2));
  const double n = std::hypot(l[0], l[1]);
  return n > 0 ? l / n : l;
}

cv::Point2d apply_homography(const cv::Matx33d& H, const cv::Point2d& p) {
  const cv::Vec3d q = H * cv::Vec3d(p.x, p.y, 1.0);
  return {q[0] / q[2], q[1] / q[2]};
}

}  // namespace airtrack::data
