// Batch norm folding (models/batchnorm.hpp): a hand-computed conv + BN, and each network of the
// chain giving the same outputs folded and unfolded, with every batch norm folded (folded and
// channels-last, the convs run prepacked with their ReLU fused: models/packed_conv.hpp, whose
// own tests are at the end).
#include "models/batchnorm.hpp"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"
#include "models/inference.hpp"
#include "models/packed_conv.hpp"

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

double rel_diff(const torch::Tensor& a, const torch::Tensor& b) {
  const torch::Tensor x = a.to(torch::kFloat), y = b.to(torch::kFloat);
  return ((x - y).norm() / y.norm().clamp_min(1e-12)).item<double>();
}

/// A 3x3 stride-2 conv, 8 -> 16 channels, with a bias: random weights of both signs, so that
/// the ReLU zeroes about half of the outputs.
torch::nn::Conv2d random_conv() {
  torch::manual_seed(3);
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(8, 16, 3).stride(2).padding(1));
  conv->eval();
  return conv;
}

TEST(PackedConv, EqualsTheConvAndReluInFp32AndBf16) {
  torch::nn::Conv2d conv = random_conv();
  torch::NoGradGuard no_grad;
  const torch::Tensor x32 = torch::randn({2, 8, 20, 30}).contiguous(at::MemoryFormat::ChannelsLast);
  for (const torch::Dtype dtype : {torch::kFloat, torch::kBFloat16}) {
    conv->to(dtype);
    const torch::Tensor x = x32.to(dtype);
    ASSERT_TRUE(PackedConv::applies(*conv, x));
    PackedConv packed;
    for (const bool relu : {false, true}) {
      const torch::Tensor want = relu ? torch::relu(conv->forward(x)) : conv->forward(x);
      const torch::Tensor got = packed.run(*conv, x, relu);
      EXPECT_EQ(got.sizes(), torch::IntArrayRef({2, 16, 10, 15}));
      EXPECT_EQ(got.scalar_type(), dtype);
      EXPECT_TRUE(got.is_contiguous(at::MemoryFormat::ChannelsLast));
      // bf16: both round the same fp32 sums once; fp32: summation order only.
      EXPECT_LT(rel_diff(got, want), dtype == torch::kFloat ? 1e-6 : 1e-2) << relu;
      if (relu) {
        EXPECT_EQ(got.min().item<double>(), 0.0);
        const double zeros = (got == 0).to(torch::kFloat).mean().item<double>();
        EXPECT_GT(zeros, 0.3);  // the ReLU did cut: about half the outputs
        EXPECT_LT(zeros, 0.7);
      } else {
        EXPECT_LT(got.min().item<double>(), -0.1);  // no ReLU where none was asked for
      }
    }
  }
}

TEST(PackedConv, TakesInferenceOnChannelsLastCpuTensorsOfTheWeightsDtypeOnly) {
  torch::nn::Conv2d conv = random_conv();
  const torch::Tensor x = torch::randn({1, 8, 12, 12}).contiguous(at::MemoryFormat::ChannelsLast);
  EXPECT_FALSE(PackedConv::applies(*conv, x)) << "gradients recorded";
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(PackedConv::applies(*conv, x));
  EXPECT_FALSE(PackedConv::applies(*conv, x.contiguous())) << "NCHW";
  EXPECT_FALSE(PackedConv::applies(*conv, x.to(torch::kBFloat16))) << "dtype differs";
  EXPECT_FALSE(PackedConv::applies(*conv, x.to(torch::kDouble))) << "fp64";
  {
    AutocastGuard autocast(torch::kCPU, Precision::kBf16);  // ATen's conv2d would run it in bf16
    EXPECT_FALSE(PackedConv::applies(*conv, x)) << "fp32 under bf16 autocast";
    conv->to(torch::kBFloat16);
    EXPECT_TRUE(PackedConv::applies(*conv, x.to(torch::kBFloat16)));
    conv->to(torch::kFloat);
  }
  set_packed_conv_cpu_enabled(false);
  EXPECT_FALSE(PackedConv::applies(*conv, x)) << "turned off";
  set_packed_conv_cpu_enabled(true);
  torch::nn::Conv2d no_bias(torch::nn::Conv2dOptions(8, 16, 3).bias(false));
  EXPECT_FALSE(PackedConv::applies(*no_bias, x)) << "no bias";
  torch::nn::Conv2d same(torch::nn::Conv2dOptions(8, 16, 3).padding(torch::kSame));
  EXPECT_FALSE(PackedConv::applies(*same, x)) << "padding \"same\"";
}

TEST(PackedConv, RepacksForANewWeightANewBiasAndAnotherInputSize) {
  torch::nn::Conv2d conv = random_conv();
  torch::NoGradGuard no_grad;
  const torch::Tensor x = torch::randn({1, 8, 16, 16}).contiguous(at::MemoryFormat::ChannelsLast);
  PackedConv packed;
  const std::int64_t packs = packed_conv_cpu_packs();
  const torch::Tensor first = packed.run(*conv, x, true);
  EXPECT_LT(rel_diff(first, torch::relu(conv->forward(x))), 1e-6);
  EXPECT_LT(rel_diff(packed.run(*conv, x, true), first), 1e-7);
  EXPECT_EQ(packed_conv_cpu_packs(), packs + 1) << "the second run reuses the first's primitive";
  conv->weight.mul_(-2);  // in place: the same storage, a new version
  const torch::Tensor flipped = packed.run(*conv, x, true);
  EXPECT_LT(rel_diff(flipped, torch::relu(conv->forward(x))), 1e-6);
  EXPECT_GT(rel_diff(flipped, first), 0.5);
  conv->weight.set_data(torch::randn_like(conv->weight));  // a new tensor (as prepare's casts)
  EXPECT_LT(rel_diff(packed.run(*conv, x, true), torch::relu(conv->forward(x))), 1e-6);
  conv->bias.add_(5);  // every output shifted up: no ReLU zero left
  const torch::Tensor shifted = packed.run(*conv, x, true);
  EXPECT_LT(rel_diff(shifted, torch::relu(conv->forward(x))), 1e-6);
  EXPECT_EQ(packed_conv_cpu_packs(), packs + 4);
  const torch::Tensor wide = torch::randn({3, 8, 9, 40}).contiguous(at::MemoryFormat::ChannelsLast);
  EXPECT_LT(rel_diff(packed.run(*conv, wide, false), conv->forward(wide)), 1e-6);
  EXPECT_LT(rel_diff(packed.run(*conv, x, true), shifted), 1e-7);  // the earlier size again
  EXPECT_EQ(packed_conv_cpu_packs(), packs + 5) << "one primitive per input size, both kept";
}

TEST(PackedConv, FoldedBf16DetectorEqualsItsAtenPath) {
  torch::manual_seed(4);
  DetectorOptions o;
  o.backbone.preset = "w18_small_v2";
  o.head.head_channels = 16;
  Detector net(o);
  net->eval();
  const Inference bf16(torch::kCPU, Precision::kBf16, /*channels_last=*/true);
  prepare(*net, bf16);
  const torch::Tensor x = torch::rand({1, 2, 64, 96});
  auto forward = [&] {
    return maps(infer(
        bf16, [&](const torch::Tensor& t) { return net->forward(t); }, x));
  };
  set_packed_conv_cpu_enabled(false);
  const std::int64_t packs = packed_conv_cpu_packs();
  const auto aten = forward();
  EXPECT_EQ(packed_conv_cpu_packs(), packs);
  set_packed_conv_cpu_enabled(true);
  const auto packed = forward();
  // Every conv followed by a batch norm (all but the 5 heads' 10 and the first's input in fp32).
  EXPECT_GT(packed_conv_cpu_packs() - packs, 100);
  for (std::size_t i = 0; i < aten.size(); ++i) EXPECT_LT(rel_diff(packed[i], aten[i]), 1e-2) << i;
}

}  // namespace
}  // namespace airtrack::models
