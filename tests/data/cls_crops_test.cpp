// The secondary classifier's crops (paper III-D): the square window, where a pixel lands in the
// crop, zero padding at the border, the aligned crop of I_{t-1} through a homography,
// anti-aliasing of large windows, and registered augmentation.
#include "data/cls_crops.hpp"

#include <random>
#include <set>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

namespace airtrack::data {
namespace {

cv::Mat random_image(cv::Size size, std::uint64_t seed) {
  cv::Mat m(size, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

std::vector<uchar> pixels(const cv::Mat& m) {
  return std::vector<uchar>(m.begin<uchar>(), m.end<uchar>());
}

TEST(ClsWindow, SquareAroundTheBoxCentre) {
  const ClsCropParams p;  // context 3, min_window 24
  // Box 100, 200, 4x6: centre (102, 203), side max(24, 3 * 6 = 18) = 24.
  const cv::Rect2d w = cls_window({100, 200, 4, 6}, p);
  EXPECT_EQ(w, cv::Rect2d(90, 191, 24, 24));
  // A 20x10 box: side 3 * 20 = 60, still square (the aspect ratio is kept, not stretched).
  EXPECT_EQ(cls_window({0, 0, 20, 10}, p), cv::Rect2d(-20, -25, 60, 60));
}

TEST(CutWindow, ABrightPixelLandsWhereTheFormulaSays) {
  cv::Mat image = cv::Mat::zeros(100, 100, CV_8UC1);
  image.at<uchar>(50, 40) = 255;  // row 50, column 40
  // Scale 1: x = 30 + (u + 0.5) - 0.5 = 30 + u, so column 40 -> u = 10, row 50 -> v = 10.
  cv::Mat crop = cut_window(image, {30, 40, 16, 16}, 16);
  ASSERT_EQ(crop.type(), CV_8UC1);
  ASSERT_EQ(crop.size(), cv::Size(16, 16));
  EXPECT_EQ(crop.at<uchar>(10, 10), 255);
  EXPECT_EQ(cv::countNonZero(crop), 1);
  // Scale 2: x = 29.5 + 2 (u + 0.5) - 0.5 = 30 + 2u -> u = 5; y = 40 + 2v -> v = 5.
  crop = cut_window(image, {29.5, 39.5, 32, 32}, 16);
  EXPECT_EQ(crop.at<uchar>(5, 5), 255);
  EXPECT_EQ(cv::countNonZero(crop), 1);
  // Half a pixel off, x = 30.5 + u: column 40 is split between u = 9 (x = 39.5) and u = 10
  // (x = 40.5), half of it to each.
  crop = cut_window(image, {30.5, 40, 16, 16}, 16);
  EXPECT_NEAR(crop.at<uchar>(10, 9), 127.5, 1);
  EXPECT_NEAR(crop.at<uchar>(10, 10), 127.5, 1);
  EXPECT_EQ(cv::countNonZero(crop), 2);
}

TEST(CutWindow, NearTheCornerItPadsAndKeepsTheBoxCentred) {
  const cv::Mat image(100, 120, CV_8UC1, cv::Scalar(200));
  ClsCropParams p;
  p.size = 24;
  // Box 2, 3, 4x4: centre (4, 5), side 24 -> window (-8, -7, 24, 24) at scale 1.
  const cv::Rect2d w = cls_window({2, 3, 4, 4}, p);
  EXPECT_EQ(w, cv::Rect2d(-8, -7, 24, 24));
  const cv::Mat crop = cut_window(image, w, p.size);
  // Column u samples x = u - 8: zero padding for u < 8, the image from u = 8 (not shifted in).
  for (int v = 0; v < 24; ++v)
    for (int u = 0; u < 24; ++u)
      EXPECT_EQ(crop.at<uchar>(v, u), (u >= 8 && v >= 7) ? 200 : 0) << u << ", " << v;
  // The far corner: box centre (118, 98) -> window (106, 86, 24, 24); columns x = 106 + u < 120.
  const cv::Mat far = cut_window(image, cls_window({116, 96, 4, 4}, p), p.size);
  for (int v = 0; v < 24; ++v)
    for (int u = 0; u < 24; ++u)
      EXPECT_EQ(far.at<uchar>(v, u), (u < 14 && v < 14) ? 200 : 0) << u << ", " << v;
}

TEST(CutWindow, TranslationHomographyGivesTheAlignedCrop) {
  // `moved` is `image` shifted by (+7, -5): moved(x, y) = image(x - 7, y + 5). Its homography to
  // image's frame is the translation (-7, +5), and the crop through it equals the plain crop.
  const cv::Mat image = random_image({200, 160}, 1);
  cv::Mat moved;
  cv::warpAffine(image, moved, cv::Matx23d(1, 0, 7, 0, 1, -5), image.size());
  const cv::Matx33d moved_to_frame(1, 0, -7, 0, 1, 5, 0, 0, 1);
  for (const cv::Rect2d w : {cv::Rect2d(60.3, 70.8, 40, 40), cv::Rect2d(40, 50, 100, 100)}) {
    // (scale 40 / 32 = 1.25, bilinear; 100 / 32 = 3.1, prefiltered)
    const cv::Mat plain = cut_window(image, w, 32);
    const cv::Mat aligned = cut_window(moved, w, 32, moved_to_frame);
    EXPECT_EQ(cv::norm(plain, aligned, cv::NORM_INF), 0) << w;
  }
}

TEST(CutWindow, LargeWindowsArePrefiltered) {
  // One-pixel stripes 0 / 255. Window x = 0.5, scale 8: the samples fall at x = 8u + 4, all on
  // even (zero) columns, so plain bilinear sampling would alias the stripes to a black crop.
  // The Gaussian prefilter (sigma 3.5) gives their mean, 127.5, instead.
  cv::Mat stripes(600, 600, CV_8UC1);
  for (int x = 0; x < stripes.cols; ++x) stripes.col(x).setTo(x % 2 ? 255 : 0);
  const cv::Mat crop = cut_window(stripes, {0.5, 0.5, 512, 512}, 64);
  cv::Scalar mean, sd;
  cv::meanStdDev(crop, mean, sd);
  EXPECT_NEAR(mean[0], 127.5, 2);
  EXPECT_LT(sd[0], 2);
  // A window entirely outside the image is all zeros.
  EXPECT_EQ(cv::countNonZero(cut_window(stripes, {2000, 2000, 512, 512}, 64)), 0);
}

TEST(JitterWindow, ShiftsWithinTheFractionAndKeepsTheSize) {
  std::mt19937_64 rng(3);
  const cv::Rect2d w(10, 20, 40, 40);
  EXPECT_EQ(jitter_window(w, 0, rng), w);
  for (int i = 0; i < 200; ++i) {
    const cv::Rect2d j = jitter_window(w, 0.1, rng);
    EXPECT_EQ(j.size(), w.size());
    EXPECT_LE(std::abs(j.x - w.x), 4.0);
    EXPECT_LE(std::abs(j.y - w.y), 4.0);
  }
}

ClsAugmentParams only_flips() {
  ClsAugmentParams p;
  p.shift = p.brightness = p.contrast = p.noise = 0;
  return p;
}

TEST(AugmentChannels, FlipsAKnownPatternTheSameWayOnEveryChannel) {
  // [[1, 2], [3, 4]] and its three flips: horizontal [[2, 1], [4, 3]], vertical [[3, 4],
  // [1, 2]], both [[4, 3], [2, 1]].
  const cv::Mat pattern = (cv::Mat_<uchar>(2, 2) << 1, 2, 3, 4);
  const std::set<std::vector<uchar>> flips = {
      {1, 2, 3, 4}, {2, 1, 4, 3}, {3, 4, 1, 2}, {4, 3, 2, 1}};
  std::set<std::vector<uchar>> seen;
  std::mt19937_64 rng(0);
  for (int i = 0; i < 64; ++i) {
    // Both channels share the pattern's pixels: the inputs must not be written.
    std::vector<cv::Mat> ch = {pattern, pattern};
    augment_channels(ch, only_flips(), rng);
    ASSERT_EQ(ch[0].type(), CV_8UC1);
    EXPECT_EQ(pixels(ch[0]), pixels(ch[1]));
    EXPECT_EQ(flips.count(pixels(ch[0])), 1u);
    seen.insert(pixels(ch[0]));
  }
  EXPECT_EQ(seen, flips);  // all four occur
  EXPECT_EQ(pixels(pattern), (std::vector<uchar>{1, 2, 3, 4}));
  // flip = false and nothing else: the identity.
  ClsAugmentParams none = only_flips();
  none.flip = false;
  std::vector<cv::Mat> ch = {pattern};
  augment_channels(ch, none, rng);
  EXPECT_EQ(pixels(ch[0]), pixels(pattern));
}

TEST(AugmentChannels, GainAndOffsetAreSharedAndSaturate) {
  // A 0..255 ramp; gain in [0.5, 1.5], offset in +-0.5 * 255. Without noise both channels are
  // identical, the output is a non-decreasing function of the input (saturation, no wrap
  // around), and over many draws it clips at both 0 and 255.
  cv::Mat ramp(16, 16, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<uchar>(i / 16, i % 16) = uchar(i);
  ClsAugmentParams p = only_flips();
  p.flip = false;
  p.brightness = 0.5;
  p.contrast = 0.5;
  std::mt19937_64 rng(7);
  bool clipped_low = false, clipped_high = false;
  for (int i = 0; i < 50; ++i) {
    std::vector<cv::Mat> ch = {ramp.clone(), ramp.clone()};
    augment_channels(ch, p, rng);
    ASSERT_EQ(pixels(ch[0]), pixels(ch[1]));
    const std::vector<uchar> out = pixels(ch[0]);
    for (int k = 1; k < 256; ++k) ASSERT_LE(out[k - 1], out[k]) << "draw " << i << " at " << k;
    clipped_low |= out[0] == 0 && out[1] == 0;
    clipped_high |= out[254] == 255 && out[255] == 255;
  }
  EXPECT_TRUE(clipped_low);
  EXPECT_TRUE(clipped_high);
}

TEST(AugmentChannels, NoiseIsIndependentPerChannelAndSeeded) {
  const cv::Mat grey(32, 32, CV_8UC1, cv::Scalar(128));
  ClsAugmentParams p = only_flips();
  p.noise = 3;
  std::mt19937_64 a(11), b(11);
  std::vector<cv::Mat> ca = {grey, grey}, cb = {grey, grey};
  augment_channels(ca, p, a);
  augment_channels(cb, p, b);
  // Same seed, same result.
  EXPECT_EQ(cv::norm(ca[0], cb[0], cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(ca[1], cb[1], cv::NORM_INF), 0);
  // Independent noise: the channels differ; each has sigma ~3 around 128.
  EXPECT_GT(cv::norm(ca[0], ca[1], cv::NORM_INF), 0);
  for (const cv::Mat& c : ca) {
    cv::Scalar mean, sd;
    cv::meanStdDev(c, mean, sd);
    EXPECT_NEAR(mean[0], 128, 0.5);
    EXPECT_NEAR(sd[0], 3, 0.5);
  }
}

}  // namespace
}  // namespace airtrack::data
