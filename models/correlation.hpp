#pragma once
// The correlation layer's CPU kernel: FlowNet's cost volume (models/flownet.hpp) computed in one
// pass over the two feature maps. The ATen formulation (FlowNetImpl::cost_volume_aten: one
// product and one channel reduction per displacement) writes and reads a full feature map for
// each of the (2d + 1)^2 displacements; this kernel keeps each output row's inputs in cache and
// never materialises the products. It serves inference on the CPU; training (autograd), tracing
// (the exported graphs) and other devices use the ATen formulation, which it equals to float
// rounding (tests/models/flownet_test.cpp).
#include <cstdint>

#include <torch/types.h>

namespace airtrack::models {

/// cost[n, (dy + d) (2d + 1) + (dx + d), y, x] = sum over c of weight[c] prev[n, c, y, x]
/// cur[n, c, y + dy, x + dx] for |dx|, |dy| <= d, zero where (x + dx, y + dy) is outside cur.
/// `prev`, `cur`: [N, C, H, W] CPU tensors of one shape, any float dtype and memory format;
/// `weight`: C values. Returns fp32 [N, (2d + 1)^2, H, W], contiguous.
torch::Tensor correlation_cpu(const torch::Tensor& prev, const torch::Tensor& cur, std::int64_t d,
                              const torch::Tensor& weight);

}  // namespace airtrack::models
