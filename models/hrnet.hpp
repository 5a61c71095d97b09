#pragma once
// HRNet backbone (Wang et al., "Deep High-Resolution Representation Learning for Visual
// Recognition", TPAMI 2020): the trunk of both cascaded detectors (paper III-B and IV-B). Parallel
// branches at strides 4, 8, 16, 32 are kept through the network and repeatedly fused, so the
// stride-8 detection head sees high-resolution detail with low-resolution context, which tiny,
// far-away aircraft need.
//
// Presets (the official HRNet-Image-Classification configs; `modules`, block, blocks per branch,
// channels per branch):
//   w18_small_v2 (primary default): stem 64
//     stage1 {1, bottleneck, [2], [64]}       stage2 {1, basic, [2,2], [18,36]}
//     stage3 {3, basic, [2,2,2], [18,36,72]}  stage4 {2, basic, [2,2,2,2], [18,36,72,144]}
//   w18: stem 64
//     stage1 {1, bottleneck, [4], [64]}       stage2 {1, basic, [4,4], [18,36]}
//     stage3 {4, basic, [4,4,4], [18,36,72]}  stage4 {3, basic, [4,4,4,4], [18,36,72,144]}
//   w32: w18 with channels [32,64,128,256] (stage 1 keeps [64]).
//   tiny (CPU smoke tests; trains in seconds on 128x128 crops): stem 16
//     stage1 {1, bottleneck, [1], [8]} (32 channels out)  stage2 {1, basic, [1,1], [8,16]}
//     stage3 {1, basic, [1,1,1], [8,16,32]}  (3 branches: strides 4, 8, 16)
//   custom: `stages` as given.
//
// Checkpoint keys are the official registered names, so ImageNet weights map one to one (except
// conv1.weight, whose input channels differ: 2 here, 3 there):
//   conv1, bn1, conv2, bn2                         the stem
//   layer1.<b>.{conv1..3,bn1..3,downsample.{0,1}}  stage 1
//   transition<s>.<i>.{0,1}                        existing branch i, channels change (conv, BN)
//   transition<s>.<i>.0.{0,1}                      new branch i from the last one (conv, BN)
//   stage<s+1>.<m>.branches.<i>.<b>.*              blocks of branch i in module m
//   stage<s+1>.<m>.fuse_layers.<i>.<j>.{0,1}       j > i: 1x1 conv, BN (then nearest upsampling)
//   stage<s+1>.<m>.fuse_layers.<i>.<j>.<k>.{0,1}   j < i: k-th 3x3 stride-2 conv, BN
// The official classifier's incre/downsamp/final/classifier layers are not part of the backbone.

#include <cstdint>
#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/moduledict.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include "core/config.hpp"
#include "models/batchnorm.hpp"

namespace airtrack::models {

/// A chain of conv + BN (+ ReLU) steps applied in order; empty = identity. (A Sequential cannot
/// hold Sequentials in LibTorch, so the fuse and transition paths keep their steps here and
/// register them for the checkpoint keys separately.)
using Steps = std::vector<torch::nn::Sequential>;

/// One HRNet stage. Stage 1 is one block chain on the stride-4 stem output (official `layer1`,
/// so `modules` must be 1); stage k >= 2 has k branches and `modules` high-resolution modules.
struct HRNetStage {
  std::int64_t modules = 1;
  std::string block = "basic";         ///< "basic" (expansion 1) or "bottleneck" (expansion 4)
  std::vector<std::int64_t> blocks;    ///< blocks per branch, per module
  std::vector<std::int64_t> channels;  ///< per branch, before the block's expansion

  template <class V>
  void fields(V& v) {
    v("modules", modules, config::in_range<std::int64_t>(1, 64));
    v("block", block, config::one_of({"basic", "bottleneck"}));
    v("blocks", blocks, config::in_range<std::int64_t>(1, 64));
    v("channels", channels, config::in_range<std::int64_t>(1, 4096));
  }
};

struct HRNetOptions {
  /// w18_small_v2, w18, w32, tiny (see the file comment) or custom (`stages` as given).
  std::string preset = "w18_small_v2";
  /// Input channels: 2 for the detector's (I_t, warped I_{t-1}) stack.
  std::int64_t in_channels = 2;
  /// Channels of the two stem convs; 0 = the preset's (16 for tiny, else 64).
  std::int64_t stem_channels = 0;
  /// Empty = from the preset; non-empty only with preset "custom".
  std::vector<HRNetStage> stages;

  template <class V>
  void fields(V& v) {
    v("preset", preset, config::one_of({"w18_small_v2", "w18", "w32", "tiny", "custom"}));
    v("in_channels", in_channels, config::in_range<std::int64_t>(1, 64));
    v("stem_channels", stem_channels, config::in_range<std::int64_t>(0, 4096));
    v("stages", stages);
  }
};

/// The stages `o` describes (its preset's, or its own for "custom"), checked: 1 to 4 stages,
/// stage k has k branches (`blocks` and `channels` of size k), stage 1 has one module, every count
/// >= 1, block basic or bottleneck. Anything else is a config error naming the field under `path`
/// and the value, e.g. `backbone.stages[1].channels: stage 2 has 2 branches, expected 2 values,
/// got [18]`.
std::vector<HRNetStage> hrnet_stages(const HRNetOptions& o, const std::string& path = "backbone");

/// The stem width `o` describes (`stem_channels`, or the preset's when 0).
std::int64_t hrnet_stem_channels(const HRNetOptions& o);

/// Output channels of a block type per unit of `channels`: 1 for basic, 4 for bottleneck.
std::int64_t block_expansion(const std::string& block);

/// Integer-factor nearest upsampling, then a slice to `height` x `width` (the target branch's
/// size, at most `factor` times the input's). With odd inputs a stride-2 conv gives ceil(H / 2),
/// so the upsampled map can be one row or column larger than the target; the slice drops it.
/// Only constant-scale nearest Resize and Slice, so the graph exports to ONNX / OpenCV DNN.
/// [N, C, h, w] -> [N, C, height, width].
torch::Tensor upsample_nearest_to(const torch::Tensor& x, std::int64_t factor, std::int64_t height,
                                  std::int64_t width);

struct BottleneckOptions {
  BottleneckOptions(std::int64_t in_channels, std::int64_t planes)
      : in_channels_(in_channels), planes_(planes) {}
  TORCH_ARG(std::int64_t, in_channels);
  TORCH_ARG(std::int64_t, planes);  ///< inner width; output = 4 * planes
};

/// 1x1 conv, 3x3 conv, 1x1 conv (x4 channels), BN after each, identity shortcut (1x1 conv + BN
/// when the channels change), ReLU after the sum. [N, in, H, W] -> [N, 4 * planes, H, W].
class BottleneckImpl : public torch::nn::Module {
 public:
  static constexpr std::int64_t kExpansion = 4;
  explicit BottleneckImpl(const BottleneckOptions& options);
  torch::Tensor forward(const torch::Tensor& x);

  BottleneckOptions options;
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, conv3{nullptr};
  FoldableBatchNorm2d bn1{nullptr}, bn2{nullptr}, bn3{nullptr};
  torch::nn::Sequential downsample{nullptr};  ///< empty holder for the identity shortcut
};
TORCH_MODULE(Bottleneck);

/// One multi-resolution module: per-branch block chains, then every output branch i is the ReLU
/// of the sum over input branches j of branch j brought to branch i's resolution and width
/// (j > i: 1x1 conv + BN + nearest upsampling by 2^(j-i), sliced; j < i: i-j 3x3 stride-2
/// conv + BN with ReLU between). Branch i is at stride 4 * 2^i.
class HighResolutionModuleImpl : public torch::nn::Module {
 public:
  /// `in_channels`: per branch, as they arrive; `stage` gives the blocks and their widths.
  HighResolutionModuleImpl(const std::vector<std::int64_t>& in_channels, const HRNetStage& stage);
  std::vector<torch::Tensor> forward(std::vector<torch::Tensor> x);

  torch::nn::ModuleList branches{nullptr};
  torch::nn::ModuleList fuse_layers{nullptr};  ///< rows i of ModuleDicts keyed by j (no i == j)

 private:
  std::vector<torch::nn::Sequential> branch_;
  std::vector<std::vector<Steps>> fuse_;  // [i][j], empty on the diagonal
};
TORCH_MODULE(HighResolutionModule);

/// HRNet trunk: stem (two 3x3 stride-2 conv + BN + ReLU, output stride 4), stage 1, then for
/// each later stage a transition (new branch) and its modules.
class HRNetImpl : public torch::nn::Module {
 public:
  explicit HRNetImpl(const HRNetOptions& options = {});

  /// `x`: [N, in_channels, H, W], any H, W >= 1. Returns one tensor per branch of the last stage:
  /// branch i is [N, out_channels()[i], H_i, W_i] at stride 4 * 2^i, H_0 = ceil(H / 4) and
  /// H_{i+1} = ceil(H_i / 2) (likewise W).
  std::vector<torch::Tensor> forward(const torch::Tensor& x);

  /// Channels of each output branch.
  std::vector<std::int64_t> out_channels() const { return out_channels_; }

  HRNetOptions options;
  std::vector<HRNetStage> stages;  ///< resolved from `options`
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  FoldableBatchNorm2d bn1{nullptr}, bn2{nullptr};
  torch::nn::Sequential layer1{nullptr};
  std::vector<torch::nn::ModuleDict> transitions;  ///< transition1, ... (keys: branch index)
  std::vector<torch::nn::ModuleList> hr_stages;    ///< stage2, ...

 private:
  std::vector<std::vector<Steps>> transition_;  // [s][i], empty = identity
  std::vector<std::int64_t> out_channels_;
};
TORCH_MODULE(HRNet);

}  // namespace airtrack::models
