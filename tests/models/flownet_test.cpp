// FlowNet (paper III-A) and its ResNet trunk: shapes, parameter counts, gradients.
#include "models/flownet.hpp"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::models {
namespace {

FlowNetOptions tiny() {
  FlowNetOptions o;
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {4, 8, 8, 16};
  o.trunk.stem_channels = 4;
  o.head_channels = 8;
  return o;
}

std::int64_t count(torch::nn::Module& m) {
  std::int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

TEST(FlowNet, OutputShapesAtOneThirtySecond) {
  torch::manual_seed(0);
  FlowNet net(tiny());
  for (const auto& [h, w] : {std::pair<int, int>{64, 96}, {128, 32}}) {
    const FlowNetOutput out = net->forward(torch::rand({2, 2, h, w}));
    EXPECT_EQ(out.flow.sizes(), (std::vector<std::int64_t>{2, 2, h / 32, w / 32}));
    EXPECT_EQ(out.confidence.sizes(), (std::vector<std::int64_t>{2, 1, h / 32, w / 32}));
  }
  EXPECT_THROW(net->forward(torch::rand({1, 2, 48, 64})), c10::Error);  // 48 % 32 != 0
  EXPECT_THROW(net->forward(torch::rand({1, 3, 64, 64})), c10::Error);
}

TEST(FlowNet, PerSampleNormalisationIgnoresExposureAndContrast) {
  // a * x + b with a > 0 is the same stack under another exposure: "per_sample" must not see
  // it, "fixed" must (that is what makes the check able to fail).
  const torch::Tensor x = torch::rand({2, 2, 64, 64});
  const torch::Tensor y = 0.3 * x + 0.2;
  for (const std::string norm : {"per_sample", "fixed"}) {
    torch::manual_seed(0);
    FlowNetOptions o = tiny();
    o.input_norm = norm;
    FlowNet net(o);
    net->eval();
    torch::NoGradGuard g;
    const torch::Tensor fx = net->forward(x).flow, fy = net->forward(y).flow;
    const double scale = fx.abs().max().item<double>();
    ASSERT_GT(scale, 0.0);
    const double diff = (fx - fy).abs().max().item<double>() / scale;
    if (norm == "per_sample")
      EXPECT_LT(diff, 1e-4) << norm;
    else
      EXPECT_GT(diff, 1e-2) << norm;
  }
  FlowNetOptions bad = tiny();
  bad.input_norm = "batch";
  EXPECT_THROW(FlowNet{bad}, c10::Error);
}

TEST(ResNet, ResNet34TrunkHasTorchvisionParameterCount) {
  // torchvision resnet34: 21,797,672 parameters; minus fc (512 * 1000 + 1000) and one of the
  // three input channels of conv1 (7 * 7 * 64): 21,281,536.
  ResNetOptions o;
  o.in_channels = 2;
  ResNet r(o);
  EXPECT_EQ(count(*r), 21281536);
  // Registered names are the checkpoint keys (torchvision's).
  const auto named = r->named_parameters();
  EXPECT_TRUE(named.contains("conv1.weight"));
  EXPECT_TRUE(named.contains("layer3.5.conv2.weight"));
  EXPECT_TRUE(named.contains("layer2.0.downsample.0.weight"));
  EXPECT_TRUE(named.contains("layer4.2.bn2.bias"));
  EXPECT_FALSE(named.contains("layer4.3.bn2.bias"));
}

TEST(FlowNet, GradientsReachEveryParameter) {
  torch::manual_seed(0);
  FlowNet net(tiny());
  const FlowNetOutput out = net->forward(torch::rand({1, 2, 64, 64}));
  (out.flow.sum() + out.confidence.sum()).backward();
  for (const auto& p : net->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0) << p.key();
  }
  EXPECT_TRUE(net->named_parameters().contains("flow_head.2.bias"));
  EXPECT_TRUE(net->named_parameters().contains("confidence_head.0.weight"));
  EXPECT_TRUE(net->named_parameters().contains("trunk.layer1.0.conv1.weight"));
}

}  // namespace
}  // namespace airtrack::models
