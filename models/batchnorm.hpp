#pragma once
// Batch norm that can be folded into the convolution before it, for inference.
//
// In eval mode a BatchNorm2d after a bias-free conv is a per-channel affine map of the conv's
// output, so it can be merged into the conv: W' = W * s, b' = b * s + (beta - mean * s) with
// s = gamma / sqrt(var + eps). Folding removes one full read and write of every activation the
// network makes (the fused conv adds the bias in its own output pass), which is what
// torch.jit.freeze / optimize_for_inference do to a TorchScript graph in Python. Here the eager
// C++ modules are folded in place, so they keep taking any input size without tracing.
//
// The networks (models/hrnet, models/resnet) use FoldableBatchNorm2d wherever they use batch
// norm; it behaves as torch::nn::BatchNorm2d (same parameters, buffers, checkpoint keys and
// training behaviour) and its forward is the identity once folded. In training on the CPU it runs
// the fused kernel of models/batchnorm_cpu.hpp, with the block's ReLU and residual add when the
// network calls forward_relu. fold_batchnorm finds each one's
// conv by the torchvision naming those networks follow: `bnK` after the sibling `convK`, and entry
// `i` of a Sequential after entry `i - 1`.

#include <cstdint>
#include <memory>
#include <ostream>

#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/options/batchnorm.h>
#include <torch/nn/pimpl.h>

namespace airtrack::models {

class PackedConv;

/// torch::nn::BatchNorm2d's parameters, buffers, options and forward (training and eval), plus
/// folding. (A subclass of torch::nn::BatchNorm2dImpl does not link against LibTorch 1.13: its
/// base's pretty_print is not exported.)
class FoldableBatchNorm2dImpl : public torch::nn::Cloneable<FoldableBatchNorm2dImpl> {
 public:
  explicit FoldableBatchNorm2dImpl(std::int64_t num_features)
      : FoldableBatchNorm2dImpl(torch::nn::BatchNormOptions(num_features)) {}
  explicit FoldableBatchNorm2dImpl(const torch::nn::BatchNormOptions& options);

  void reset() override;
  void reset_running_stats();
  void reset_parameters();
  void pretty_print(std::ostream& stream) const override;

  /// [N, C, H, W] -> normalised, as torch::nn::BatchNorm2d; `x` itself once folded.
  torch::Tensor forward(const torch::Tensor& x);

  /// relu(forward(x) + residual) (no add when `residual` is undefined): what ends most residual
  /// blocks. On the CPU (channels-last fp32 or bf16) one fused kernel, in training and, unfolded,
  /// in eval mode without gradients (models/batchnorm_cpu.hpp); otherwise the ATen operators.
  torch::Tensor forward_relu(const torch::Tensor& x, const torch::Tensor& residual = {});

  /// forward_relu(conv(x), residual) when `relu`, else forward(conv(x)) (+ residual): this layer
  /// after the conv it normalises. Once folded, on the CPU at inference (PackedConv::applies), the
  /// conv runs as one prepacked oneDNN primitive with the ReLU fused in (models/packed_conv.hpp),
  /// the residual's add and ReLU in one pass after it.
  torch::Tensor forward_conv(torch::nn::Conv2dImpl& conv, const torch::Tensor& x,
                             const torch::Tensor& residual = {}, bool relu = true);

  /// Merges this layer's eval-mode transform into `conv` (whose output it normalises) and
  /// turns this layer into the identity. The conv's weight keeps its memory format; its bias
  /// becomes defined. A usage Error in training mode, when already folded, or when the channel
  /// counts differ.
  void fold_into(torch::nn::Conv2dImpl& conv);

  bool folded() const { return folded_; }

  torch::nn::BatchNormOptions options;
  torch::Tensor weight, bias;                                    ///< affine parameters
  torch::Tensor running_mean, running_var, num_batches_tracked;  ///< buffers

 private:
  torch::Tensor normalise(const torch::Tensor& x, const torch::Tensor& residual, bool relu);

  bool folded_ = false;
  std::shared_ptr<PackedConv> packed_;  // forward_conv's primitives once folded (reset: none)
};
TORCH_MODULE(FoldableBatchNorm2d);

/// seq->forward(x), where a Sequential(conv, FoldableBatchNorm2d[, ReLU]) runs as the batch
/// norm's forward_conv (the networks' conv_bn steps and downsample branches).
torch::Tensor forward_sequential(torch::nn::Sequential& seq, const torch::Tensor& x);

/// Folds every FoldableBatchNorm2d of `module` (in eval mode) into its conv; returns how many.
/// For an inference-only copy of a network: afterwards it can no longer be trained, and its
/// folded conv biases are not parameters (fold after moving it to its device). A usage Error
/// naming the layer when a batch norm has no conv by the naming rule above.
int fold_batchnorm(torch::nn::Module& module);

}  // namespace airtrack::models
