// The inference kernels: the stem's max pool (a 3x3 by hand, equal to torch::max_pool2d(x, 3,
// 2, 1) for both memory formats and dtypes, odd sizes, NaNs, the autograd path left to ATen) and
// the box mean (by hand, equal to the separable avg_pool2d).
#include "models/cpu_kernels.hpp"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::models {
namespace {

TEST(MaxPool, ThreeByThreeByHand) {
  torch::NoGradGuard no_grad;
  const torch::Tensor x = torch::arange(9, torch::kFloat).reshape({1, 1, 3, 3});
  // Windows (rows, cols) {0-1, 0-1}, {0-1, 1-2}, {1-2, 0-1}, {1-2, 1-2} with the -inf padding.
  const torch::Tensor y = max_pool3x3s2_cpu(x);
  ASSERT_EQ(y.sizes(), (std::vector<std::int64_t>{1, 1, 2, 2}));
  EXPECT_EQ(y.flatten()[0].item<float>(), 4);
  EXPECT_EQ(y.flatten()[1].item<float>(), 5);
  EXPECT_EQ(y.flatten()[2].item<float>(), 7);
  EXPECT_EQ(y.flatten()[3].item<float>(), 8);
}

TEST(MaxPool, EqualsAtenInBothFormatsAndDtypes) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(3);
  for (const auto& shape : {std::vector<std::int64_t>{2, 5, 9, 14}, {1, 3, 1, 1}, {1, 16, 8, 7}})
    for (const auto dtype : {torch::kFloat, torch::kBFloat16})
      for (const bool cl : {false, true}) {
        torch::Tensor x = torch::randn(shape).to(dtype);
        if (cl) x = x.contiguous(c10::MemoryFormat::ChannelsLast);
        const torch::Tensor want = torch::max_pool2d(x, 3, 2, 1);
        const torch::Tensor got = max_pool3x3s2_cpu(x);
        ASSERT_EQ(got.sizes(), want.sizes());
        EXPECT_EQ(got.scalar_type(), dtype);
        EXPECT_TRUE(torch::equal(got, want)) << shape << " " << dtype << " cl " << cl;
        EXPECT_EQ(got.is_contiguous(c10::MemoryFormat::ChannelsLast),
                  want.is_contiguous(c10::MemoryFormat::ChannelsLast));
      }
}

TEST(MaxPool, PropagatesNaNAndRefusesOtherDtypes) {
  torch::NoGradGuard no_grad;
  torch::Tensor x = torch::zeros({1, 1, 4, 4});
  x[0][0][1][1] = std::numeric_limits<float>::quiet_NaN();
  const torch::Tensor y = max_pool3x3s2_cpu(x);
  // (1, 1) lies in the windows of outputs (0, 0), (0, 1), (1, 0), (1, 1).
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(std::isnan(y.flatten()[i].item<float>())) << i;
  EXPECT_THROW(max_pool3x3s2_cpu(torch::zeros({1, 1, 4, 4}, torch::kDouble)), c10::Error);
  EXPECT_THROW(max_pool3x3s2_cpu(torch::zeros({4, 4})), c10::Error);
}

TEST(MaxPool, StemPoolLeavesTrainingToAten) {
  const torch::Tensor x = torch::randn({1, 2, 6, 6}, torch::requires_grad());
  const torch::Tensor y = stem_max_pool(x);
  EXPECT_TRUE(y.requires_grad());
  y.sum().backward();
  EXPECT_EQ(x.grad().sum().item<float>(), 2 * 3 * 3);  // one arg-max per output
}

TEST(BoxMean, ThreeByThreeByHand) {
  const torch::Tensor x = torch::arange(9, torch::kFloat).reshape({1, 1, 3, 3});
  const torch::Tensor y = box_mean_cpu(x, 3);
  // Corner (0, 0): mean of {0, 1, 3, 4} = 2; edge (0, 1): {0, 1, 2, 3, 4, 5} = 2.5; centre 4.
  EXPECT_FLOAT_EQ(y[0][0][0][0].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(y[0][0][0][1].item<float>(), 2.5f);
  EXPECT_FLOAT_EQ(y[0][0][1][1].item<float>(), 4.0f);
  EXPECT_FLOAT_EQ(y[0][0][2][2].item<float>(), 6.0f);  // {4, 5, 7, 8}
  // k = 1 is the identity; a window wider than the image is the plane's mean everywhere.
  EXPECT_TRUE(torch::equal(box_mean_cpu(x, 1), x));
  EXPECT_TRUE(torch::allclose(box_mean_cpu(x, 7), torch::full_like(x, 4.0f)));
}

TEST(BoxMean, EqualsTheSeparableAvgPool) {
  torch::manual_seed(4);
  for (const auto& shape : {std::vector<std::int64_t>{2, 3, 37, 600}, {1, 1, 300, 45}})
    for (const std::int64_t k : {3, 31}) {
      const torch::Tensor x = torch::rand(shape) * 4 - 1;
      const std::int64_t p = k / 2;
      const torch::Tensor r = torch::avg_pool2d(x, {1, k}, {1, 1}, {0, p}, false, false);
      const torch::Tensor want = torch::avg_pool2d(r, {k, 1}, {1, 1}, {p, 0}, false, false);
      const torch::Tensor got = box_mean_cpu(x, k);
      ASSERT_EQ(got.sizes(), want.sizes());
      EXPECT_LT((got - want).abs().max().item<double>(), 1e-5) << shape << " k " << k;
      // Channels-last input: the same values (made contiguous).
      EXPECT_TRUE(
          torch::equal(box_mean_cpu(x.contiguous(c10::MemoryFormat::ChannelsLast), k), got));
    }
  EXPECT_THROW(box_mean_cpu(torch::zeros({1, 1, 4, 4}), 4), c10::Error);
  EXPECT_THROW(box_mean_cpu(torch::zeros({1, 1, 4, 4}, torch::kBFloat16), 3), c10::Error);
}

TEST(UnitRms, ByHandAndEqualToTheAtenFormulation) {
  // One pixel (3, 4) over 2 channels: mean of squares 12.5, so (3, 4) / sqrt(12.5 + eps).
  const auto cl = at::MemoryFormat::ChannelsLast;
  torch::Tensor one = torch::zeros({1, 2, 1, 1});
  one[0][0][0][0] = 3.0;
  one[0][1][0][0] = 4.0;
  torch::NoGradGuard no_grad;
  const torch::Tensor r = unit_rms_cpu(one.contiguous(cl), 0.5);
  EXPECT_NEAR(r[0][0][0][0].item<double>(), 3.0 / std::sqrt(13.0), 1e-6);
  EXPECT_NEAR(r[0][1][0][0].item<double>(), 4.0 / std::sqrt(13.0), 1e-6);
  // FlowNet's formulation (models/flownet.cpp) on 2 images x 64 channels, fp32 and bf16.
  torch::manual_seed(3);
  const torch::Tensor x = torch::randn({2, 64, 5, 7}).contiguous(cl);
  const torch::Tensor ref = x / (x.pow(2).mean(1, true) + 1e-6).sqrt();
  const torch::Tensor got = unit_rms_cpu(x, 1e-6);
  EXPECT_TRUE(got.is_contiguous(cl));
  EXPECT_LT((got - ref).abs().max().item<double>(), 1e-5);
  const torch::Tensor xb = x.to(torch::kBFloat16);
  const torch::Tensor refb =
      xb.to(torch::kFloat) / (xb.to(torch::kFloat).pow(2).mean(1, true) + 1e-6).sqrt();
  const torch::Tensor gotb = unit_rms_cpu(xb, 1e-6);
  EXPECT_EQ(gotb.scalar_type(), torch::kBFloat16);
  EXPECT_LT((gotb.to(torch::kFloat) - refb).abs().max().item<double>(), 2e-2);  // bf16 rounding
  EXPECT_FALSE(unit_rms_cpu_applies(x.contiguous()));  // NCHW: ATen's formulation
  EXPECT_THROW(unit_rms_cpu(x.contiguous(), 1e-6), c10::Error);
}

}  // namespace
}  // namespace airtrack::models
