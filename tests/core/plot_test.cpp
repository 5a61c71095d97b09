// Line charts (core/plot.hpp): where a point and a reference line land in the image, computed by
// hand from the chart's fixed margins (left 80, right 20, top 40, bottom 60 px).
#include "core/plot.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

namespace airtrack::plot {
namespace {

bool near_color(const cv::Vec3b& px, const cv::Scalar& c, int tol = 40) {
  for (int i = 0; i < 3; ++i)
    if (std::abs(int(px[i]) - int(c[i])) > tol) return false;
  return true;
}

TEST(Plot, PointsAndReferenceLinesLandWhereTheAxesSay) {
  Chart c;
  c.x_min = 0, c.x_max = 10, c.y_min = 0, c.y_max = 10;
  Series s;
  s.color = {255, 0, 0};
  s.line = false;
  s.points = {{5, 5}};
  c.series = {s};
  c.references = {{2.5, "", {0, 0, 255}}};
  const cv::Mat img = render(c);
  ASSERT_EQ(img.cols, 800);
  ASSERT_EQ(img.rows, 500);
  // x = 80 + 5/10 * 700 = 430; y = 40 + (10 - 5)/10 * 400 = 240.
  EXPECT_TRUE(near_color(img.at<cv::Vec3b>(240, 430), s.color));
  // The reference at y = 40 + 7.5/10 * 400 = 340, dashed from the left edge of the plot.
  EXPECT_TRUE(near_color(img.at<cv::Vec3b>(340, 83), {0, 0, 255}));
  // Nothing of either colour far from them.
  EXPECT_FALSE(near_color(img.at<cv::Vec3b>(150, 600), s.color));
}

TEST(Plot, LogAxisAndNonFiniteValues) {
  Chart c;
  c.log_y = true;
  c.x_min = 0, c.x_max = 2;
  Series s;
  s.color = {0, 160, 0};
  s.line = false;
  // 1e-2 and 1e0 span the decades [-2, 0]; NaN and a non-positive value are skipped.
  s.points = {{0, 0.01}, {1, std::nan("")}, {1.5, -3}, {2, 1.0}};
  c.series = {s};
  const cv::Mat img = render(c);
  // (1, 0.1) would be x = 80 + 350 = 430, y = 40 + 200 = 240: no point drawn there.
  EXPECT_FALSE(near_color(img.at<cv::Vec3b>(240, 430), s.color));
  // (2, 1.0): x = 780 is the frame's edge, so its dot (radius 4) is clipped to the plot: (41, 778)
  // is inside it.
  EXPECT_TRUE(near_color(img.at<cv::Vec3b>(41, 778), s.color));
  const std::string png = render_png(c);
  const cv::Mat back = cv::imdecode(std::vector<uchar>(png.begin(), png.end()), cv::IMREAD_COLOR);
  EXPECT_EQ(back.size(), img.size());
}

}  // namespace
}  // namespace airtrack::plot
