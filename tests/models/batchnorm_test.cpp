// Batch norm folding (models/batchnorm.hpp): a hand-computed conv + BN, and each network of the
// chain giving the same outputs folded and unfolded, with every batch norm folded.
#include "models/batchnorm.hpp"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"
#include "models/inference.hpp"

namespace airtrack::models {
namespace {

/// conv (1 -> 1, 1x1, weight 2, no bias) then BN (mean 1, var 3, eps 1, gamma 4, beta 0.5):
/// y = 4 * (2x - 1) / sqrt(3 + 1) + 0.5 = 4x - 1.5.
struct ConvBnImpl : torch::nn::Module {
  ConvBnImpl() {
    conv1 =
        register_module("conv1", torch::nn::Conv2d(torch::nn::Conv2dOptions(1, 1, 1).bias(false)));
    bn1 = register_module("bn1", FoldableBatchNorm2d(torch::nn::BatchNormOptions(1).eps(1.0)));
    torch::NoGradGuard no_grad;
    conv1->weight.fill_(2);
    bn1->running_mean.fill_(1);
    bn1->running_var.fill_(3);
    bn1->weight.fill_(4);
    bn1->bias.fill_(0.5);
  }
  torch::Tensor forward(const torch::Tensor& x) { return bn1(conv1(x)); }
  torch::nn::Conv2d conv1{nullptr};
  FoldableBatchNorm2d bn1{nullptr};
};
TORCH_MODULE(ConvBn);

TEST(BatchNormFold, HandComputedConvAndBatchNorm) {
  ConvBn net;
  net->eval();
  const torch::Tensor x = torch::tensor({0.0f, 1.0f, -2.0f}).view({1, 1, 1, 3});
  const torch::Tensor expected = torch::tensor({-1.5f, 2.5f, -9.5f}).view({1, 1, 1, 3});
  EXPECT_TRUE(torch::allclose(net->forward(x), expected, 0, 1e-6));
  EXPECT_EQ(fold_batchnorm(*net), 1);
  EXPECT_TRUE(net->bn1->folded());
  EXPECT_NEAR(net->conv1->weight.item<double>(), 4.0, 1e-6);
  EXPECT_NEAR(net->conv1->bias.item<double>(), -1.5, 1e-6);
  EXPECT_TRUE(torch::allclose(net->forward(x), expected, 0, 1e-6));
  // A folded batch norm passes its input through, and folding again finds nothing to do.
  EXPECT_TRUE(torch::equal(net->bn1->forward(x), x));
  EXPECT_EQ(fold_batchnorm(*net), 0);
}

TEST(BatchNormFold, RefusesTrainingModeAndAnOrphanBatchNorm) {
  ConvBn net;
  net->train();
  EXPECT_THROW(fold_batchnorm(*net), Error);
  EXPECT_FALSE(net->bn1->folded());

  struct Orphan : torch::nn::Module {
    Orphan() { register_module("norm", FoldableBatchNorm2d(4)); }
  } orphan;
  orphan.eval();
  try {
    fold_batchnorm(orphan);
    FAIL() << "expected an Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'norm'"), std::string::npos) << e.what();
  }
}

std::vector<torch::Tensor> maps(const DetectorOutput& o) {
  return {o.heatmap, o.size, o.offset, o.track, o.log_distance};
}
std::vector<torch::Tensor> maps(const FlowNetOutput& o) { return {o.flow, o.confidence}; }
std::vector<torch::Tensor> maps(const torch::Tensor& t) { return {t}; }

/// Gives every batch norm of `net` random statistics and affine parameters (fresh ones are the
/// identity, which would hide a wrong fold), then checks folded against unfolded outputs, in
/// NCHW and in channels-last.
template <class Net>
void check_network(Net net, const torch::Tensor& x) {
  int norms = 0;
  {
    torch::NoGradGuard no_grad;
    for (auto& m : net->modules()) {
      if (auto* bn = m->template as<FoldableBatchNorm2dImpl>()) {
        bn->running_mean.uniform_(-0.5, 0.5);
        bn->running_var.uniform_(0.5, 2.0);
        bn->weight.uniform_(0.5, 1.5);
        bn->bias.uniform_(-0.5, 0.5);
        ++norms;
      }
    }
  }
  ASSERT_GT(norms, 0);
  net->eval();
  torch::NoGradGuard no_grad;
  const auto before = maps(net->forward(x));
  const Inference cl(torch::kCPU, Precision::kFp32, /*channels_last=*/true);
  prepare(*net, cl);  // channels-last weights, then the fold (in place, keeping the layout)
  for (auto& m : net->modules()) {
    if (auto* bn = m->template as<FoldableBatchNorm2dImpl>()) {
      EXPECT_TRUE(bn->folded());
    }
  }
  const auto after = maps(to_float(net->forward(prepare_input(x, cl))));
  ASSERT_EQ(before.size(), after.size());
  for (std::size_t i = 0; i < before.size(); ++i) {
    const double rel =
        ((after[i] - before[i]).norm() / before[i].norm().clamp_min(1e-12)).template item<double>();
    EXPECT_LT(rel, 1e-5) << "output " << i;
  }
}

TEST(BatchNormFold, DetectorFoldedMatchesUnfolded) {
  torch::manual_seed(0);
  DetectorOptions o;
  o.backbone.preset = "w18_small_v2";
  o.head.head_channels = 16;
  check_network(Detector(o), torch::rand({1, 2, 64, 96}));
}

TEST(BatchNormFold, FlowNetFoldedMatchesUnfolded) {
  torch::manual_seed(1);
  FlowNetOptions o;
  o.head_channels = 16;
  check_network(FlowNet(o), torch::rand({1, 2, 64, 96}));
  o.matching = "correlation";  // its trunk, post stages and heads
  o.input_norm = "local";
  check_network(FlowNet(o), torch::rand({1, 2, 64, 96}));
}

TEST(BatchNormFold, ClassifierFoldedMatchesUnfolded) {
  torch::manual_seed(2);
  check_network(SecondaryClassifier(ClassifierOptions{}), torch::rand({3, 2, 64, 64}));
}

}  // namespace
}  // namespace airtrack::models
