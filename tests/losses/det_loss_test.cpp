// The detector losses of paper III-B: focal heatmap loss, masked L1 at gathered centres, the
// weighted total.
#include "losses/det_loss.hpp"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::losses {
namespace {

/// Logits [[0, ln 3], [-ln 3, 0]]: p = [[0.5, 0.75], [0.25, 0.5]].
torch::Tensor known_logits() {
  const float l3 = float(std::log(3.0));
  return torch::tensor({0.f, l3, -l3, 0.f}).reshape({1, 1, 2, 2});
}

TEST(FocalLoss, OnePositiveByHand) {
  const torch::Tensor target = torch::tensor({1.f, 0.5f, 0.f, 0.f}).reshape({1, 1, 2, 2});
  // pos (0,0), p = 0.5: (1 - 0.5)^2 ln 0.5.
  // neg (0,1), t = 0.5, p = 0.75: (0.5)^4 0.75^2 ln 0.25; (1,0), p = 0.25: 0.25^2 ln 0.75;
  // (1,1), p = 0.5: 0.5^2 ln 0.5. One positive: loss = -(sum) = 0.41329.
  const double expected = -(0.25 * std::log(0.5) + 0.0625 * 0.5625 * std::log(0.25) +
                            0.0625 * std::log(0.75) + 0.25 * std::log(0.5));
  EXPECT_NEAR(focal_loss(known_logits(), target).item<double>(), expected, 1e-6);
  EXPECT_NEAR(expected, 0.413290, 1e-5);
}

TEST(FocalLoss, NoPositivesIsTheNegativeSum) {
  const torch::Tensor target = torch::zeros({1, 1, 2, 2});
  // All negatives with t = 0: sum p^2 ln(1 - p) = 0.25 ln 0.5 + 0.5625 ln 0.25 + 0.0625 ln 0.75
  // + 0.25 ln 0.5, not divided by anything.
  const double expected = -(0.25 * std::log(0.5) + 0.5625 * std::log(0.25) +
                            0.0625 * std::log(0.75) + 0.25 * std::log(0.5));
  EXPECT_NEAR(focal_loss(known_logits(), target).item<double>(), expected, 1e-6);
}

TEST(FocalLoss, NormalisedOverTheBatchAndNoGradientTrap) {
  // Sample 0 as in OnePositiveByHand (one positive), sample 1 all negatives: the sums add and are
  // divided by the batch's single positive.
  const torch::Tensor t0 = torch::tensor({1.f, 0.5f, 0.f, 0.f}).reshape({1, 1, 2, 2});
  const torch::Tensor t1 = torch::zeros({1, 1, 2, 2});
  const double l0 = focal_loss(known_logits(), t0).item<double>();
  const double l1 = focal_loss(known_logits(), t1).item<double>();
  const torch::Tensor both =
      focal_loss(torch::cat({known_logits(), known_logits()}), torch::cat({t0, t1}));
  EXPECT_NEAR(both.item<double>(), l0 + l1, 1e-6);
  // Two positives: each sample's sum halves.
  EXPECT_NEAR(
      focal_loss(torch::cat({known_logits(), known_logits()}), torch::cat({t0, t0})).item<double>(),
      l0, 1e-6);
  // A confidently wrong positive, logit -50: (1 - p)^2 ~ 1 and log p = logsigmoid(-50) ~ -50, so
  // the loss is ~50, finite, and its gradient d/dx [-(1 - p)^2 log p] ~ -1 still pushes the
  // logit up (a clamp at p = 1e-4 would leave a flat 9.2085 and no gradient: the trap).
  const torch::Tensor x = torch::full({1, 1, 1, 1}, -50.f).requires_grad_();
  const torch::Tensor wrong = focal_loss(x, torch::ones({1, 1, 1, 1}));
  EXPECT_NEAR(wrong.item<double>(), 50.0, 1e-3);
  wrong.backward();
  EXPECT_NEAR(x.grad().item<double>(), -1.0, 1e-3);
  // And a confidently wrong negative, logit +50: p^2 log(1 - p) ~ -50, gradient ~ +1.
  const torch::Tensor y = torch::full({1, 1, 1, 1}, 50.f).requires_grad_();
  const torch::Tensor fp = focal_loss(y, torch::zeros({1, 1, 1, 1}));
  EXPECT_NEAR(fp.item<double>(), 50.0, 1e-3);
  fp.backward();
  EXPECT_NEAR(y.grad().item<double>(), 1.0, 1e-3);
}

TEST(MaskedL1, KnownGatherAndAMaskedOutSlot) {
  // pred [1, 2, 2, 3]: channel 0 holds 0..5, channel 1 holds 6..11 (flattened y * 3 + x).
  const torch::Tensor pred =
      torch::arange(12, torch::kFloat).reshape({1, 2, 2, 3}).requires_grad_();
  const torch::Tensor index = torch::tensor({4, 1}, torch::kLong).reshape({1, 2});
  const torch::Tensor mask = torch::tensor({1, 0}, torch::kUInt8).reshape({1, 2});
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const torch::Tensor target = torch::tensor({3.f, 10.f, nan, 100.f}).reshape({1, 2, 2});
  // Slot 0 gathers (4, 10): |4 - 3| + |10 - 10| = 1 over 1 slot * 2 channels + 1e-4.
  const torch::Tensor l = masked_l1(pred, index, mask, target);
  EXPECT_NEAR(l.item<double>(), 1 / (2 + 1e-4), 1e-7);
  l.backward();
  // d/dpred: +1 / 2.0001 at channel 0 cell 4; channel 1 cell 4 has zero residual (sign 0);
  // nothing (and no NaN from slot 1) anywhere else.
  const torch::Tensor g = pred.grad().reshape({2, 6});
  EXPECT_NEAR(g[0][4].item<double>(), 1 / (2 + 1e-4), 1e-7);
  EXPECT_EQ(g.abs().sum().item<double>(), g[0][4].item<double>());
  EXPECT_FALSE(g.isnan().any().item<bool>());
}

TEST(MaskedL1, EmptyMaskIsZeroAndFloatMasksWeight) {
  const torch::Tensor pred = torch::ones({2, 1, 2, 2});
  const torch::Tensor index = torch::zeros({2, 3}, torch::kLong);
  const torch::Tensor target = torch::zeros({2, 3, 1});
  const torch::Tensor empty = masked_l1(pred, index, torch::zeros({2, 3}), target);
  EXPECT_EQ(empty.item<double>(), 0.0);
  // Both samples, one slot each: residual 1 each, 2 / (2 * 1 + 1e-4).
  torch::Tensor m = torch::zeros({2, 3});
  m[0][1] = 1, m[1][2] = 1;
  EXPECT_NEAR(masked_l1(pred, index, m, target).item<double>(), 2 / (2 + 1e-4), 1e-7);
  EXPECT_THROW(masked_l1(pred, index.to(torch::kInt), m, target), c10::Error);
  EXPECT_THROW(masked_l1(pred, index, m, torch::zeros({2, 3, 2})), c10::Error);
}

/// Targets for N = 1, a 2x2 grid, M = 2 slots; masks empty.
DetLossTargets empty_targets() {
  DetLossTargets t;
  t.heatmap = torch::zeros({1, 1, 2, 2});
  t.index = torch::zeros({1, 2}, torch::kLong);
  t.size = torch::zeros({1, 2, 2});
  t.offset = torch::zeros({1, 2, 2});
  t.track = torch::zeros({1, 2, 2});
  t.log_range = torch::zeros({1, 2, 1});
  t.reg_mask = torch::zeros({1, 2}, torch::kUInt8);
  t.track_mask = torch::zeros({1, 2}, torch::kUInt8);
  t.range_mask = torch::zeros({1, 2}, torch::kUInt8);
  return t;
}

struct Heads {
  torch::Tensor heatmap = torch::zeros({1, 1, 2, 2}).requires_grad_();
  torch::Tensor size = torch::zeros({1, 2, 2, 2}).requires_grad_();
  torch::Tensor offset = torch::zeros({1, 2, 2, 2}).requires_grad_();
  torch::Tensor track = torch::zeros({1, 2, 2, 2}).requires_grad_();
  torch::Tensor log_distance = torch::zeros({1, 1, 2, 2}).requires_grad_();

  DetLoss loss(const DetLossTargets& t, const DetLossConfig& w) const {
    return detection_loss(heatmap, size, offset, track, log_distance, t, w);
  }
};

TEST(DetectionLoss, EmptyMasksGiveZeroRegressionTerms) {
  const Heads h;
  DetLossConfig w;
  w.heatmap = 3;
  const DetLoss l = h.loss(empty_targets(), w);
  EXPECT_EQ(l.size.item<double>(), 0.0);
  EXPECT_EQ(l.offset.item<double>(), 0.0);
  EXPECT_EQ(l.track.item<double>(), 0.0);
  EXPECT_EQ(l.distance.item<double>(), 0.0);
  // Zero logits, no positives: 4 * 0.5^2 ln 0.5 negated = ln 2; total = 3 ln 2.
  EXPECT_NEAR(l.heatmap.item<double>(), std::log(2.0), 1e-6);
  EXPECT_NEAR(l.total.item<double>(), 3 * std::log(2.0), 1e-6);
}

TEST(DetectionLoss, HandValuesWeightedTotalAndGradients) {
  DetLossTargets t = empty_targets();
  // One object at cell 3 (x 1, y 1), slot 0; slot 1 unused but holding junk.
  t.heatmap[0][0][1][1] = 1;
  t.index[0][0] = 3;
  t.reg_mask[0][0] = 1, t.track_mask[0][0] = 1, t.range_mask[0][0] = 1;
  t.size[0][0][0] = 2, t.size[0][0][1] = 4, t.size[0][1][0] = 50;
  t.offset[0][0][0] = 0.5, t.offset[0][0][1] = 0.25;
  t.track[0][0][0] = 1, t.track[0][0][1] = -1;
  t.log_range[0][0][0] = 6, t.log_range[0][1][0] = 9;
  DetLossConfig w;
  w.heatmap = 2, w.size = 0.5, w.offset = 3, w.track = 0.25, w.distance = 4;
  const Heads h;
  const DetLoss l = h.loss(t, w);
  // Zero heads: L1 = sum of |target| over (1 slot * C + 1e-4); the focal term with one positive
  // at p = 0.5: -(0.25 ln 0.5 + 3 * 0.25 ln 0.5) / 1 = ln 2.
  const double size = 6 / 2.0001, offset = 0.75 / 2.0001, track = 2 / 2.0001, dist = 6 / 1.0001;
  EXPECT_NEAR(l.heatmap.item<double>(), std::log(2.0), 1e-6);
  EXPECT_NEAR(l.size.item<double>(), size, 1e-6);
  EXPECT_NEAR(l.offset.item<double>(), offset, 1e-6);
  EXPECT_NEAR(l.track.item<double>(), track, 1e-6);
  EXPECT_NEAR(l.distance.item<double>(), dist, 1e-6);
  EXPECT_NEAR(l.total.item<double>(),
              2 * std::log(2.0) + 0.5 * size + 3 * offset + 0.25 * track + 4 * dist, 1e-5);
  l.total.backward();
  for (const torch::Tensor& head : {h.heatmap, h.size, h.offset, h.track, h.log_distance}) {
    ASSERT_TRUE(head.grad().defined());
    EXPECT_GT(head.grad().abs().sum().item<double>(), 0);
  }
  // The regression gradients reach only the object's cell: size at cell 3, d = -0.5 / 2.0001.
  EXPECT_NEAR(h.size.grad()[0][0][1][1].item<double>(), -0.5 / 2.0001, 1e-6);
  EXPECT_EQ(h.size.grad()[0][0][0][0].item<double>(), 0.0);
}

TEST(DetectionLoss, Fp32AndGridChecks) {
  const DetLossTargets t = empty_targets();
  const Heads h;
  const DetLoss l = detection_loss(h.heatmap.to(torch::kBFloat16), h.size, h.offset, h.track,
                                   h.log_distance, t, {});
  EXPECT_EQ(l.total.scalar_type(), torch::kFloat);
  EXPECT_THROW(detection_loss(h.heatmap, torch::zeros({1, 2, 4, 4}), h.offset, h.track,
                              h.log_distance, t, {}),
               c10::Error);
  EXPECT_THROW(detection_loss(h.heatmap, h.size, h.offset, torch::zeros({1, 1, 2, 2}),
                              h.log_distance, t, {}),
               c10::Error);
}

}  // namespace
}  // namespace airtrack::losses
