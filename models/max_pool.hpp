#pragma once
// The ResNet stem's 3x3 stride-2 max pool as a CPU kernel for inference. ATen 1.13 runs every
// CPU max_pool2d as max_pool2d_with_indices, which writes an int64 index per output that
// inference never reads and, in NCHW, does not vectorise: on FlowNet's stem ([1, 32, 640, 1024]
// of a 2048x1280 crop) that one op took 72-80 ms. This kernel writes the maxima only: a row
// pass (3 input rows, contiguous, vectorised) then the column pass; in channels-last the loop
// over channels is the vectorised one. Training (autograd), tracing (the exported graphs) and
// other devices keep torch::max_pool2d, which it equals exactly (tests/models/max_pool_test.cpp).

#include <torch/types.h>

namespace airtrack::models {

/// torch::max_pool2d(x, 3, 2, 1) (floor mode, NaN propagated) of a [N, C, H, W] CPU tensor, fp32
/// or bf16, in its memory format (contiguous or channels-last; others are made contiguous).
torch::Tensor max_pool3x3s2_cpu(const torch::Tensor& x);

/// The stem's pool: the kernel on the CPU without gradients and not tracing, for fp32 and bf16;
/// torch::max_pool2d(x, 3, 2, 1) otherwise.
torch::Tensor stem_max_pool(const torch::Tensor& x);

}  // namespace airtrack::models
