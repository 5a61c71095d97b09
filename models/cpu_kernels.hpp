#pragma once
// CPU kernels for inference where ATen 1.13's operators do far more work than the answer needs
// (each measured by bench/flownet_bench on FlowNet's 2048x1280 crop; training (autograd),
// tracing (the exported graphs) and other devices keep the ATen operators, which these equal:
// tests/models/cpu_kernels_test.cpp):
// - the ResNet stem's 3x3 stride-2 max pool: ATen runs every CPU max_pool2d as
//   max_pool2d_with_indices, which writes an int64 index per output that inference never reads
//   and, in NCHW, does not vectorise (65-77 ms on FlowNet's stem, [1, 32, 640, 1024]; 6 ms here).
//   A row pass over 3 input rows (contiguous, vectorised), then the column pass.
// - the box mean of local contrast normalisation (FlowNet's input_norm "local", a 31x31 window):
//   avg_pool2d costs O(k) per pixel and, on a one-channel frame, runs on one thread; running
//   sums cost O(1) per pixel, in double, rows in parallel then column blocks in parallel.
// - FlowNet's unit-RMS matching features, f / sqrt(mean over channels of f^2 + eps): in ATen
//   five operators (two of them 1x1 convolutions to and from one channel) over the whole map;
//   here one pass per pixel over its channels (channels-last).
// (models/correlation.hpp is another: the cost volume.)

#include <cstdint>

#include <torch/types.h>

namespace airtrack::models {

/// torch::max_pool2d(x, 3, 2, 1) (floor mode, NaN propagated) of a [N, C, H, W] CPU tensor, fp32
/// or bf16, in its memory format (contiguous or channels-last; others are made contiguous).
torch::Tensor max_pool3x3s2_cpu(const torch::Tensor& x);

/// The stem's pool: the kernel on the CPU without gradients and not tracing, for fp32 and bf16;
/// torch::max_pool2d(x, 3, 2, 1) otherwise.
torch::Tensor stem_max_pool(const torch::Tensor& x);

/// The mean over the k x k window centred on each pixel of a [N, C, H, W] fp32 CPU tensor, the
/// divisor the number of window pixels inside the image (avg_pool2d with padding k / 2 and
/// count_include_pad false, separable); `k` odd. Contiguous fp32 out.
torch::Tensor box_mean_cpu(const torch::Tensor& x, std::int64_t k);

/// x[n, c, y, x] / sqrt(mean over c of x[n, :, y, x]^2 + eps) of a channels-last [N, C, H, W]
/// CPU tensor, fp32 or bf16 (the sums in fp32), in its dtype and layout.
torch::Tensor unit_rms_cpu(const torch::Tensor& x, double eps);
/// Whether unit_rms_cpu takes `x` (and inference: no gradients, not tracing).
bool unit_rms_cpu_applies(const torch::Tensor& x);

}  // namespace airtrack::models
