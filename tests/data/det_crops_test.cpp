// Detector training crops (paper IV): batch composition 50 / 25 / 25, crop geometry at the
// frame borders and for frames smaller than the crop, zero padding.
#include "data/det_crops.hpp"

#include <algorithm>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

struct Counts {
  int random = 0, hard = 0, positive = 0;
};

Counts count(const std::vector<CropKind>& kinds) {
  Counts c;
  for (CropKind k : kinds) {
    c.random += k == CropKind::kRandom;
    c.hard += k == CropKind::kHardNegative;
    c.positive += k == CropKind::kPositive;
  }
  return c;
}

std::string config_message(const CropParams& p) {
  try {
    validate(p);
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kConfig);
    return e.what();
  }
  return {};
}

bool contains(const cv::Rect& r, cv::Point2d p) {
  return r.x <= p.x && p.x < r.x + r.width && r.y <= p.y && p.y < r.y + r.height;
}

TEST(CropKind, Names) {
  EXPECT_STREQ(crop_kind_name(CropKind::kRandom), "random");
  EXPECT_STREQ(crop_kind_name(CropKind::kHardNegative), "hard_negative");
  EXPECT_STREQ(crop_kind_name(CropKind::kPositive), "positive");
}

TEST(CropParams, ValidateNamesTheField) {
  EXPECT_EQ(config_message({}), "");
  CropParams p;
  p.random = 0.6;  // sum 1.1
  EXPECT_NE(config_message(p).find("crops.random + crops.hard_negative + crops.positive"),
            std::string::npos);
  p = {};
  p.positive = -0.25, p.random = 1.0;  // sums to 1 but a share is negative
  EXPECT_NE(config_message(p).find("crops.positive"), std::string::npos);
  p = {};
  p.jitter = 0.6;
  EXPECT_NE(config_message(p).find("crops.jitter"), std::string::npos);
  p = {};
  p.random = 0.5 + 5e-7;  // within the 1e-6 tolerance
  EXPECT_EQ(config_message(p), "");
  p = {};
  p.scale_min = 2, p.scale_max = 1.5;
  EXPECT_NE(config_message(p).find("crops.scale_min"), std::string::npos);
  p = {};
  p.positive_size_power = -0.5;
  EXPECT_EQ(config_message(p), "crops.positive_size_power: expected a value in [0, 8], got -0.5");
}

TEST(PickWeighted, EachItemByItsWeightAndAZeroWeightNever) {
  // Weights 1, 0, 3, 4 (sums 1, 1, 4, 8): shares 1/8, 0, 3/8, 1/2.
  const std::vector<double> cumulative = {1, 1, 4, 8};
  std::mt19937_64 rng(7);
  int counts[4] = {};
  constexpr int kDraws = 80000;
  for (int i = 0; i < kDraws; ++i) ++counts[pick_weighted(cumulative, rng)];
  EXPECT_EQ(counts[1], 0);
  // Binomial standard deviations at 80000 draws: 94, 137, 141; 5 of them allowed.
  EXPECT_NEAR(counts[0], 10000, 470);
  EXPECT_NEAR(counts[2], 30000, 685);
  EXPECT_NEAR(counts[3], 40000, 705);
  // One item takes every draw; a fixed seed gives a fixed sequence.
  EXPECT_EQ(pick_weighted({2.5}, rng), 0u);
  std::mt19937_64 a(3), b(3);
  for (int i = 0; i < 20; ++i)
    EXPECT_EQ(pick_weighted(cumulative, a), pick_weighted(cumulative, b));
}

TEST(DrawScale, OffDrawsNothingOnLogUniformWithItsProbability) {
  std::mt19937_64 rng(3), same(3);
  CropParams p;  // probability 0
  EXPECT_EQ(draw_scale(p, CropKind::kRandom, rng), 1.0);
  p.scale_probability = 1;  // bounds 1, 1
  EXPECT_EQ(draw_scale(p, CropKind::kRandom, rng), 1.0);
  EXPECT_EQ(rng(), same());  // neither consumed the stream
  p.scale_min = 0.5, p.scale_max = 2;
  int below = 0, unscaled = 0;
  for (int i = 0; i < 2000; ++i) {
    const double s = draw_scale(p, CropKind::kRandom, rng);
    ASSERT_GE(s, 0.5);
    ASSERT_LE(s, 2.0);
    below += s < 1;
  }
  // Log-uniform on [1/2, 2]: the median is 1.
  EXPECT_NEAR(below / 2000.0, 0.5, 0.05);
  p.scale_probability = 0.25;
  for (int i = 0; i < 2000; ++i) unscaled += draw_scale(p, CropKind::kRandom, rng) == 1.0;
  EXPECT_NEAR(unscaled / 2000.0, 0.75, 0.05);
}

TEST(DrawScale, PositiveOnlyScalesPositiveCropsAndDrawsNothingForTheOthers) {
  std::mt19937_64 rng(5), same(5);
  CropParams p;
  p.scale_probability = 1, p.scale_min = 1.5, p.scale_max = 1.5, p.scale_crops = "positive";
  EXPECT_EQ(draw_scale(p, CropKind::kRandom, rng), 1.0);
  EXPECT_EQ(draw_scale(p, CropKind::kHardNegative, rng), 1.0);
  EXPECT_EQ(rng(), same());  // neither consumed the stream
  EXPECT_EQ(draw_scale(p, CropKind::kPositive, rng), 1.5);
  p.scale_crops = "all";
  EXPECT_EQ(draw_scale(p, CropKind::kRandom, rng), 1.5);
}

TEST(CropWindow, MapsPointsAndBoxesBetweenFrameAndCrop) {
  const CropWindow w{{10, 20, 64, 64}, 2};
  EXPECT_EQ(w.scaled({100, 51}), cv::Size(200, 102));
  EXPECT_EQ(w.to_crop(cv::Point2d(15, 30)), cv::Point2d(20, 40));
  const Box b = w.to_crop(Box{15, 30, 4, 2.5});
  EXPECT_DOUBLE_EQ(b.x, 20);
  EXPECT_DOUBLE_EQ(b.y, 40);
  EXPECT_DOUBLE_EQ(b.w, 8);
  EXPECT_DOUBLE_EQ(b.h, 5);
  const Box f = w.to_frame(b);
  EXPECT_DOUBLE_EQ(f.x, 15);
  EXPECT_DOUBLE_EQ(f.y, 30);
  EXPECT_DOUBLE_EQ(f.w, 4);
  EXPECT_DOUBLE_EQ(f.h, 2.5);
  // Crop index 0 has its centre at continuous 0.5, frame continuous (0.5 + 10) / 2 = 5.25,
  // frame index 4.75; at scale 1 the map is the plain translation.
  const cv::Matx33d m = w.crop_to_frame();
  EXPECT_DOUBLE_EQ(m(0, 0), 0.5);
  EXPECT_DOUBLE_EQ(m(0, 2), 4.75);
  EXPECT_DOUBLE_EQ(m(1, 2), 9.75);
  EXPECT_EQ(CropWindow({{7, -3, 8, 8}, 1}).crop_to_frame(),
            cv::Matx33d(1, 0, 7, 0, 1, -3, 0, 0, 1));
}

TEST(ExtractCrop, ScaledWindowSamplesTheResizedFrame) {
  // A ramp img(y, x) = x + 100 y: bilinear sampling reproduces it exactly inside the image.
  cv::Mat img(40, 40, CV_32FC1);
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 40; ++x) img.at<float>(y, x) = float(x + 100 * y);
  const cv::Mat zoom = extract_crop(img, CropWindow{{10, 20, 8, 8}, 2});
  ASSERT_EQ(zoom.size(), cv::Size(8, 8));
  // Crop (row 0, col 0) -> frame index (4.75, 9.75); crop col 3 -> frame x (3.5 + 10) / 2 - 0.5.
  EXPECT_NEAR(zoom.at<float>(0, 0), 4.75 + 975, 1e-3);
  EXPECT_NEAR(zoom.at<float>(2, 3), 6.25 + 100 * 10.75, 1e-3);
  // Zoomed out, outside the image: zeros.
  const cv::Mat out = extract_crop(img, CropWindow{{18, 0, 8, 4}, 0.5});
  EXPECT_NEAR(out.at<float>(0, 0), 36.5 + 50, 1e-3);
  EXPECT_EQ(out.at<float>(0, 7), 0);
  // Scale 1 is the plain crop.
  EXPECT_EQ(cv::norm(extract_crop(img, CropWindow{{-2, 3, 8, 8}, 1}),
                     extract_crop(img, cv::Rect(-2, 3, 8, 8)), cv::NORM_INF),
            0);
}

TEST(BatchComposition, PaperSharesAndFallbacks) {
  const CropParams p;
  // 8 * 0.25 = 2 positives, 2 hard negatives, 8 - 4 = 4 random, in that fixed order.
  const std::vector<CropKind> full = batch_composition(8, p, false, true);
  ASSERT_EQ(full.size(), 8u);
  EXPECT_TRUE(std::is_sorted(full.begin(), full.end()));  // random < hard < positive
  const Counts a = count(full);
  EXPECT_EQ(a.random, 4);
  EXPECT_EQ(a.hard, 2);
  EXPECT_EQ(a.positive, 2);
  EXPECT_EQ(full.front(), CropKind::kRandom);
  EXPECT_EQ(full[4], CropKind::kHardNegative);
  EXPECT_EQ(full.back(), CropKind::kPositive);
  // Empty bank: its 2 go to random -> 6 / 0 / 2.
  const Counts b = count(batch_composition(8, p, true, true));
  EXPECT_EQ(b.random, 6);
  EXPECT_EQ(b.hard, 0);
  EXPECT_EQ(b.positive, 2);
  // Neither -> 8 / 0 / 0; no positives with a bank -> 6 / 2 / 0.
  EXPECT_EQ(count(batch_composition(8, p, true, false)).random, 8);
  const Counts d = count(batch_composition(8, p, false, false));
  EXPECT_EQ(d.random, 6);
  EXPECT_EQ(d.hard, 2);
}

TEST(BatchComposition, RoundingNeverOverfillsAndSmallBatches) {
  // 6 * 0.25 = 1.5 rounds to 2 each: 2 / 2 / 2.
  const Counts a = count(batch_composition(6, {}, false, true));
  EXPECT_EQ(a.random, 2);
  EXPECT_EQ(a.hard, 2);
  EXPECT_EQ(a.positive, 2);
  // Batch 1 at 0 / 0.5 / 0.5: both round to 1; positives first, hard negatives get what is left.
  CropParams halves;
  halves.random = 0, halves.hard_negative = 0.5, halves.positive = 0.5;
  EXPECT_EQ(batch_composition(1, halves, false, true), std::vector<CropKind>{CropKind::kPositive});
  EXPECT_TRUE(batch_composition(0, {}, false, true).empty());
  EXPECT_THROW(batch_composition(-1, {}, false, true), Error);
}

TEST(RandomCrop, UniformInsideTheFrame) {
  std::mt19937_64 rng(7);
  int min_x = 1000, max_x = -1, min_y = 1000, max_y = -1;
  for (int i = 0; i < 500; ++i) {
    const cv::Rect r = random_crop({100, 80}, {32, 32}, rng);
    ASSERT_EQ(r.size(), cv::Size(32, 32));
    ASSERT_TRUE(r.x >= 0 && r.x <= 68 && r.y >= 0 && r.y <= 48) << r;
    min_x = std::min(min_x, r.x), max_x = std::max(max_x, r.x);
    min_y = std::min(min_y, r.y), max_y = std::max(max_y, r.y);
  }
  // 500 draws of 69 (49) origins reach both ends.
  EXPECT_LE(min_x, 3);
  EXPECT_GE(max_x, 65);
  EXPECT_LE(min_y, 3);
  EXPECT_GE(max_y, 45);
}

TEST(RandomCrop, FrameSmallerThanTheCropStartsAtZero) {
  std::mt19937_64 rng(1);
  for (int i = 0; i < 50; ++i) {
    const cv::Rect r = random_crop({20, 100}, {32, 32}, rng);
    EXPECT_EQ(r.x, 0);
    EXPECT_EQ(r.width, 32);
    EXPECT_TRUE(r.y >= 0 && r.y <= 68);
  }
  EXPECT_EQ(random_crop({10, 10}, {32, 32}, rng), cv::Rect(0, 0, 32, 32));
}

TEST(CropAround, NoJitterCentresThePoint) {
  std::mt19937_64 rng(1);
  // Origin floor(100.3 - 32) = 68, floor(75.8 - 32) = 43.
  EXPECT_EQ(crop_around({100.3, 75.8}, {200, 150}, {64, 64}, 0, rng), cv::Rect(68, 43, 64, 64));
}

TEST(CropAround, JitterSpreadsThePointWithinItsBand) {
  std::mt19937_64 rng(3);
  int lo = 1000, hi = -1;
  for (int i = 0; i < 400; ++i) {
    const cv::Rect r = crop_around({500.5, 500.5}, {1000, 1000}, {64, 64}, 0.25, rng);
    // Far from the borders the point sits at 32 +- 16 in the crop (+1 for the floor).
    const int at = int(500.5 - r.x);
    ASSERT_TRUE(at >= 16 && at <= 48) << at;
    lo = std::min(lo, at), hi = std::max(hi, at);
  }
  EXPECT_LE(lo, 18);
  EXPECT_GE(hi, 46);
}

TEST(CropAround, PointInsideAndRectInsideTheFrameNearEachCorner) {
  const cv::Size frame(200, 150), crop(64, 64);
  const cv::Rect inside(0, 0, 200, 150);
  std::mt19937_64 rng(5);
  for (const cv::Point2d p :
       {cv::Point2d(0.2, 0.7), cv::Point2d(199.9, 0.0), cv::Point2d(0.0, 149.99),
        cv::Point2d(199.5, 149.5), cv::Point2d(100, 75)}) {
    for (double jitter : {0.0, 0.25, 0.5}) {
      for (int i = 0; i < 100; ++i) {
        const cv::Rect r = crop_around(p, frame, crop, jitter, rng);
        ASSERT_EQ(r.size(), crop);
        ASSERT_EQ(r & inside, r) << p << " " << r;
        ASSERT_TRUE(contains(r, p)) << p << " " << r << " jitter " << jitter;
      }
    }
  }
}

TEST(CropAround, SmallFramesAndPointsOutsideTheFrame) {
  std::mt19937_64 rng(2);
  // Narrower than the crop: x starts at 0; y fits and is shifted inside.
  for (int i = 0; i < 50; ++i) {
    const cv::Rect r = crop_around({15, 90}, {20, 100}, {32, 32}, 0.5, rng);
    EXPECT_EQ(r.x, 0);
    EXPECT_TRUE(r.y >= 0 && r.y <= 68 && contains(r, {15, 90})) << r;
  }
  EXPECT_EQ(crop_around({5, 5}, {10, 10}, {32, 32}, 0.25, rng), cv::Rect(0, 0, 32, 32));
  // (-10, 300) is moved to the nearest frame pixel (0, 149.5): the crop holds that corner.
  const cv::Rect r = crop_around({-10, 300}, {200, 150}, {64, 64}, 0.25, rng);
  EXPECT_EQ(r.x, 0);
  EXPECT_EQ(r.y, 150 - 64);
}

TEST(ExtractCrop, ZeroPaddingOutsideTheImage) {
  // 3 x 4 image with values 1..12, row-major.
  cv::Mat img(3, 4, CV_8UC1);
  for (int i = 0; i < 12; ++i) img.at<std::uint8_t>(i / 4, i % 4) = std::uint8_t(i + 1);
  const cv::Mat top_left = extract_crop(img, {-1, -1, 3, 3});
  const cv::Mat expect_tl = (cv::Mat_<std::uint8_t>(3, 3) << 0, 0, 0, 0, 1, 2, 0, 5, 6);
  EXPECT_EQ(cv::norm(top_left, expect_tl, cv::NORM_INF), 0);
  const cv::Mat bottom_right = extract_crop(img, {2, 1, 4, 3});
  const cv::Mat expect_br = (cv::Mat_<std::uint8_t>(3, 4) << 7, 8, 0, 0, 11, 12, 0, 0, 0, 0, 0, 0);
  EXPECT_EQ(cv::norm(bottom_right, expect_br, cv::NORM_INF), 0);
  // Inside: a continuous copy, not a view.
  const cv::Mat mid = extract_crop(img, {1, 1, 2, 2});
  EXPECT_TRUE(mid.isContinuous());
  EXPECT_EQ(mid.at<std::uint8_t>(0, 0), 6);
  EXPECT_EQ(mid.at<std::uint8_t>(1, 1), 11);
  img.at<std::uint8_t>(1, 1) = 99;
  EXPECT_EQ(mid.at<std::uint8_t>(0, 0), 6);
}

TEST(ExtractCrop, AnyTypeAndFullyOutside) {
  const cv::Mat img(4, 4, CV_32FC3, cv::Scalar(1, 2, 3));
  const cv::Mat out = extract_crop(img, {10, 10, 5, 2});
  EXPECT_EQ(out.type(), CV_32FC3);
  EXPECT_EQ(out.size(), cv::Size(5, 2));
  EXPECT_EQ(cv::norm(out, cv::NORM_INF), 0);
  const cv::Mat half = extract_crop(img, {2, 0, 4, 1});
  EXPECT_EQ(half.at<cv::Vec3f>(0, 1), cv::Vec3f(1, 2, 3));
  EXPECT_EQ(half.at<cv::Vec3f>(0, 2), cv::Vec3f(0, 0, 0));
}

}  // namespace
}  // namespace airtrack::data
