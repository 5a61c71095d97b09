#pragma once
// ResNet trunks built from BasicBlocks (He et al. 2016): ResNet-34 for frame alignment (paper
// III-A), ResNet-18 for the secondary classifier (paper III-D). Registered names follow
// torchvision (`conv1`, `bn1`, `layer1.0.conv1`, ..., `downsample.0/1`), so they are stable
// checkpoint keys and torchvision weights map onto them one to one.

#include <cstdint>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include "core/config.hpp"
#include "models/batchnorm.hpp"

namespace airtrack::models {

struct BasicBlockOptions {
  BasicBlockOptions(std::int64_t in_channels, std::int64_t out_channels, std::int64_t stride = 1)
      : in_channels_(in_channels), out_channels_(out_channels), stride_(stride) {}
  TORCH_ARG(std::int64_t, in_channels);
  TORCH_ARG(std::int64_t, out_channels);
  TORCH_ARG(std::int64_t, stride);
};

/// Two 3x3 conv + BN, identity shortcut (1x1 conv + BN when the shape changes), ReLU after the
/// sum. [N, in, H, W] -> [N, out, H/stride, W/stride].
class BasicBlockImpl : public torch::nn::Module {
 public:
  explicit BasicBlockImpl(const BasicBlockOptions& options);
  torch::Tensor forward(const torch::Tensor& x);

  BasicBlockOptions options;
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  FoldableBatchNorm2d bn1{nullptr}, bn2{nullptr};
  torch::nn::Sequential downsample{nullptr};  ///< empty holder for the identity shortcut
};
TORCH_MODULE(BasicBlock);

/// A ResNet stage: `blocks` BasicBlocks from `in` to `out` channels, the first at `stride`
/// (torchvision's `layerK`; default PyTorch init, the trunk re-initialises it).
torch::nn::Sequential resnet_stage(std::int64_t in, std::int64_t out, std::int64_t blocks,
                                   std::int64_t stride);

/// A ResNet trunk's shape. ResNet-34: blocks {3, 4, 6, 3}; ResNet-18: {2, 2, 2, 2}; widths
/// {64, 128, 256, 512} (a smaller `widths` gives a narrow network for CPU smoke runs).
struct ResNetOptions {
  std::int64_t in_channels = 3;
  std::vector<std::int64_t> blocks = {3, 4, 6, 3};
  std::vector<std::int64_t> widths = {64, 128, 256, 512};
  std::int64_t stem_channels = 64;

  template <class V>
  void fields(V& v) {
    v("in_channels", in_channels, config::in_range<std::int64_t>(1, 64));
    v("blocks", blocks, config::in_range<std::int64_t>(1, 64));
    v("widths", widths, config::in_range<std::int64_t>(1, 4096));
    v("stem_channels", stem_channels, config::in_range<std::int64_t>(1, 4096));
  }
};

/// Stem (7x7/2 conv, BN, ReLU, 3x3/2 max-pool) then one stage per entry of `blocks`, the first
/// at stride 1, the others at stride 2. With four stages the output stride is 32:
/// [N, in_channels, H, W] -> [N, widths.back(), ceil(H/32), ceil(W/32)].
class ResNetImpl : public torch::nn::Module {
 public:
  explicit ResNetImpl(const ResNetOptions& options);
  torch::Tensor forward(const torch::Tensor& x);
  std::int64_t out_channels() const { return options.widths.back(); }

  ResNetOptions options;
  torch::nn::Conv2d conv1{nullptr};
  FoldableBatchNorm2d bn1{nullptr};
  std::vector<torch::nn::Sequential> layers;  ///< registered as layer1, layer2, ...
};
TORCH_MODULE(ResNet);

}  // namespace airtrack::models
