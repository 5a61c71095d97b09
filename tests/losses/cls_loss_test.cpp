// The secondary classifier's binary focal loss (paper III-D, RetinaNet's): hand-computed values,
// the BCE special case, saturated logits, gradient signs, dtypes and shape checks.
#include "losses/cls_loss.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::losses {
namespace {

TEST(BinaryFocalLoss, ThreeCropsByHand) {
  const float l3 = float(std::log(3.0));
  const torch::Tensor logits = torch::tensor({0.f, l3, -l3});
  const torch::Tensor targets = torch::tensor({1.f, 0.f, 1.f});
  // alpha 0.25, gamma 2; p = sigmoid(logit) = 0.5, 0.75, 0.25.
  //   crop 0, t = 1: p_t = 0.5,  alpha_t = 0.25, (1 - p_t)^2 = 0.25:   0.25 * 0.25 * ln 2 =
  //   0.043322 crop 1, t = 0: p_t = 0.25, alpha_t = 0.75, (1 - p_t)^2 = 0.5625: 0.75 * 0.5625 * ln
  //   4 = 0.584843 crop 2, t = 1: p_t = 0.25, alpha_t = 0.25, (1 - p_t)^2 = 0.5625: 0.25 * 0.5625 *
  //   ln 4 = 0.194948 mean = 0.823113 / 3 = 0.274371.
  const double expected = (0.25 * 0.25 * std::log(2.0) + 0.75 * 0.5625 * std::log(4.0) +
                           0.25 * 0.5625 * std::log(4.0)) /
                          3;
  EXPECT_NEAR(expected, 0.274371, 1e-6);
  const torch::Tensor loss = binary_focal_loss(logits, targets);
  EXPECT_EQ(loss.dim(), 0);
  EXPECT_EQ(loss.scalar_type(), torch::kFloat);
  EXPECT_NEAR(loss.item<double>(), expected, 1e-6);
}

TEST(BinaryFocalLoss, GammaZeroAlphaHalfIsHalfTheBce) {
  torch::manual_seed(0);
  const torch::Tensor logits = torch::randn({64}) * 4;
  const torch::Tensor targets = (torch::rand({64}) < 0.3).to(torch::kFloat);
  const double bce = torch::binary_cross_entropy_with_logits(logits, targets).item<double>();
  EXPECT_NEAR(binary_focal_loss(logits, targets, {0.5, 0.0}).item<double>(), 0.5 * bce, 1e-6);
}

TEST(BinaryFocalLoss, GammaDownWeightsEasyCrops) {
  // An easy positive (logit 3, p = 0.953) loses a factor (1 - p)^2 = 0.0022 against gamma 0; a
  // hard one (logit -3) only (1 - 0.047)^2 = 0.908.
  const torch::Tensor t = torch::ones({1});
  const auto ratio = [&t](float logit) {
    const torch::Tensor x = torch::full({1}, logit);
    return binary_focal_loss(x, t, {0.25, 2.0}).item<double>() /
           binary_focal_loss(x, t, {0.25, 0.0}).item<double>();
  };
  const double q = 1 / (1 + std::exp(3.0));  // 1 - sigmoid(3)
  EXPECT_NEAR(ratio(3.f), q * q, 1e-6);
  EXPECT_NEAR(ratio(-3.f), (1 - q) * (1 - q), 1e-5);
}

TEST(BinaryFocalLoss, SaturatedLogitsStayFiniteWithAGradient) {
  // A confidently missed aircraft, logit -50, target 1: log p_t = logsigmoid(-50) = -50 and
  // (1 - p_t)^2 = 1, so the loss is alpha * 50 = 12.5 and its gradient -alpha (1 - p) = -0.25
  // still pushes the logit up (a clamp of p would leave none).
  const torch::Tensor miss = torch::full({1}, -50.f).requires_grad_();
  const torch::Tensor l_miss = binary_focal_loss(miss, torch::ones({1}));
  EXPECT_NEAR(l_miss.item<double>(), 12.5, 1e-4);
  l_miss.backward();
  EXPECT_NEAR(miss.grad().item<double>(), -0.25, 1e-5);
  // A confident false positive, logit +50, target 0: (1 - alpha) * 50 = 37.5, gradient +0.75.
  const torch::Tensor fp = torch::full({1}, 50.f).requires_grad_();
  const torch::Tensor l_fp = binary_focal_loss(fp, torch::zeros({1}));
  EXPECT_NEAR(l_fp.item<double>(), 37.5, 1e-4);
  l_fp.backward();
  EXPECT_NEAR(fp.grad().item<double>(), 0.75, 1e-5);
  // Confidently right (logits +-200): loss and gradient ~0 and finite, also for 0 < gamma < 1
  // where pow(1 - p_t, gamma) would give a NaN gradient at 1 - p_t = 0.
  for (double gamma : {0.5, 2.0}) {
    const torch::Tensor right = torch::tensor({200.f, -200.f}).requires_grad_();
    const torch::Tensor l = binary_focal_loss(right, torch::tensor({1.f, 0.f}), {0.25, gamma});
    EXPECT_TRUE(std::isfinite(l.item<double>()));
    EXPECT_LT(l.item<double>(), 1e-30);
    l.backward();
    EXPECT_TRUE(torch::isfinite(right.grad()).all().item<bool>()) << right.grad();
  }
}

TEST(BinaryFocalLoss, GradientPushesTowardsTheTarget) {
  const torch::Tensor x = torch::tensor({-5.f, 0.f, 5.f, -5.f, 0.f, 5.f}).requires_grad_();
  const torch::Tensor t = torch::tensor({1.f, 1.f, 1.f, 0.f, 0.f, 0.f});
  binary_focal_loss(x, t).backward();
  const torch::Tensor g = x.grad();
  for (int i = 0; i < 3; ++i) EXPECT_LT(g[i].item<float>(), 0) << "positive " << i;
  for (int i = 3; i < 6; ++i) EXPECT_GT(g[i].item<float>(), 0) << "negative " << i;
  // Harder crops get the larger push: |g| falls as the logit moves towards the target.
  EXPECT_GT(-g[0].item<float>(), -g[1].item<float>());
  EXPECT_GT(g[5].item<float>(), g[4].item<float>());
}

TEST(BinaryFocalLoss, Fp32WhateverTheInputDtype) {
  const torch::Tensor logits = torch::tensor({0.5f, -1.5f, 2.f, -0.25f});
  const torch::Tensor targets = torch::tensor({1.f, 0.f, 0.f, 1.f});
  for (auto dtype : {torch::kHalf, torch::kBFloat16, torch::kDouble}) {
    const torch::Tensor x = logits.to(dtype);  // these values are exact in every dtype
    const torch::Tensor l = binary_focal_loss(x, targets.to(dtype));
    EXPECT_EQ(l.scalar_type(), torch::kFloat);
    EXPECT_NEAR(l.item<double>(), binary_focal_loss(logits, targets).item<double>(), 1e-7);
  }
}

TEST(BinaryFocalLoss, ShapeChecksAndEmptyBatch) {
  EXPECT_THROW(binary_focal_loss(torch::zeros({3}), torch::zeros({4})), c10::Error);
  EXPECT_THROW(binary_focal_loss(torch::zeros({3, 1}), torch::zeros({3, 1})), c10::Error);
  EXPECT_EQ(binary_focal_loss(torch::zeros({0}), torch::zeros({0})).item<double>(), 0.0);
}

}  // namespace
}  // namespace airtrack::losses
