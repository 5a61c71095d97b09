// The Aligner (paper III-A at inference): FlowNet path, LK fallback, identity fallback.
#include "pipeline/aligner.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"

namespace airtrack::pipeline {
namespace {

cv::Mat textured(int width, int height) {
  cv::Mat img(height, width, CV_8UC1);
  cv::RNG rng(7);
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(img, img, cv::Size(0, 0), 2.0);
  cv::normalize(img, img, 0, 255, cv::NORM_MINMAX);
  return img;
}

/// prev and prev shifted by (dx, dy): cur(x + d) = prev(x).
std::pair<cv::Mat, cv::Mat> shifted_pair(double dx, double dy) {
  const cv::Mat prev = textured(320, 256);
  cv::Mat cur;
  cv::warpAffine(prev, cur, cv::Matx23d(1, 0, dx, 0, 1, dy), prev.size(), cv::INTER_LINEAR,
                 cv::BORDER_REFLECT);
  return {prev, cur};
}

models::FlowNet tiny_net() {
  models::FlowNetOptions o;
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {4, 8, 8, 8};
  o.trunk.stem_channels = 4;
  o.head_channels = 8;
  o.flow_scale = 1;
  torch::manual_seed(0);
  return models::FlowNet(o);
}

/// Every pass at full size (the default runs the first at half size).
AlignerParams full_size() {
  AlignerParams p;
  p.first_pass_scale = 1.0;
  return p;
}

/// Makes the heads constant: flow (dx, dy) px and confidence logit `c` in every cell.
void set_heads(models::FlowNet& net, double dx, double dy, double c) {
  torch::NoGradGuard g;
  auto flow = net->flow_head->ptr(2)->as<torch::nn::Conv2d>();
  auto conf = net->confidence_head->ptr(2)->as<torch::nn::Conv2d>();
  flow->weight.zero_();
  flow->bias.copy_(torch::tensor({dx, dy}));
  conf->weight.zero_();
  conf->bias.fill_(c);
}

TEST(Aligner, FlowNetPathRecoversTranslationAndWarpsOntoCur) {
  const auto [prev, cur] = shifted_pair(5, -3);
  models::FlowNet net = tiny_net();
  set_heads(net, 5, -3, 10);  // every cell confident, flow (5, -3)
  AlignerParams one_pass = full_size();
  one_pass.passes = 1;
  const Aligner aligner(one_pass, net);
  const AlignResult r = aligner.align(prev, cur);
  EXPECT_EQ(r.method, AlignMethod::kFlowNet);
  EXPECT_STREQ(method_name(r.method), "flownet");
  EXPECT_EQ(r.support, 8 * 5);  // the 256x160 crop of a 320x256 frame: 8 x 5 cells
  EXPECT_NEAR(r.affine(0, 2), 5, 1e-4);
  EXPECT_NEAR(r.affine(1, 2), -3, 1e-4);
  EXPECT_NEAR(r.affine(0, 0), 1, 1e-6);
  // The warped previous frame equals the current frame away from the borders.
  const cv::Rect inner(20, 20, 280, 216);
  EXPECT_LE(cv::norm(r.warped_prev(inner), cur(inner), cv::NORM_INF), 1.0);
}

TEST(Aligner, LaterPassesAddTheResidualOfTheWarpedFrame) {
  // A net that always answers (5, -3): the second pass sees I_{t-1} warped by (5, -3) and
  // answers (5, -3) again, which the Aligner composes: A = A_r A = translation (10, -6); three
  // passes (15, -9).
  const auto [prev, cur] = shifted_pair(5, -3);
  for (const int passes : {2, 3}) {
    models::FlowNet net = tiny_net();
    set_heads(net, 5, -3, 10);
    AlignerParams p = full_size();
    p.passes = passes;
    const AlignResult r = Aligner(p, net).estimate(prev, cur);
    EXPECT_EQ(r.method, AlignMethod::kFlowNet);
    EXPECT_NEAR(r.affine(0, 2), 5.0 * passes, 1e-4) << passes;
    EXPECT_NEAR(r.affine(1, 2), -3.0 * passes, 1e-4) << passes;
    EXPECT_NEAR(r.affine(0, 0), 1, 1e-6);
    EXPECT_NEAR(r.affine(0, 1), 0, 1e-6);
  }
}

TEST(Aligner, ACoarseFirstPassIsBroughtBackToCropPixels) {
  // first_pass_scale 0.5 on the 256x160 crop of a 320x256 frame: the first pass sees 128x96
  // (each side to the nearest multiple of 32: 80 -> 96), so a coarse translation (5, -3) is
  // (5 / 0.5, -3 / 0.6) = (10, -5) crop pixels; the full-size second pass adds its (5, -3).
  const auto [prev, cur] = shifted_pair(5, -3);
  for (const int passes : {1, 2}) {
    models::FlowNet net = tiny_net();
    set_heads(net, 5, -3, 10);
    AlignerParams p;
    p.passes = passes;
    p.first_pass_scale = 0.5;
    const AlignResult r = Aligner(p, net).estimate(prev, cur);
    EXPECT_EQ(r.method, AlignMethod::kFlowNet);
    EXPECT_NEAR(r.affine(0, 2), passes == 1 ? 10 : 15, 1e-4) << passes;
    EXPECT_NEAR(r.affine(1, 2), passes == 1 ? -5 : -8, 1e-4) << passes;
    EXPECT_NEAR(r.affine(0, 0), 1, 1e-6);
    EXPECT_NEAR(r.affine(1, 1), 1, 1e-6);
    EXPECT_EQ(r.support, passes == 1 ? 4 * 3 : 8 * 5);  // the cells of the pass that answered
  }
  // Warping features in later passes needs full-size ones.
  AlignerParams p;
  p.refine = "features";
  EXPECT_THROW(Aligner(p, tiny_net()), Error);
}

TEST(Aligner, FrameFeaturesAreComputedOncePerFrameAndGiveTheSameFlow) {
  // A correlation net (its matching features depend on one frame alone), every cell confident,
  // over a sequence of 4 frames drifting by (1.5, -1) px a frame: one Aligner run along the
  // sequence keeps frame t's features for pair t+1; a fresh Aligner per pair computes all.
  models::FlowNetOptions o;
  o.matching = "correlation";
  o.input_norm = "local";
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {4, 8, 8, 8};
  o.trunk.stem_channels = 4;
  o.feature_channels = 8;
  o.max_displacement = 2;
  o.head_channels = 8;
  torch::manual_seed(0);
  models::FlowNet net(o);
  ASSERT_TRUE(net->has_frame_features());
  {
    torch::NoGradGuard g;
    auto conf = net->confidence_head->ptr(2)->as<torch::nn::Conv2d>();
    conf->weight.zero_();
    conf->bias.fill_(10.0);
  }
  std::vector<cv::Mat> frames = {textured(320, 256)};
  for (int k = 1; k < 4; ++k) {
    cv::Mat next;
    cv::warpAffine(frames.back(), next, cv::Matx23d(1, 0, 1.5, 0, 1, -1), frames.back().size(),
                   cv::INTER_LINEAR, cv::BORDER_REFLECT);
    frames.push_back(next);
  }
  const Aligner along(full_size(), net);  // 2 passes
  for (int k = 1; k < 4; ++k) {
    const AlignResult r = along.estimate(frames[k - 1], frames[k]);
    const Aligner fresh(full_size(), net);
    const AlignResult ref = fresh.estimate(frames[k - 1], frames[k]);
    ASSERT_EQ(r.method, AlignMethod::kFlowNet);
    EXPECT_EQ(ref.method, AlignMethod::kFlowNet);
    EXPECT_EQ(r.support, ref.support);
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < 3; ++j) EXPECT_NEAR(r.affine(i, j), ref.affine(i, j), 1e-5) << k;
    EXPECT_EQ(fresh.feature_passes(), 3);  // I_{t-1}, I_t and the warped I_{t-1}
    EXPECT_EQ(fresh.feature_reuses(), 0);
  }
  // Three per pair without the reuse (four with a two-frame forward per pass), one less per
  // pair after the first with it.
  EXPECT_EQ(along.feature_passes(), 3 + 2 + 2);
  EXPECT_EQ(along.feature_reuses(), 2);
  // A pair whose I_{t-1} is not the last I_t computes its features: the same answer as at first.
  const AlignResult again = along.estimate(frames[0], frames[1]);
  EXPECT_EQ(along.feature_passes(), 7 + 3);
  EXPECT_EQ(along.feature_reuses(), 2);
  const AlignResult first = Aligner(full_size(), net).estimate(frames[0], frames[1]);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(again.affine(i, j), first.affine(i, j), 1e-5);
  // refine "features": later passes warp I_{t-1}'s features instead of computing the warped
  // frame's, so a sequence costs one trunk pass per frame after the first (its accuracy on a
  // trained FlowNet: `eval align --refine`, docs/bench/align.md). The second pass still moves
  // the estimate away from the first's.
  AlignerParams by_features = full_size(), one_pass = full_size();
  by_features.refine = "features";
  one_pass.passes = 1;
  const Aligner quick(by_features, net);
  for (int k = 1; k < 4; ++k) {
    const AlignResult r = quick.estimate(frames[k - 1], frames[k]);
    const AlignResult first_pass = Aligner(one_pass, net).estimate(frames[k - 1], frames[k]);
    ASSERT_EQ(r.method, AlignMethod::kFlowNet);
    EXPECT_GT(std::abs(r.affine(0, 2) - first_pass.affine(0, 2)) +
                  std::abs(r.affine(1, 2) - first_pass.affine(1, 2)),
              1e-3)
        << k;
  }
  EXPECT_EQ(quick.feature_passes(), 2 + 1 + 1);
  EXPECT_EQ(quick.feature_reuses(), 2);
  // A coarse first pass: I_t's coarse features are kept for the next pair, its full-size ones
  // are computed for the second pass (4 trunk passes for the first pair, 3 for each later one),
  // with the same answer as a fresh Aligner per pair.
  const AlignerParams coarse;  // the default: the first pass at half size
  EXPECT_EQ(coarse.first_pass_scale, 0.5);
  const Aligner pyramid(coarse, net);
  for (int k = 1; k < 4; ++k) {
    const AlignResult r = pyramid.estimate(frames[k - 1], frames[k]);
    const AlignResult ref = Aligner(coarse, net).estimate(frames[k - 1], frames[k]);
    ASSERT_EQ(r.method, AlignMethod::kFlowNet);
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < 3; ++j) EXPECT_NEAR(r.affine(i, j), ref.affine(i, j), 1e-5) << k;
  }
  EXPECT_EQ(pyramid.feature_passes(), 4 + 3 + 3);
  EXPECT_EQ(pyramid.feature_reuses(), 2);
  // The two-frame forward of the stack and the features' forward agree (fp32).
  torch::NoGradGuard g;
  auto t = [](const cv::Mat& m) {
    return torch::from_blob(m.data, {1, 1, m.rows, m.cols}, torch::kUInt8).to(torch::kFloat) /
           255.0;
  };
  const cv::Rect crop(0, 0, 256, 256);
  const cv::Mat a = frames[0](crop).clone(), b = frames[1](crop).clone();
  const models::FlowNetOutput stacked = net->forward(torch::cat({t(b), t(a)}, 1));
  const models::FlowNetOutput split =
      net->forward_features(net->frame_features(t(a)), net->frame_features(t(b)));
  EXPECT_LE((stacked.flow - split.flow).abs().max().item<double>(), 1e-5);
  EXPECT_LE((stacked.confidence - split.confidence).abs().max().item<double>(), 1e-5);
}

TEST(Aligner, WarpFeaturesShiftsCellsAsTheCropWarps) {
  torch::manual_seed(2);
  const torch::Tensor f = torch::rand({1, 2, 4, 5});
  using torch::indexing::Slice;
  // Identity: the same map.
  EXPECT_LT((warp_features(f, cv::Matx23d(1, 0, 0, 0, 1, 0)) - f).abs().max().item<double>(), 1e-6);
  // 8 px right = one cell: out[u] = f[u - 1], zeros where u - 1 is outside.
  const torch::Tensor right = warp_features(f, cv::Matx23d(1, 0, 8, 0, 1, 0));
  EXPECT_LT((right.index({Slice(), Slice(), Slice(), Slice(1)}) -
             f.index({Slice(), Slice(), Slice(), Slice(0, 4)}))
                .abs()
                .max()
                .item<double>(),
            1e-6);
  EXPECT_EQ(right.index({Slice(), Slice(), Slice(), 0}).abs().max().item<double>(), 0.0);
  // 16 px down = two rows; 4 px right = half a cell (the mean of two neighbours).
  const torch::Tensor down = warp_features(f, cv::Matx23d(1, 0, 0, 0, 1, 16));
  EXPECT_LT((down.index({Slice(), Slice(), Slice(2)}) - f.index({Slice(), Slice(), Slice(0, 2)}))
                .abs()
                .max()
                .item<double>(),
            1e-6);
  const torch::Tensor half = warp_features(f, cv::Matx23d(1, 0, 4, 0, 1, 0));
  EXPECT_NEAR(half[0][1][2][3].item<double>(),
              0.5 * (f[0][1][2][2].item<double>() + f[0][1][2][3].item<double>()), 1e-6);
}

TEST(Aligner, UnconfidentNetFallsBackToLucasKanade) {
  const auto [prev, cur] = shifted_pair(2.5, 1.5);
  models::FlowNet net = tiny_net();
  set_heads(net, 0, 0, -10);  // no cell passes the threshold
  const Aligner aligner(AlignerParams{}, net);
  const AlignResult r = aligner.estimate(prev, cur);
  EXPECT_EQ(r.method, AlignMethod::kLucasKanade);
  EXPECT_NEAR(r.affine(0, 2), 2.5, 0.1);
  EXPECT_NEAR(r.affine(1, 2), 1.5, 0.1);
  EXPECT_GE(r.support, 30);
  // Without a net at all: LK as well.
  EXPECT_EQ(Aligner(AlignerParams{}).estimate(prev, cur).method, AlignMethod::kLucasKanade);
}

TEST(Aligner, BlankFramesFallBackToIdentity) {
  const cv::Mat blank(256, 320, CV_8UC1, cv::Scalar(90));
  const AlignResult r = Aligner(AlignerParams{}).align(blank, blank);
  EXPECT_EQ(r.method, AlignMethod::kIdentity);
  EXPECT_EQ(r.affine, cv::Matx23d(1, 0, 0, 0, 1, 0));
  EXPECT_EQ(r.warped_prev.size(), blank.size());
  EXPECT_THROW(Aligner(AlignerParams{}).estimate(blank, cv::Mat(10, 10, CV_8UC1)), Error);
}

}  // namespace
}  // namespace airtrack::pipeline
