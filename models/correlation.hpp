#pragma once
// The correlation layer's CPU kernel: FlowNet's cost volume (models/flownet.hpp) computed in one
// pass over the two feature maps, and the soft-argmax that reads it. The ATen formulation
// (FlowNetImpl::cost_volume_aten: one product and one channel reduction per displacement)
// writes and reads a full feature map for each of the (2d + 1)^2 displacements; this kernel
// keeps each output row's inputs in cache, never materialises the products, reads and writes
// channels-last and bf16 maps as they are, and takes the softmax over the displacements while
// a row's costs are still in cache. It serves inference on the CPU; training (autograd),
// tracing (the exported graphs) and other devices use the ATen formulation, which it equals to
// float rounding (tests/models/flownet_test.cpp).
#include <cstdint>

#include <torch/types.h>

namespace airtrack::models {

struct Correlation {
  torch::Tensor cost;      ///< [N, K, H, W], K = (2d + 1)^2: prev's dtype and memory format
  torch::Tensor expected;  ///< [N, M, H, W] fp32 (with `values`), else undefined
};

/// cost[n, (dy + d) (2d + 1) + (dx + d), y, x] = sum over c of weight[c] prev[n, c, y, x]
/// cur[n, c, y + dy, x + dx] for |dx|, |dy| <= d, zero where (x + dx, y + dy) is outside cur,
/// computed in fp32 and stored in prev's dtype and memory format.
/// With `values` ([M, K]): expected[n, m, y, x] = sum over k of softmax_k(temperature
/// cost[n, :, y, x]) values[m, k] (the soft-argmax: values = the displacements), from the fp32
/// costs. `prev`, `cur`: [N, C, H, W] CPU tensors of one shape, fp32 or bf16, any memory format;
/// `weight`: C values; temperature > 0.
Correlation correlation_cpu(const torch::Tensor& prev, const torch::Tensor& cur, std::int64_t d,
                            const torch::Tensor& weight, const torch::Tensor& values = {},
                            double temperature = 1.0);

}  // namespace airtrack::models
