// Pinhole camera and ego-motion homographies, against values computed by hand.
#include <cmath>

#include <gtest/gtest.h>

#include "data/camera.hpp"
#include "data/synth/render_objects.hpp"
#include "data/synth/render_scene.hpp"

namespace airtrack::data {
namespace {

using namespace airtrack::data::synth;  // the renderer under test

constexpr double kDeg = 3.14159265358979323846 / 180.0;

PinholeCamera small_camera() { return PinholeCamera(CameraConfig{640, 512, 37.0}); }

TEST(Camera, FocalLengthFromFov) {
  // fx = (640 / 2) / tan(18.5 deg) = 956.379; principal point at the centre pixel.
  const PinholeCamera cam = small_camera();
  EXPECT_NEAR(cam.fx(), 956.3792, 1e-3);
  EXPECT_DOUBLE_EQ(cam.cx(), 319.5);
  EXPECT_DOUBLE_EQ(cam.cy(), 255.5);
  EXPECT_NEAR(cam.deg_per_px(), 0.059909, 1e-6);
  EXPECT_NEAR(cam.hfov_deg(), 37.0, 1e-9);
}

TEST(Camera, DegPerPxIsTheConfigsOwnOrThePinholesAtTheWidth) {
  // 640 px at 37 deg: the camera above. 2448 px: fx = 1224 / tan(18.5 deg) = 3658.15, so
  // atan(1 / fx) = 0.0156625 deg (the AOT camera).
  EXPECT_NEAR(deg_per_px_or_pinhole(0, 640, 37.0), 0.059909, 1e-6);
  EXPECT_NEAR(deg_per_px_or_pinhole(0, 2448, 37.0), 0.0156625, 1e-7);
  EXPECT_EQ(deg_per_px_or_pinhole(0.02, 2448, 37.0), 0.02);
}

TEST(Camera, ProjectsWorldPointToHandComputedPixel) {
  // Camera 500 m up, facing east (yaw 90 deg), level. A point 1000 m east, 20 m north and
  // 100 m higher: camera x (right = south) = -20, y (down) = -100, z = 1000, so
  // u = 319.5 + 956.379 * -0.02 = 300.372, v = 255.5 + 956.379 * -0.1 = 159.862.
  const PinholeCamera cam = small_camera();
  const Pose pose = Pose::from_attitude(90 * kDeg, 0, 0, {0, 0, -500});
  const cv::Vec3d pc = pose.to_camera({20, 1000, -600});
  EXPECT_NEAR(pc[0], -20, 1e-9);
  EXPECT_NEAR(pc[1], -100, 1e-9);
  EXPECT_NEAR(pc[2], 1000, 1e-9);
  const cv::Point2d px = cam.project(pc);
  EXPECT_NEAR(px.x, 300.3724, 1e-3);
  EXPECT_NEAR(px.y, 159.8621, 1e-3);
  // And the ray back through that pixel points at the world point.
  const cv::Vec3d d = pose.R_wc * cam.ray(px);
  const cv::Vec3d expected = cv::normalize(cv::Vec3d(20, 1000, -100));
  EXPECT_NEAR(cv::norm(d - expected), 0, 1e-9);
}

TEST(Camera, YawRotationHomographyShiftsCentre) {
  // Yawing right by 1 deg moves a point at infinity on the optical axis left by fx tan(1 deg):
  // 319.5 - 16.694 = 302.806.
  const PinholeCamera cam = small_camera();
  const Pose a = Pose::from_attitude(0.3, 0, 0, {0, 0, -300});
  const Pose b = Pose::from_attitude(0.3 + 1 * kDeg, 0, 0, {40, 5, -300});
  const cv::Matx33d H = rotation_homography(cam.K(), a, cam.K(), b);
  const cv::Point2d p = apply_homography(H, {319.5, 255.5});
  EXPECT_NEAR(p.x, 302.8063, 1e-3);
  EXPECT_NEAR(p.y, 255.5, 1e-6);
}

TEST(Camera, GroundHomographyMapsGroundPointsUnderTranslation) {
  const PinholeCamera cam = small_camera();
  const Pose a = Pose::from_attitude(0.2, -4 * kDeg, 2 * kDeg, {100, 50, -400});
  const Pose b = Pose::from_attitude(0.21, -3.7 * kDeg, 1.5 * kDeg, {200, 80, -420});
  const cv::Matx33d H = ground_homography(cam.K(), a, cam.K(), b);
  for (const cv::Vec3d& g : {cv::Vec3d(3000, 700, 0), cv::Vec3d(2000, 900, 0)}) {
    const cv::Point2d pa = cam.project(a.to_camera(g)), pb = cam.project(b.to_camera(g));
    const cv::Point2d m = apply_homography(H, pa);
    EXPECT_NEAR(m.x, pb.x, 1e-6);
    EXPECT_NEAR(m.y, pb.y, 1e-6);
    // The translation matters: the rotation homography alone misses by more than a pixel.
    const cv::Point2d r = apply_homography(rotation_homography(cam.K(), a, cam.K(), b), pa);
    EXPECT_GT(cv::norm(r - pb), 1.0);
  }
}

TEST(Camera, HorizonLineFollowsPitch) {
  // Nose up by 2 deg: the horizon moves down by fx tan(2 deg) to row 255.5 + 33.398 = 288.897.
  const PinholeCamera cam = small_camera();
  const cv::Vec3d l = horizon_line(cam.K(), Pose::from_attitude(1.0, 2 * kDeg, 0, {0, 0, -100}));
  EXPECT_NEAR(l[0], 0, 1e-12);
  EXPECT_NEAR(-l[2] / l[1], 288.8975, 1e-3);
  EXPECT_GT(l.dot(cv::Vec3d(100, 500, 1)), 0);  // bottom rows are ground
}

TEST(Camera, ModelBoxIsFocalTimesSizeOverRange) {
  // An 11 m span airplane head-on at 1000 m: width = 956.379 * 11 / 1000 = 10.52 px (the wing
  // tips are a little nearer than the centre, so slightly more).
  const PinholeCamera cam = small_camera();
  const Pose pose = Pose::from_attitude(0, 0, 0, {0, 0, -500});
  const cv::Vec3d P(1000, 0, -500);
  const cv::Matx33d R = rotation_zyx(3.14159265358979323846, 0, 0);  // flying towards us
  const Silhouette s = project_model(airplane_model(11), R, P, cam, pose);
  ASSERT_TRUE(s.in_front);
  EXPECT_NEAR(s.box.width, 10.52, 0.15);
  EXPECT_NEAR(s.box.x + s.box.width / 2, 319.5, 1e-6);
  // Broadside at 2000 m the length (0.79 span) dominates: 956.379 * 8.69 / 2000 = 4.15 px.
  const Silhouette side =
      project_model(airplane_model(11), rotation_zyx(kDeg * 90, 0, 0), {2000, 0, -500}, cam, pose);
  EXPECT_NEAR(side.box.width, 956.379 * 0.79 * 11 / 2000, 0.2);
}

TEST(Camera, SilhouetteIsSubPixelAccurate) {
  // A 1 m square plate facing the camera at 100 m is 9.5638 px wide; its drawn coverage sums to
  // its area and its centroid lands on the projected centre, at a sub-pixel position.
  const PinholeCamera cam = small_camera();
  const Pose pose;  // identity: camera axes are the world axes, centre at the origin
  Model plate{ModelPart{{{-0.5, -0.5, 0}, {0.5, -0.5, 0}, {0.5, 0.5, 0}, {-0.5, 0.5, 0}}, 1.0f}};
  const cv::Vec3d P(0.0337 * 100 / cam.fx() * 10, 0.021, 100);
  const Silhouette s = project_model(plate, cv::Matx33d::eye(), P, cam, pose);
  cv::Mat img = cv::Mat::zeros(512, 640, CV_16U);
  draw_silhouette(img, s, {0, 0}, 255.0, 0.0);
  cv::Mat f;
  img.convertTo(f, CV_64F, 1.0 / (255 * kLevelScale));
  const cv::Moments m = cv::moments(f);
  const double side = cam.fx() / 100.0;
  // The raster includes edge sub-samples: up to ~1/16 px more on each side.
  EXPECT_NEAR(m.m00, side * side, 0.05 * side * side);
  const cv::Point2d c = cam.project(P);
  EXPECT_NEAR(m.m10 / m.m00, c.x, 0.05);  // 1/20 px: the raster rounds edges to 1/8 px
  EXPECT_NEAR(m.m01 / m.m00, c.y, 0.05);
}

}  // namespace
}  // namespace airtrack::data
