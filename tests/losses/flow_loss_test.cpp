// The confidence-weighted flow loss of paper III-A.
#include "losses/flow_loss.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::losses {
namespace {

TEST(FlowLoss, ZeroForAPerfectPrediction) {
  torch::manual_seed(0);
  const torch::Tensor target = torch::randn({2, 2, 3, 4}) * 5;
  const torch::Tensor valid = (torch::rand({2, 1, 3, 4}) > 0.5).to(torch::kFloat);
  // Confident logits of the right sign: BCE ~ exp(-30).
  const torch::Tensor logits = (valid * 2 - 1) * 30;
  const FlowLoss l = flow_loss(target.clone(), logits, target, valid);
  EXPECT_EQ(l.flow.item<double>(), 0.0);
  EXPECT_LT(l.total.item<double>(), 1e-9);
}

TEST(FlowLoss, HandComputedValuesAndGrowthWithError) {
  // 2x2 cells; one valid cell off by (1, 3): MSE over (dx, dy) = (1 + 9) / 2 = 5; averaged over
  // all 4 cells: 1.25. Zero logits: BCE = log 2 for every cell whatever the target.
  torch::Tensor target = torch::zeros({1, 2, 2, 2}), pred = torch::zeros({1, 2, 2, 2});
  torch::Tensor valid = torch::zeros({1, 1, 2, 2});
  valid[0][0][0][1] = 1;
  pred[0][0][0][1] = 1;
  pred[0][1][0][1] = 3;
  const torch::Tensor logits = torch::zeros({1, 1, 2, 2});
  FlowLossConfig c;
  c.flow_weight = 2, c.confidence_weight = 0.5;
  const FlowLoss l = flow_loss(pred, logits, target, valid, c);
  EXPECT_NEAR(l.flow.item<double>(), 1.25, 1e-6);
  EXPECT_NEAR(l.confidence.item<double>(), std::log(2.0), 1e-6);
  EXPECT_NEAR(l.total.item<double>(), 2 * 1.25 + 0.5 * std::log(2.0), 1e-6);
  // The same error in an invalid cell costs no flow loss.
  torch::Tensor pred2 = torch::zeros({1, 2, 2, 2});
  pred2[0][0][1][1] = 10;
  EXPECT_EQ(flow_loss(pred2, logits, target, valid).flow.item<double>(), 0.0);
  // Doubling the error quadruples the flow loss.
  EXPECT_NEAR(flow_loss(pred * 2, logits, target, valid).flow.item<double>(), 5.0, 1e-6);
}

TEST(FlowLoss, Fp32EvenForBf16InputsAndShapeChecks) {
  const torch::Tensor t = torch::ones({1, 2, 2, 2}), v = torch::ones({1, 1, 2, 2});
  const FlowLoss l = flow_loss(t.to(torch::kBFloat16), v.to(torch::kBFloat16), t, v);
  EXPECT_EQ(l.total.scalar_type(), torch::kFloat);
  EXPECT_THROW(flow_loss(torch::ones({1, 2, 3, 2}), v, t, v), c10::Error);
  EXPECT_THROW(flow_loss(t, torch::ones({1, 1, 3, 2}), t, v), c10::Error);
}

}  // namespace
}  // namespace airtrack::losses
