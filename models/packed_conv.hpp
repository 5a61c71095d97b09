#pragma once
// A convolution with its ReLU fused in, for inference on the CPU: oneDNN's prepacked convolution
// (the mkldnn_prepacked::conv2d_prepack / conv2d_run operators of LibTorch, the ones
// torch.jit.freeze puts in a frozen graph) with its ReLU post-op, so that the ReLU costs no pass
// over the activation of its own, and the weights are reordered once instead of on every call.
//
// Why (bench/inference_bench --profile on the full-frame primary, bf16 + channels-last, BN
// folded): the convolutions take 685 of its 835 ms, the ReLUs and residual adds 106 ms (123
// and 84 calls, each one more full read and write of a map that can be 160 MB). With the conv's
// batch norm folded (models/batchnorm.hpp) a conv + BN + ReLU is one oneDNN primitive here; a
// residual block's add and ReLU after it take one pass (models/batchnorm_cpu.hpp's affine_act_cpu)
// instead of two.
//
// Used by FoldableBatchNorm2d::forward_conv once folded; training (autograd), tracing (the
// exported graphs keep ATen's conv2d) and other devices run conv->forward and ATen's ReLU, which
// this equals within the precision's rounding (tests/models/batchnorm_test.cpp).

#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include <ATen/core/ivalue.h>
#include <torch/nn/modules/conv.h>
#include <torch/types.h>

namespace airtrack::models {

/// Turns the fused path on (the default) or off for the process; off, forward_conv runs
/// conv->forward and ATen's ReLU (bench/inference_bench modes chain and chain_aten compare them).
void set_packed_conv_cpu_enabled(bool enabled);

/// How many primitives have been packed in this process (each cache miss packs one).
std::int64_t packed_conv_cpu_packs();

/// One conv's prepacked oneDNN primitives, one per input size it has seen (the chain sees one;
/// an evaluation at another resolution a second), repacked when the conv's weight or bias
/// changes (a new tensor or an in-place write). Safe to call from several threads.
class PackedConv {
 public:
  /// Whether run takes `x` for `conv`: the path on, no gradients recorded, not tracing, a 4-D
  /// channels-last CPU tensor of the weight's dtype (fp32 or bf16) and, under CPU autocast, of
  /// its dtype, zero padding given as numbers, a defined bias.
  static bool applies(const torch::nn::Conv2dImpl& conv, const torch::Tensor& x);

  /// conv(x), then relu when `relu`; channels-last, x's dtype. `x` must pass applies.
  torch::Tensor run(const torch::nn::Conv2dImpl& conv, const torch::Tensor& x, bool relu);

 private:
  struct Entry {
    std::vector<std::int64_t> input_sizes;
    bool relu = false;
    torch::Tensor weight, bias;  // aliases that keep the packed tensors' storage alive
    std::int64_t weight_version = 0, bias_version = 0;
    c10::IValue context;
  };
  std::mutex mutex_;
  std::vector<Entry> entries_;  // most recently packed last, at most kMaxEntries
  static constexpr std::size_t kMaxEntries = 4;
};

}  // namespace airtrack::models
