// Alignment training pairs (paper III-A): per-cell target flows of known affines, LK targets,
// rejection of pairs without a fit.
#include "data/align_samples.hpp"

#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

namespace airtrack::data {
namespace {

/// Blurred noise: texture everywhere, as LK and the validity mask need.
cv::Mat textured(int width, int height, int seed = 1) {
  cv::Mat img(height, width, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(img, img, cv::Size(0, 0), 2.0);
  cv::normalize(img, img, 0, 255, cv::NORM_MINMAX);
  return img;
}

void expect_flow(const cv::Mat& flow, int row, int col, double dx, double dy) {
  const cv::Vec2f f = flow.at<cv::Vec2f>(row, col);
  EXPECT_NEAR(f[0], dx, 1e-4) << "cell " << row << "," << col;
  EXPECT_NEAR(f[1], dy, 1e-4) << "cell " << row << "," << col;
}

TEST(AlignmentCrop, CentreBottomFractions) {
  EXPECT_EQ(alignment_crop(2448, 2048), cv::Rect(200, 768, 2048, 1280));
  // 640 * 2048/2448 = 535.4 -> 512 (multiple of 32); 512 * 1280/2048 = 320.
  EXPECT_EQ(alignment_crop(640, 512), cv::Rect(64, 192, 512, 320));
}

TEST(AffineCellFlow, TranslationIsTheSameEverywhere) {
  AffineParams p;
  p.tx_px = 3, p.ty_px = -2;
  const cv::Mat flow = affine_cell_flow(make_affine(p, {32, 32}), 2, 3);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) expect_flow(flow, i, j, 3, -2);
}

TEST(AffineCellFlow, ScaleAndRotationAtHandPickedCells) {
  // Cell centres of a 64x64 patch: (15.5, 15.5), (47.5, 15.5), ...; affine about (32, 32).
  AffineParams s;
  s.scale = 1.1, s.tx_px = 1;
  // flow = 0.1 (p - c) + t: cell (0,0): 0.1 * (-16.5, -16.5) + (1, 0) = (-0.65, -1.65).
  const cv::Mat fs = affine_cell_flow(make_affine(s, {32, 32}), 2, 2);
  expect_flow(fs, 0, 0, -0.65, -1.65);
  expect_flow(fs, 1, 1, 2.55, 1.55);
  expect_flow(fs, 0, 1, 2.55, -1.65);  // p = (47.5, 15.5)
  // 90 degrees: (x, y) - c = (-16.5, -16.5) -> (16.5, -16.5); p' = (48.5, 15.5): flow (33, 0).
  AffineParams r;
  r.rotation_deg = 90;
  const cv::Mat fr = affine_cell_flow(make_affine(r, {32, 32}), 2, 2);
  expect_flow(fr, 0, 0, 33, 0);
  // Cell (1,1): (47.5, 47.5) - c = (15.5, 15.5) -> (-15.5, 15.5); p' = (16.5, 47.5): (-31, 0).
  expect_flow(fr, 1, 1, -31, 0);
  // Shear k = 0.5: x' = x + 0.5 (y - cy): cell (1, 0) p = (15.5, 47.5) -> dx = 0.5 * 15.5.
  AffineParams k;
  k.shear = 0.5;
  expect_flow(affine_cell_flow(make_affine(k, {32, 32}), 2, 2), 1, 0, 7.75, 0);
}

TEST(CornerError, TranslationAndRegion) {
  const cv::Matx23d id(1, 0, 0, 0, 1, 0);
  const cv::Matx33d t(1, 0, 3, 0, 1, 4, 0, 0, 1);
  EXPECT_NEAR(corner_error(id, t, {100, 50}), 5.0, 1e-12);
  // A scale about the full-frame origin seen from a region at (10, 20): x -> 2 x + (10, 20).
  const cv::Matx33d s(2, 0, 0, 0, 2, 0, 0, 0, 1);
  const cv::Matx33d r = homography_in_region(s, {10, 20});
  EXPECT_NEAR(r(0, 2), 10, 1e-12);
  EXPECT_NEAR(r(1, 2), 20, 1e-12);
  EXPECT_NEAR(r(0, 0), 2, 1e-12);
}

TEST(FitAffine, RecoversAffineFromCellFlowDespiteOutliers) {
  AffineParams p;
  p.tx_px = 2.5, p.ty_px = -1.25, p.rotation_deg = 0.8, p.scale = 1.02;
  const cv::Matx23d a = make_affine(p, {80, 48});
  cv::Mat flow = affine_cell_flow(a, 3, 5);
  flow.at<cv::Vec2f>(1, 2) = cv::Vec2f(40, -40);  // an outlier cell
  cv::Mat w(3, 5, CV_32FC1, cv::Scalar(1));
  w.at<float>(0, 0) = 0.1f;  // dropped by the threshold
  int used = 0;
  const auto fit = fit_affine_to_cell_flow(flow, w, 0.5, 0.5, 6, &used);
  ASSERT_TRUE(fit.has_value());
  EXPECT_EQ(used, 13);  // 15 cells - 1 below threshold - 1 outlier
  EXPECT_LT(corner_error(*fit, to_homography(a), {160, 96}), 1e-3);
  cv::Mat none(3, 5, CV_32FC1, cv::Scalar(0));
  EXPECT_FALSE(fit_affine_to_cell_flow(flow, none, 0.5, 0.5, 6).has_value());
}

TEST(AlignSampler, SyntheticPairHasExactTargetAndWarpedImage) {
  AlignSampleParams params;
  params.patch_width = 128, params.patch_height = 96;
  AlignSampler sampler(params);
  const cv::Mat frame = textured(320, 256);
  std::mt19937_64 rng(3);
  AffineParams p;
  p.tx_px = 4, p.ty_px = -3;
  const AlignSample s = sampler.synthetic(frame, rng, p);
  ASSERT_EQ(s.prev.size(), cv::Size(128, 96));
  ASSERT_EQ(s.flow.size(), cv::Size(4, 3));
  expect_flow(s.flow, 2, 3, 4, -3);
  // cur(x + t) == prev(x) for a pure integer translation, inside the patch.
  EXPECT_EQ(s.cur.at<uchar>(50 - 3, 60 + 4), s.prev.at<uchar>(50, 60));
  EXPECT_EQ(s.prev.at<uchar>(10, 20), frame.at<uchar>(s.origin.y + 10, s.origin.x + 20));
  // Every cell centre maps inside; the texture is everywhere: all valid.
  EXPECT_EQ(cv::countNonZero(s.valid), 12);
  EXPECT_EQ(sampler.synthetic_count(), 1);
  // A large shift moves the right column's centres out of the patch: those cells are invalid.
  p.tx_px = 40;
  const AlignSample far = sampler.synthetic(frame, rng, p);
  EXPECT_EQ(far.valid.at<float>(0, 3), 0.f);  // 111.5 + 40 > 127
  EXPECT_EQ(far.valid.at<float>(0, 2), 1.f);  // 79.5 + 40 = 119.5
}

TEST(AlignSampler, LkTargetRecoversKnownWarpWithinATenthOfAPixel) {
  const cv::Mat prev = textured(320, 256, 5);
  AffineParams p;
  p.tx_px = 2.3, p.ty_px = -1.7, p.rotation_deg = 0.3, p.scale = 1.004;
  const cv::Matx23d a = make_affine(p, {160, 128});  // full-frame pixels, t-1 -> t
  cv::Mat cur;
  cv::warpAffine(prev, cur, a, prev.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  AlignSampler sampler(AlignSampleParams{});
  std::mt19937_64 rng(1);
  const std::optional<AlignSample> s = sampler.real(prev, cur, rng);
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->kind, AlignSample::Kind::kReal);
  const cv::Matx33d truth = homography_in_region(to_homography(a), s->origin);
  EXPECT_LT(corner_error(s->affine, truth, s->prev.size()), 0.1);
  EXPECT_EQ(sampler.real_count(), 1);
  EXPECT_EQ(sampler.rejected(), 0);
}

TEST(AlignSampler, BlankPairIsRejectedAndCountedNeverIdentity) {
  const cv::Mat blank(256, 320, CV_8UC1, cv::Scalar(128));
  AlignSampler sampler(AlignSampleParams{});
  std::mt19937_64 rng(1);
  EXPECT_FALSE(sampler.real(blank, blank, rng).has_value());
  EXPECT_FALSE(sampler.real(blank, blank, rng).has_value());
  EXPECT_EQ(sampler.rejected(), 2);
  EXPECT_EQ(sampler.real_count(), 0);
  EXPECT_FALSE(lk_affine(blank, blank, LkParams{}).has_value());
}

/// A hazy frame: faint ground texture (20 grey levels) and a dozen hot pixels that stay put.
/// The hot pixels are its strongest corners, so `quality` keeps too few of the texture's and the
/// raw frames give nothing; their 3 x 3 medians give the texture's shift.
TEST(LkAffine, HotPixelsOfAHazyFrameAreMedianedAway) {
  cv::Mat prev;
  textured(320, 256, 7).convertTo(prev, CV_8UC1, 20.0 / 255.0, 170.0);
  const cv::Matx23d shift(1, 0, 2.6, 0, 1, -1.4);
  cv::Mat cur;
  cv::warpAffine(prev, cur, shift, prev.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  LkParams raw;
  raw.median_retry = false;
  EXPECT_TRUE(lk_affine(prev, cur, raw).has_value());  // without the hot pixels
  cv::RNG rng(3);
  for (int k = 0; k < 12; ++k) {
    const int x = rng.uniform(20, 300), y = rng.uniform(20, 236);
    prev.at<uchar>(y, x) = cur.at<uchar>(y, x) = 255;
  }
  EXPECT_FALSE(lk_affine(prev, cur, raw).has_value());
  int inliers = 0;
  const std::optional<cv::Matx23d> a = lk_affine(prev, cur, LkParams{}, &inliers);
  ASSERT_TRUE(a.has_value());
  EXPECT_GE(inliers, 30);
  EXPECT_LT(corner_error(*a, to_homography(shift), prev.size()), 0.2);
}

TEST(AlignSampler, RejectsPatchNotAMultipleOfTheCell) {
  AlignSampleParams params;
  params.patch_width = 100;
  EXPECT_THROW(AlignSampler{params}, std::exception);
}

}  // namespace
}  // namespace airtrack::data
