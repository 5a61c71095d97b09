#include "models/resnet.hpp"

#include <string>

#include <torch/nn/functional.h>
#include <torch/nn/init.h>

#include "models/cpu_kernels.hpp"

namespace airtrack::models {

namespace nn = torch::nn;

BasicBlockImpl::BasicBlockImpl(const BasicBlockOptions& o) : options(o) {
  conv1 =
      register_module("conv1", nn::Conv2d(nn::Conv2dOptions(o.in_channels(), o.out_channels(), 3)
                                              .stride(o.stride())
                                              .padding(1)
                                              .bias(false)));
  bn1 = register_module("bn1", FoldableBatchNorm2d(o.out_channels()));
  conv2 = register_module(
      "conv2",
      nn::Conv2d(nn::Conv2dOptions(o.out_channels(), o.out_channels(), 3).padding(1).bias(false)));
  bn2 = register_module("bn2", FoldableBatchNorm2d(o.out_channels()));
  if (o.stride() != 1 || o.in_channels() != o.out_channels()) {
    downsample = register_module(
        "downsample",
        nn::Sequential(nn::Conv2d(nn::Conv2dOptions(o.in_channels(), o.out_channels(), 1)
                                      .stride(o.stride())
                                      .bias(false)),
                       FoldableBatchNorm2d(o.out_channels())));
  }
}

torch::Tensor BasicBlockImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = bn1->forward_conv(*conv1, x);
  return bn2->forward_conv(*conv2, y, downsample ? forward_sequential(downsample, x) : x);
}

nn::Sequential resnet_stage(std::int64_t in, std::int64_t out, std::int64_t blocks,
                            std::int64_t stride) {
  nn::Sequential stage;
  for (std::int64_t b = 0; b < blocks; ++b)
    stage->push_back(BasicBlock(BasicBlockOptions(b == 0 ? in : out, out, b == 0 ? stride : 1)));
  return stage;
}

ResNetImpl::ResNetImpl(const ResNetOptions& o) : options(o) {
  TORCH_CHECK(!o.blocks.empty() && o.blocks.size() == o.widths.size(), "ResNet: blocks (",
              o.blocks.size(), " stages) and widths (", o.widths.size(),
              " stages) must be non-empty and of one length");
  conv1 = register_module(
      "conv1",
      nn::Conv2d(
          nn::Conv2dOptions(o.in_channels, o.stem_channels, 7).stride(2).padding(3).bias(false)));
  bn1 = register_module("bn1", FoldableBatchNorm2d(o.stem_channels));
  std::int64_t in = o.stem_channels;
  for (std::size_t s = 0; s < o.blocks.size(); ++s) {
    layers.push_back(register_module("layer" + std::to_string(s + 1),
                                     resnet_stage(in, o.widths[s], o.blocks[s], s > 0 ? 2 : 1)));
    in = o.widths[s];
  }
  // Kaiming init for convs, BN weight 1 / bias 0 (as torchvision).
  for (auto& m : modules(/*include_self=*/false)) {
    if (auto* c = m->as<nn::Conv2d>())
      nn::init::kaiming_normal_(c->weight, 0.0, torch::kFanOut, torch::kReLU);
  }
}

torch::Tensor ResNetImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = stem_max_pool(bn1->forward_conv(*conv1, x));
  for (auto& stage : layers) y = stage->forward(y);
  return y;
}

}  // namespace airtrack::models
