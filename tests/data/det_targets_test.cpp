// Detector training targets (paper III-B): CenterNet radius, Gaussian rendering, minimum box,
// per-slot index / offset / size / track / range with their masks.
#include "data/det_targets.hpp"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace airtrack::data {
namespace {

TargetObject object(double x, double y, double w, double h) {
  TargetObject o;
  o.box = {x, y, w, h};
  return o;
}

bool same_mat(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

TEST(GaussianRadius, HandWorkedSquareAndOblongBoxes) {
  // 10 x 10 at 0.7. Case 1: b = 20, c = 100 * 0.3 / 1.7 = 17.647, (20 + sqrt(329.41)) / 2 = 19.07.
  // Case 2: a = 4, b = 40, c = 30: (40 + sqrt(1600 - 480)) / 2 = 36.73. Case 3: a = 2.8,
  // b = -28, c = -30: (-28 + sqrt(784 + 336)) / 2 = -14 + sqrt(280) = 2.7332, the smallest.
  EXPECT_NEAR(gaussian_radius(10, 10), -14 + std::sqrt(280.0), 1e-12);
  // 4 x 8, case 3: a = 2.8, b = -1.4 * 12 = -16.8, c = -0.3 * 32 = -9.6:
  // (-16.8 + sqrt(282.24 + 107.52)) / 2 = (-16.8 + sqrt(389.76)) / 2 = 1.47117.
  EXPECT_NEAR(gaussian_radius(4, 8), (-16.8 + std::sqrt(389.76)) / 2, 1e-12);
  EXPECT_NEAR(gaussian_radius(8, 4), gaussian_radius(4, 8), 1e-12);
  // A looser overlap allows a larger shift: case 3 at 0.5 for 10 x 10: a = 2, b = -20, c = -50:
  // (-20 + sqrt(400 + 400)) / 2 = 4.142.
  EXPECT_NEAR(gaussian_radius(10, 10, 0.5), (-20 + std::sqrt(800.0)) / 2, 1e-12);
}

TEST(DrawGaussian, PeakNeighboursMaxAndRadius) {
  cv::Mat hm = cv::Mat::zeros(7, 7, CV_32FC1);
  hm.at<float>(3, 4) = 0.9f;  // right neighbour, above the Gaussian there: kept
  hm.at<float>(2, 3) = 0.1f;  // upper neighbour, below it: raised
  draw_gaussian(hm, {3, 3}, 2);
  // r = 2: sigma = 5 / 6, 2 sigma^2 = 50 / 36; axis neighbour exp(-36 / 50) = exp(-0.72).
  EXPECT_EQ(hm.at<float>(3, 3), 1.0f);
  EXPECT_NEAR(hm.at<float>(3, 2), std::exp(-0.72), 1e-6);
  EXPECT_NEAR(hm.at<float>(2, 3), std::exp(-0.72), 1e-6);
  EXPECT_EQ(hm.at<float>(3, 4), 0.9f);
  EXPECT_NEAR(hm.at<float>(2, 2), std::exp(-2 * 0.72), 1e-6);  // diagonal, d^2 = 2
  EXPECT_NEAR(hm.at<float>(5, 3), std::exp(-4 * 0.72), 1e-6);  // d = 2, the edge of the square
  EXPECT_EQ(hm.at<float>(3, 6), 0.0f);                         // d = 3 > r
  EXPECT_NEAR(hm.at<float>(1, 1), std::exp(-8 * 0.72), 1e-6);  // corner of the (2r+1)^2 square
  EXPECT_EQ(hm.at<float>(0, 0), 0.0f);
}

TEST(DrawGaussian, ClippedAtTheBorderAndRadiusZero) {
  cv::Mat hm = cv::Mat::zeros(4, 4, CV_32FC1);
  draw_gaussian(hm, {0, 0}, 2);
  EXPECT_EQ(hm.at<float>(0, 0), 1.0f);
  EXPECT_NEAR(hm.at<float>(0, 1), std::exp(-0.72), 1e-6);
  EXPECT_EQ(hm.at<float>(3, 3), 0.0f);
  cv::Mat one = cv::Mat::zeros(3, 3, CV_32FC1);
  draw_gaussian(one, {1, 1}, 0);  // sigma 1/6: a single cell of exactly 1
  EXPECT_EQ(cv::sum(one)[0], 1.0);
  cv::Mat none = cv::Mat::zeros(3, 3, CV_32FC1);
  draw_gaussian(none, {-5, 1}, 2);  // entirely outside
  EXPECT_EQ(cv::countNonZero(none), 0);
}

TEST(DrawGaussian, EllipticalHasARadiusAndASigmaPerAxis) {
  cv::Mat hm = cv::Mat::zeros(7, 7, CV_32FC1);
  draw_gaussian(hm, {3, 3}, 2, 1);
  // rx = 2: sigma_x = 5 / 6, 2 sigma_x^2 = 50 / 36; ry = 1: sigma_y = 0.5, 2 sigma_y^2 = 0.5.
  EXPECT_EQ(hm.at<float>(3, 3), 1.0f);
  EXPECT_NEAR(hm.at<float>(3, 5), std::exp(-4 * 0.72), 1e-6);      // dx = 2, the edge across
  EXPECT_NEAR(hm.at<float>(4, 3), std::exp(-2.0), 1e-6);           // dy = 1
  EXPECT_NEAR(hm.at<float>(2, 5), std::exp(-4 * 0.72 - 2), 1e-6);  // corner of the 5 x 3 cells
  EXPECT_EQ(hm.at<float>(5, 3), 0.0f);                             // dy = 2 > ry
  EXPECT_EQ(hm.at<float>(3, 6), 0.0f);                             // dx = 3 > rx
  EXPECT_EQ(cv::countNonZero(hm), 15);
  cv::Mat none = cv::Mat::zeros(3, 3, CV_32FC1);
  draw_gaussian(none, {1, 1}, 1, -1);
  EXPECT_EQ(cv::countNonZero(none), 0);
}

TEST(RenderTargets, IndexOffsetAndSizeOfAKnownBox) {
  // Crop 60 x 44 at stride 8: heatmap ceil(44 / 8) x ceil(60 / 8) = 6 x 8.
  // Box (20, 10, 12, 6): centre (26, 13); /8 = (3.25, 1.625): cell (3, 1), offset (0.25, 0.625),
  // index 1 * 8 + 3 = 11, size (12 / 8, 6 / 8) = (1.5, 0.75).
  TargetParams p;
  p.max_objects = 3;
  const DetTargets t = render_targets({object(20, 10, 12, 6)}, {60, 44}, p);
  ASSERT_EQ(t.heatmap.rows, 6);
  ASSERT_EQ(t.heatmap.cols, 8);
  EXPECT_EQ(t.count, 1);
  ASSERT_EQ(t.index.size(), 3u);
  ASSERT_EQ(t.size.size(), 6u);
  EXPECT_EQ(t.index[0], 11);
  EXPECT_FLOAT_EQ(t.offset[0], 0.25f);
  EXPECT_FLOAT_EQ(t.offset[1], 0.625f);
  EXPECT_FLOAT_EQ(t.size[0], 1.5f);
  EXPECT_FLOAT_EQ(t.size[1], 0.75f);
  EXPECT_EQ(t.heatmap.at<float>(1, 3), 1.0f);
  // radius: case 3 for 0.75 x 1.5 cells, (-3.15 + sqrt(9.9225 + 3.78)) / 2 = 0.276 -> 0.
  EXPECT_EQ(cv::sum(t.heatmap)[0], 1.0);
  EXPECT_EQ(t.reg_mask, (std::vector<std::uint8_t>{1, 0, 0}));
  EXPECT_EQ(t.track_mask, (std::vector<std::uint8_t>{0, 0, 0}));
  EXPECT_EQ(t.range_mask, (std::vector<std::uint8_t>{0, 0, 0}));
  EXPECT_EQ(t.index[1], 0);
  EXPECT_EQ(t.size[2], 0.f);
}

TEST(RenderTargets, LargeBoxRadiusInCells) {
  // 80 x 80 px = 10 x 10 cells: radius floor(-14 + sqrt(280)) = floor(2.733) = 2; centre (44, 44)
  // -> cell (5, 5); two cells away exp(-4 * 0.72) as for draw_gaussian with r = 2, three: 0.
  const DetTargets t = render_targets({object(4, 4, 80, 80)}, {96, 96}, {});
  EXPECT_EQ(t.heatmap.at<float>(5, 5), 1.0f);
  EXPECT_NEAR(t.heatmap.at<float>(5, 7), std::exp(-4 * 0.72), 1e-6);
  EXPECT_EQ(t.heatmap.at<float>(5, 8), 0.0f);
}

TEST(RenderTargets, ABoxUnderTheMinimumRendersAsTheMinimumBox) {
  // Default min box 3 px: a 2x2 and a 3x3 box at centre (13, 13) both have size 3 / 8 = 0.375.
  const DetTargets a = render_targets({object(12, 12, 2, 2)}, {32, 32}, {});
  const DetTargets b = render_targets({object(11.5, 11.5, 3, 3)}, {32, 32}, {});
  EXPECT_TRUE(same_mat(a.heatmap, b.heatmap));
  EXPECT_FLOAT_EQ(a.size[0], 0.375f);
  EXPECT_FLOAT_EQ(a.size[1], 0.375f);
  EXPECT_EQ(a.size, b.size);
  EXPECT_EQ(a.offset, b.offset);
  // A 32 px minimum box is 4 x 4 cells: radius floor(0.2733 * 4) = 1, so the 2x2 box gets a 3x3
  // Gaussian (its own radius would be 0) and the heatmap is that of a real 32x32 box.
  TargetParams p;
  p.min_box_px = 32;
  const DetTargets c = render_targets({object(12, 12, 2, 2)}, {64, 64}, p);
  const DetTargets d = render_targets({object(-3, -3, 32, 32)}, {64, 64}, p);
  EXPECT_TRUE(same_mat(c.heatmap, d.heatmap));
  // r = 1: sigma = 0.5, neighbour exp(-1 / (2 * 0.25)) = exp(-2).
  EXPECT_NEAR(c.heatmap.at<float>(1, 2), std::exp(-2.0), 1e-6);
  EXPECT_FLOAT_EQ(c.size[0], 4.0f);
}

TEST(RenderTargets, MinRadiusFloorsTheGaussian) {
  TargetParams p;
  p.min_radius = 1;
  const DetTargets t = render_targets({object(12, 12, 2, 2)}, {32, 32}, p);
  // Centre (13, 13) -> cell (1, 1); radius max(1, 0) = 1: neighbours exp(-2), diagonal exp(-4).
  EXPECT_EQ(t.heatmap.at<float>(1, 1), 1.0f);
  EXPECT_NEAR(t.heatmap.at<float>(1, 0), std::exp(-2.0), 1e-6);
  EXPECT_NEAR(t.heatmap.at<float>(0, 0), std::exp(-4.0), 1e-6);
  EXPECT_EQ(t.heatmap.at<float>(3, 1), 0.0f);
}

TEST(RenderTargets, EllipticalShapeSpreadsTheOblongBoxOfANearAircraft) {
  // A 100 x 35 px wing-on aircraft at stride 8: 12.5 x 4.375 cells, centre (64, 28) -> cell
  // (8, 3) of the 8 x 20 map of a 160 x 64 crop. Round: gaussian_radius(4.375, 12.5) = 1.8
  // (the third case, set by the short side): radius 1 both ways, so 3 cells from the centre is
  // a negative.
  const TargetObject near_aircraft = object(14, 10.5, 100, 35);
  const DetTargets round = render_targets({near_aircraft}, {160, 64}, {});
  EXPECT_EQ(round.heatmap.at<float>(3, 8), 1.0f);
  EXPECT_EQ(round.heatmap.at<float>(3, 11), 0.0f);
  EXPECT_EQ(cv::countNonZero(round.heatmap), 9);
  // Elliptical (alpha 0.54): rx = floor(0.54 * 12.5 / 2) = floor(3.375) = 3 (sigma 7 / 6,
  // 2 sigma^2 = 98 / 36), ry = floor(0.54 * 4.375 / 2) = floor(1.18) = 1 (sigma 0.5).
  TargetParams p;
  p.shape = "elliptical";
  const DetTargets t = render_targets({near_aircraft}, {160, 64}, p);
  EXPECT_EQ(t.heatmap.at<float>(3, 8), 1.0f);
  EXPECT_NEAR(t.heatmap.at<float>(3, 11), std::exp(-9 * 36 / 98.0), 1e-6);
  EXPECT_NEAR(t.heatmap.at<float>(3, 5), std::exp(-9 * 36 / 98.0), 1e-6);
  EXPECT_EQ(t.heatmap.at<float>(3, 12), 0.0f);
  EXPECT_NEAR(t.heatmap.at<float>(4, 8), std::exp(-2.0), 1e-6);
  EXPECT_EQ(t.heatmap.at<float>(5, 8), 0.0f);
  EXPECT_EQ(cv::countNonZero(t.heatmap), 7 * 3);
  // The regression targets do not depend on the shape.
  EXPECT_EQ(t.index, round.index);
  EXPECT_EQ(t.size, round.size);
  EXPECT_EQ(t.offset, round.offset);
  // A small aircraft (16 x 5 px: 2 x 0.625 cells) gets floor(0.54) = 0 both ways: min_radius.
  p.min_radius = 1;
  const DetTargets small = render_targets({object(8, 8, 16, 5)}, {32, 32}, p);
  EXPECT_EQ(cv::countNonZero(small.heatmap), 9);
}

TEST(RenderTargets, TrackOffsetOnlyWithAPreviousCentre) {
  TargetObject a = object(20, 10, 12, 6);  // centre (26, 13)
  a.prev_centre = cv::Point2d(30, 5);
  const TargetObject b = object(40, 30, 4, 4);
  const DetTargets t = render_targets({a, b}, {64, 48}, {});
  ASSERT_EQ(t.count, 2);
  // (prev - c) / 8 = ((30 - 26) / 8, (5 - 13) / 8) = (0.5, -1).
  EXPECT_FLOAT_EQ(t.track[0], 0.5f);
  EXPECT_FLOAT_EQ(t.track[1], -1.0f);
  EXPECT_EQ(t.track_mask[0], 1);
  EXPECT_EQ(t.track_mask[1], 0);
  EXPECT_EQ(t.track[2], 0.f);
  EXPECT_EQ(t.track[3], 0.f);
}

TEST(RenderTargets, RangeOnlyWhenFiniteAndPositive) {
  std::vector<TargetObject> objects(4, object(8, 8, 8, 8));
  objects[0].range_m = 500;
  objects[2].range_m = 0;
  objects[3].range_m = std::numeric_limits<float>::infinity();
  TargetParams p;
  p.max_objects = 4;
  const DetTargets t = render_targets(objects, {32, 32}, p);
  ASSERT_EQ(t.count, 4);
  EXPECT_NEAR(t.log_range[0], std::log(500.0), 1e-5);  // 6.2146
  EXPECT_EQ(t.range_mask, (std::vector<std::uint8_t>{1, 0, 0, 0}));
  EXPECT_EQ(t.log_range[1], 0.f);  // NaN range: the unmasked slot stays 0, not NaN
  EXPECT_EQ(t.log_range[3], 0.f);
}

TEST(RenderTargets, CentresOutsideTheCropAreSkipped) {
  // Centres x = 60 (== W, outside), x = -0.5, y = 44 (== H); the last box sticks out of the crop
  // but its centre (58, 2) is inside: cell (7, 0), index 7.
  const DetTargets t = render_targets(
      {object(56, 10, 8, 8), object(-4.5, 10, 8, 8), object(10, 40, 8, 8), object(52, -4, 12, 12)},
      {60, 44}, {});
  EXPECT_EQ(t.count, 1);
  EXPECT_EQ(t.index[0], 7);
  // 12 px = 1.5 cells: radius 0, so the kept object is the only non-zero cell.
  EXPECT_EQ(cv::countNonZero(t.heatmap), 1);
  EXPECT_EQ(t.heatmap.at<float>(0, 7), 1.0f);
}

TEST(RenderTargets, ObjectsPastMaxObjectsKeepTheirPeakButNoSlot) {
  TargetParams p;
  p.max_objects = 2;
  const DetTargets t =
      render_targets({object(0, 0, 8, 8), object(16, 0, 8, 8), object(32, 16, 8, 8)}, {48, 32}, p);
  EXPECT_EQ(t.count, 2);
  ASSERT_EQ(t.index.size(), 2u);
  EXPECT_EQ(t.index[0], 0);                    // centre (4, 4): cell (0, 0)
  EXPECT_EQ(t.index[1], 2);                    // centre (20, 4): cell (2, 0)
  EXPECT_EQ(t.heatmap.at<float>(2, 4), 1.0f);  // centre (36, 20): cell (4, 2), not a negative
  EXPECT_EQ(t.reg_mask, (std::vector<std::uint8_t>{1, 1}));
}

}  // namespace
}  // namespace airtrack::data
