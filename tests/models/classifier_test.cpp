// The secondary classifier of paper III-D: [N] logits on square and odd sizes, the ResNet-18
// parameter count, the prior bias, gradients to the stem, save/load.
#include "models/classifier.hpp"

#include <cmath>
#include <sstream>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::models {
namespace {

using Shape = std::vector<std::int64_t>;

std::int64_t count(torch::nn::Module& m) {
  std::int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

/// A narrow ResNet-18-shaped trunk so the shape tests run in milliseconds.
ClassifierOptions narrow() {
  ClassifierOptions o;
  o.trunk.widths = {8, 16, 32, 64};
  o.trunk.stem_channels = 8;
  return o;
}

TEST(SecondaryClassifier, OneLogitPerCropOnSquareAndOddSizes) {
  torch::manual_seed(0);
  SecondaryClassifier net(narrow());
  EXPECT_EQ(net->forward(torch::rand({3, 2, 64, 64})).sizes(), (Shape{3}));
  EXPECT_EQ(net->forward(torch::rand({3, 2, 48, 48})).sizes(), (Shape{3}));
  EXPECT_EQ(net->forward(torch::rand({2, 2, 37, 51})).sizes(), (Shape{2}));
  // N = 1 keeps its batch dimension (squeeze(1), not squeeze()).
  EXPECT_EQ(net->forward(torch::rand({1, 2, 64, 64})).sizes(), (Shape{1}));
}

TEST(SecondaryClassifier, WrongChannelCountNamesBoth) {
  torch::manual_seed(0);
  SecondaryClassifier net(narrow());
  try {
    net->forward(torch::rand({1, 3, 64, 64}));
    FAIL() << "expected a channel-count error";
  } catch (const c10::Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("expected 2 input channels, got 3"), std::string::npos) << what;
  }
  EXPECT_THROW(net->forward(torch::rand({2, 64, 64})), c10::Error);
}

TEST(SecondaryClassifier, DefaultIsResNet18WithTwoChannelsAndOneLogit) {
  SecondaryClassifier net;
  // torchvision resnet18 (3 channels, 1000 classes): 11,689,512 parameters.
  //   conv1 3 -> 2 channels:   -64 * 7 * 7 = -3,136
  //   fc 512x1000 + 1000 -> 512x1 + 1: -513,000 + 513
  //   11,689,512 - 3,136 - 513,000 + 513 = 11,173,889.
  EXPECT_EQ(count(*net), 11173889);
  EXPECT_EQ(net->trunk->options.blocks, (Shape{2, 2, 2, 2}));
  EXPECT_EQ(net->fc->weight.sizes(), (Shape{1, 512}));
  // Checkpoint keys: torchvision names under trunk., then fc.
  const auto params = net->named_parameters();
  EXPECT_TRUE(params.contains("trunk.conv1.weight"));
  EXPECT_TRUE(params.contains("trunk.layer4.1.bn2.bias"));
  EXPECT_TRUE(params.contains("fc.bias"));
  EXPECT_EQ(params["trunk.conv1.weight"].sizes(), (Shape{64, 2, 7, 7}));
}

TEST(SecondaryClassifier, BiasStartsAtThePriorLogit) {
  torch::manual_seed(0);
  SecondaryClassifier net(narrow());
  // log(0.1 / 0.9) = -2.1972.
  EXPECT_NEAR(net->fc->bias.item<double>(), std::log(0.1 / 0.9), 1e-6);
  EXPECT_NEAR(std::log(0.1 / 0.9), -2.197225, 1e-6);
  // Zero features give exactly the bias: sigmoid = prior.
  const torch::Tensor zero = net->fc->forward(torch::zeros({4, 64}));
  EXPECT_NEAR(torch::sigmoid(zero).mean().item<double>(), 0.1, 1e-6);
  // Real crops start near the prior too: the fc weights are N(0, 0.01).
  net->eval();
  const torch::Tensor p = torch::sigmoid(net->forward(torch::rand({8, 2, 64, 64})));
  EXPECT_NEAR(p.mean().item<double>(), 0.1, 0.03);

  ClassifierOptions o = narrow();
  o.prior = 0.01;
  EXPECT_NEAR(SecondaryClassifier(o)->fc->bias.item<double>(), std::log(0.01 / 0.99), 1e-6);
}

TEST(SecondaryClassifier, GradientsReachTheStem) {
  torch::manual_seed(0);
  SecondaryClassifier net(narrow());
  net->forward(torch::rand({2, 2, 64, 64})).sum().backward();
  const torch::Tensor g = net->trunk->conv1->weight.grad();
  ASSERT_TRUE(g.defined());
  EXPECT_GT(g.abs().sum().item<double>(), 0);
  EXPECT_TRUE(torch::isfinite(g).all().item<bool>());
}

TEST(SecondaryClassifier, SaveLoadRoundTrip) {
  torch::manual_seed(0);
  SecondaryClassifier a(narrow());
  // A training step's worth of BN statistics, so the buffers are not their defaults either.
  a->forward(torch::rand({4, 2, 64, 64}));
  a->eval();
  std::stringstream buffer;
  torch::save(a, buffer);
  torch::manual_seed(1);
  SecondaryClassifier b(narrow());
  torch::load(b, buffer);
  b->eval();
  const torch::Tensor x = torch::rand({3, 2, 64, 64});
  EXPECT_TRUE(torch::equal(a->forward(x), b->forward(x)));
}

}  // namespace
}  // namespace airtrack::models
