// The stem's max-pool kernel: a 3x3 by hand, and equal to torch::max_pool2d(x, 3, 2, 1) for
// both memory formats and dtypes, odd sizes, NaNs, and the autograd path left to ATen.
#include "models/max_pool.hpp"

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

}  // namespace
}  // namespace airtrack::models
