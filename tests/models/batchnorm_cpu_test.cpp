// The fused training batch norm (models/batchnorm_cpu.hpp): a 4-value case by hand; equal to
// torch::batch_norm(training) + add + torch::relu in outputs, all four gradients and the running
// statistics for channel counts that fill the vector lanes badly (3, 18), evenly (64) and rows
// that leave a tail after the last full run; bf16 against the fp32 reference of the same values;
// far-from-zero means (the shifted sums); which inputs it takes; the inference pass
// (affine_act_cpu); FoldableBatchNorm2d's use of both, folded or not.
#include "models/batchnorm_cpu.hpp"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>
#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/torch.h>

#include "models/batchnorm.hpp"

namespace airtrack::models {
namespace {

constexpr auto kCl = c10::MemoryFormat::ChannelsLast;

struct Outputs {
  torch::Tensor y, dx, dw, db, dres, running_mean, running_var;
};

/// One forward and backward (upstream gradient `dy`) of the fused kernel or of the ATen ops.
Outputs run(bool fused, const torch::Tensor& x0, const torch::Tensor& res0, const torch::Tensor& w0,
            const torch::Tensor& b0, const torch::Tensor& dy, bool relu, double momentum = 0.1) {
  torch::Tensor x = x0.detach().clone().requires_grad_(true);
  torch::Tensor w = w0.detach().clone().requires_grad_(true);
  torch::Tensor b = b0.detach().clone().requires_grad_(true);
  torch::Tensor res;
  if (res0.defined()) res = res0.detach().clone().requires_grad_(true);
  Outputs o;
  o.running_mean = torch::zeros({x0.size(1)});
  o.running_var = torch::ones({x0.size(1)});
  if (fused) {
    o.y = batch_norm_act_cpu(x, w, b, res, o.running_mean, o.running_var, momentum, 1e-5, relu);
  } else {
    o.y = torch::batch_norm(x, w, b, o.running_mean, o.running_var, true, momentum, 1e-5, false);
    if (res.defined()) o.y = o.y + res;
    if (relu) o.y = torch::relu(o.y);
  }
  o.y.backward(dy);
  o.dx = x.grad();
  o.dw = w.grad();
  o.db = b.grad();
  if (res.defined()) o.dres = res.grad();
  return o;
}

/// max |a - b| / max(1, max |b|).
double rel_err(const torch::Tensor& a, const torch::Tensor& b) {
  const torch::Tensor bd = b.to(torch::kDouble);
  const double scale = std::max(1.0, bd.abs().max().item<double>());
  return (a.to(torch::kDouble) - bd).abs().max().item<double>() / scale;
}

TEST(BatchNormCpu, FourValuesByHand) {
  // One channel, values 1 2 3 6: mean 3, biased variance (4 + 1 + 0 + 9) / 4 = 3.5, unbiased
  // 14 / 3. y = relu((x - 3) / sqrt(3.5 + 1e-5)) = 0 0 0 1.603567.
  const torch::Tensor x =
      torch::tensor({1.0f, 2.0f, 3.0f, 6.0f}).reshape({2, 1, 1, 2}).contiguous(kCl);
  const torch::Tensor w = torch::ones({1}), b = torch::zeros({1});
  const Outputs o = run(true, x, {}, w, b, torch::ones({2, 1, 1, 2}).contiguous(kCl), true);
  const std::vector<float> want{0.0f, 0.0f, 0.0f, 3.0f / std::sqrt(3.5f + 1e-5f)};
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(o.y.flatten()[i].item<float>(), want[i], 1e-6) << i;
  EXPECT_NEAR(o.running_mean.item<float>(), 0.1 * 3.0, 1e-6);
  EXPECT_NEAR(o.running_var.item<float>(), 0.9 + 0.1 * 14.0 / 3.0, 1e-6);
  // Only the last value passes the ReLU: db = 1, dw = xhat of it = 1.603567; dx = w invstd (g -
  // mean g - xhat mean(g xhat)) with g = 0 0 0 1, xhat = -2 -1 0 3 (/ sqrt 3.5).
  EXPECT_NEAR(o.db.item<float>(), 1.0, 1e-6);
  EXPECT_NEAR(o.dw.item<float>(), want[3], 1e-5);
  const double s = std::sqrt(3.5 + 1e-5);
  const double gx = 3.0 / s;  // mean(g xhat) * 4
  for (int i = 0; i < 4; ++i) {
    const double xhat = (std::vector<double>{-2, -1, 0, 3}[i]) / s;
    const double g = i == 3 ? 1.0 : 0.0;
    EXPECT_NEAR(o.dx.flatten()[i].item<float>(), (g - 0.25 - xhat * gx / 4.0) / s, 1e-6) << i;
  }
}

TEST(BatchNormCpu, EqualsAtenInFp32) {
  torch::manual_seed(7);
  // (N, C, H, W): C 3 and 18 leave a run length of 48 and 144 values (lcm with 16); 2x18x3x5 has
  // 30 rows = 3 full runs of 8 rows and a tail of 6; 64 channels fill the lanes evenly.
  for (const auto& shape : {std::vector<std::int64_t>{2, 18, 3, 5},
                            {4, 18, 16, 16},
                            {2, 3, 7, 9},
                            {3, 64, 10, 6},
                            {1, 1, 1, 2}})
    for (const bool relu : {false, true})
      for (const bool residual : {false, true}) {
        const std::int64_t c = shape[1];
        const torch::Tensor x = (torch::randn(shape) * 2 + 0.5).contiguous(kCl);
        const torch::Tensor res = residual ? torch::randn(shape).contiguous(kCl) : torch::Tensor();
        const torch::Tensor w = torch::rand({c}) + 0.5, b = torch::randn({c});
        const torch::Tensor dy = torch::randn(shape).contiguous(kCl);
        const Outputs got = run(true, x, res, w, b, dy, relu);
        const Outputs want = run(false, x, res, w, b, dy, relu);
        SCOPED_TRACE(::testing::Message() << shape << " relu " << relu << " residual " << residual);
        EXPECT_TRUE(got.y.is_contiguous(kCl));
        EXPECT_LT(rel_err(got.y, want.y), 1e-5);
        EXPECT_LT(rel_err(got.dx, want.dx), 1e-4);
        EXPECT_LT(rel_err(got.dw, want.dw), 1e-4);
        EXPECT_LT(rel_err(got.db, want.db), 1e-4);
        if (residual) {
          EXPECT_LT(rel_err(got.dres, want.dres), 1e-6);
        }
        EXPECT_LT(rel_err(got.running_mean, want.running_mean), 1e-6);
        EXPECT_LT(rel_err(got.running_var, want.running_var), 1e-5);
      }
}

TEST(BatchNormCpu, FarFromZeroMeansKeepTheirVariance) {
  // Mean 1000, standard deviation 0.01: E[x^2] - E[x]^2 in float would lose every digit; the sums
  // shifted by the first row keep them.
  torch::manual_seed(8);
  const torch::Tensor x = (torch::randn({8, 18, 8, 8}, torch::kDouble) * 0.01 + 1000.0);
  const torch::Tensor xf = x.to(torch::kFloat).contiguous(kCl);
  const torch::Tensor w = torch::ones({18}), b = torch::zeros({18});
  const Outputs got = run(true, xf, {}, w, b, torch::ones_like(xf), false, 1.0);
  const torch::Tensor var = xf.to(torch::kDouble).var({0, 2, 3}, /*unbiased=*/true);
  EXPECT_LT(((got.running_var.to(torch::kDouble) - var).abs() / var).max().item<double>(), 1e-3);
  EXPECT_LT(got.y.abs().max().item<float>(), 6.0f);  // normalised: a few standard deviations
}

TEST(BatchNormCpu, Bf16EqualsTheFp32ReferenceOfItsValues) {
  torch::manual_seed(9);
  const std::vector<std::int64_t> shape{4, 36, 9, 11};
  const torch::Tensor x = torch::randn(shape).to(torch::kBFloat16).contiguous(kCl);
  const torch::Tensor res = torch::randn(shape).to(torch::kBFloat16).contiguous(kCl);
  const torch::Tensor dy = torch::randn(shape).to(torch::kBFloat16).contiguous(kCl);
  const torch::Tensor w = torch::rand({36}) + 0.5, b = torch::randn({36});
  const Outputs got = run(true, x, res, w, b, dy, true);
  const Outputs want =
      run(false, x.to(torch::kFloat), res.to(torch::kFloat), w, b, dy.to(torch::kFloat), true);
  EXPECT_EQ(got.y.scalar_type(), torch::kBFloat16);
  EXPECT_EQ(got.dx.scalar_type(), torch::kBFloat16);
  EXPECT_EQ(got.dw.scalar_type(), torch::kFloat);
  // bf16 keeps 8 bits: outputs within a rounding (2^-8 relative) of the reference.
  EXPECT_LT(rel_err(got.y, want.y), 1.0 / 128);
  EXPECT_LT(rel_err(got.dx, want.dx), 1.0 / 64);
  EXPECT_LT(rel_err(got.dres, want.dres), 1e-6);  // the masked upstream gradient, exact
  EXPECT_LT(rel_err(got.dw, want.dw), 1e-4);      // sums in float of exact bf16 values
  EXPECT_LT(rel_err(got.db, want.db), 1e-4);
}

TEST(BatchNormCpu, TakesChannelsLastFp32AndBf16Only) {
  const torch::Tensor w = torch::ones({4}), b = torch::zeros({4});
  const torch::Tensor rm = torch::zeros({4}), rv = torch::ones({4});
  const torch::Tensor cl = torch::randn({2, 4, 3, 3}).contiguous(kCl);
  EXPECT_TRUE(batch_norm_act_cpu_applies(cl, {}, w, b, rm, rv));
  EXPECT_TRUE(batch_norm_act_cpu_applies(cl.to(torch::kBFloat16), {}, w, b, rm, rv));
  EXPECT_TRUE(batch_norm_act_cpu_applies(cl, torch::zeros_like(cl), w, b, rm, rv));
  EXPECT_FALSE(batch_norm_act_cpu_applies(cl.contiguous(), {}, w, b, rm, rv));  // NCHW: ATen's
  EXPECT_FALSE(batch_norm_act_cpu_applies(cl.to(torch::kDouble), {}, w, b, rm, rv));
  EXPECT_FALSE(batch_norm_act_cpu_applies(cl, torch::zeros({2, 4, 3, 3}), w, b, rm, rv));
  EXPECT_FALSE(batch_norm_act_cpu_applies(cl, {}, torch::Tensor(), b, rm, rv));
  EXPECT_FALSE(batch_norm_act_cpu_applies(cl, {}, w, b, torch::Tensor(), rv));
  EXPECT_FALSE(batch_norm_act_cpu_applies(cl, {}, torch::ones({3}), b, rm, rv));
  EXPECT_THROW(batch_norm_act_cpu(cl.contiguous(), w, b, {}, rm, rv, 0.1, 1e-5, true), c10::Error);
  // One value per channel: no variance to normalise by, as torch::batch_norm refuses.
  const torch::Tensor one = torch::randn({1, 4, 1, 1}).contiguous(kCl);
  EXPECT_THROW(batch_norm_act_cpu(one, w, b, {}, rm, rv, 0.1, 1e-5, true), c10::Error);
}

TEST(BatchNormCpu, AffineActEqualsTheAtenOpsWithoutGradients) {
  torch::manual_seed(11);
  torch::NoGradGuard no_grad;
  const torch::Tensor scale = torch::rand({18}) + 0.5, shift = torch::randn({18});
  for (const auto dtype : {torch::kFloat, torch::kBFloat16})
    for (const bool relu : {false, true}) {
      const torch::Tensor x = torch::randn({2, 18, 5, 7}).to(dtype).contiguous(kCl);
      const torch::Tensor res = torch::randn({2, 18, 5, 7}).to(dtype).contiguous(kCl);
      torch::Tensor want = x.to(torch::kFloat) * scale.view({1, -1, 1, 1}) +
                           shift.view({1, -1, 1, 1}) + res.to(torch::kFloat);
      if (relu) want = torch::relu(want);
      const torch::Tensor got = affine_act_cpu(x, scale, shift, res, relu);
      EXPECT_EQ(got.scalar_type(), dtype);
      EXPECT_TRUE(got.is_contiguous(kCl));
      EXPECT_LT(rel_err(got, want), dtype == torch::kFloat ? 1e-6 : 1.0 / 128) << dtype << relu;
    }
  const torch::Tensor x = torch::randn({1, 18, 2, 2}).contiguous(kCl);
  EXPECT_TRUE(affine_act_cpu_applies(x, {}));
  torch::AutoGradMode grad(true);  // inference only: with gradients, ATen's operators
  EXPECT_FALSE(affine_act_cpu_applies(x, {}));
}

TEST(BatchNormCpu, FoldableBatchNormUsesItOnTheCpu) {
  torch::manual_seed(10);
  FoldableBatchNorm2d fused(18), plain(18);
  torch::NoGradGuard no_grad;
  fused->weight.uniform_(0.5, 1.5);
  fused->bias.normal_();
  plain->weight.copy_(fused->weight);
  plain->bias.copy_(fused->bias);
  const torch::Tensor x = torch::randn({2, 18, 6, 6}).contiguous(kCl);
  const torch::Tensor res = torch::randn({2, 18, 6, 6}).contiguous(kCl);
  // The NCHW copy takes the ATen path: the same numbers, two code paths.
  const torch::Tensor y = fused->forward_relu(x, res);
  const torch::Tensor want = plain->forward_relu(x.contiguous(), res.contiguous());
  EXPECT_LT(rel_err(y, want), 1e-5);
  EXPECT_LT(rel_err(fused->running_var, plain->running_var), 1e-6);
  EXPECT_EQ(fused->num_batches_tracked.item<std::int64_t>(), 1);
  fused->eval();
  plain->eval();
  EXPECT_LT(
      rel_err(fused->forward_relu(x, res), plain->forward_relu(x.contiguous(), res.contiguous())),
      1e-6);
  EXPECT_LT(rel_err(fused->forward(x), plain->forward(x.contiguous())), 1e-6);
  // Folded into a conv: the conv's output, the add and the ReLU.
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(18, 18, 1).bias(false));
  torch::nn::Conv2d conv_plain(torch::nn::Conv2dOptions(18, 18, 1).bias(false));
  conv_plain->weight.copy_(conv->weight);
  conv->weight.set_data(conv->weight.contiguous(kCl));
  fused->fold_into(*conv);
  plain->fold_into(*conv_plain);
  EXPECT_LT(rel_err(fused->forward_relu(conv(x), res),
                    plain->forward_relu(conv_plain(x.contiguous()), res.contiguous())),
            1e-5);
}

}  // namespace
}  // namespace airtrack::models
