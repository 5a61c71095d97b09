#pragma once
// Training-mode batch norm on the CPU with what follows it in a residual block fused in:
// y = relu(batch_norm(x) + residual), forward and backward, for channels-last fp32 and bf16
// activations (the trainer's default on a CPU with native bf16).
//
// Why (bench/detector.sh; the profile in models/README.md): in HRNet's training step ATen 1.13's
// batch norm, ReLU and residual adds take about as long as the convolutions. Its channels-last
// batch norm vectorises over the channels, which HRNet's narrow branches (18 and 36 channels)
// fill badly, and every ReLU and add is one more full pass over the activation in each
// direction. Here a channels-last tensor is a [rows, C] matrix read as flat runs of
// lcm(C, 16) values, so every loop runs at full vector width whatever C is; statistics take
// one pass (shifted sums), the affine map, residual and ReLU a second, and backward two.
//
// It equals torch::batch_norm(training=true) followed by the add and torch::relu (outputs,
// gradients and running statistics, tests/models/batchnorm_cpu_test.cpp) within float
// rounding: the statistics are accumulated in float per block of rows and in double across
// blocks, the mean and variance in double.

#include <torch/types.h>

namespace airtrack::models {

/// Turns the kernel on (the default) or off for the process: off, FoldableBatchNorm2d runs the
/// ATen operators everywhere (benchmarks compare the two: bench/detector_bench --aten-batch-norm).
void set_batch_norm_act_cpu_enabled(bool enabled);

/// Whether the kernel is on and takes these: a 4-D channels-last CPU tensor `x`, fp32 or bf16;
/// fp32 weight, bias, running mean and variance of x's channels; `residual` undefined or of x's
/// sizes, dtype and memory format; not tracing (traced graphs keep the ATen operators).
bool batch_norm_act_cpu_applies(const torch::Tensor& x, const torch::Tensor& residual,
                                const torch::Tensor& weight, const torch::Tensor& bias,
                                const torch::Tensor& running_mean,
                                const torch::Tensor& running_var);

/// relu(batch_norm(x) + residual) in training mode (batch statistics), the ReLU when `relu`,
/// the add when `residual` is defined; updates running_mean and running_var in place as
/// torch::batch_norm does (momentum `momentum`, unbiased variance). Differentiable in x, weight,
/// bias and residual. The inputs must pass batch_norm_act_cpu_applies.
torch::Tensor batch_norm_act_cpu(const torch::Tensor& x, const torch::Tensor& weight,
                                 const torch::Tensor& bias, const torch::Tensor& residual,
                                 const torch::Tensor& running_mean,
                                 const torch::Tensor& running_var, double momentum, double eps,
                                 bool relu);

/// Whether affine_act_cpu takes these: the kernel on, no gradients recorded, not tracing, and `x`,
/// `residual` as batch_norm_act_cpu_applies.
bool affine_act_cpu_applies(const torch::Tensor& x, const torch::Tensor& residual);

/// relu(x scale + shift + residual) per channel in one pass, without gradients: batch norm in
/// eval mode (scale, shift from the running statistics) with the block's add (when `residual` is
/// defined) and ReLU (when `relu`). `scale`, `shift`: [C] fp32.
torch::Tensor affine_act_cpu(const torch::Tensor& x, const torch::Tensor& scale,
                             const torch::Tensor& shift, const torch::Tensor& residual, bool relu);

}  // namespace airtrack::models
