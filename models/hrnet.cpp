#include "models/hrnet.hpp"

#include <memory>
#include <string>
#include <utility>

#include <torch/nn/init.h>
#include <torch/nn/modules/activation.h>

#include "core/error.hpp"
#include "models/resnet.hpp"

namespace airtrack::models {

namespace nn = torch::nn;

namespace {

std::vector<HRNetStage> preset_stages(const std::string& preset) {
  if (preset == "w18_small_v2")
    return {{1, "bottleneck", {2}, {64}},
            {1, "basic", {2, 2}, {18, 36}},
            {3, "basic", {2, 2, 2}, {18, 36, 72}},
            {2, "basic", {2, 2, 2, 2}, {18, 36, 72, 144}}};
  if (preset == "w18" || preset == "w32") {
    const std::int64_t c = preset == "w18" ? 18 : 32;
    return {{1, "bottleneck", {4}, {64}},
            {1, "basic", {4, 4}, {c, 2 * c}},
            {4, "basic", {4, 4, 4}, {c, 2 * c, 4 * c}},
            {3, "basic", {4, 4, 4, 4}, {c, 2 * c, 4 * c, 8 * c}}};
  }
  if (preset == "tiny")
    return {{1, "bottleneck", {1}, {8}},
            {1, "basic", {1, 1}, {8, 16}},
            {1, "basic", {1, 1, 1}, {8, 16, 32}}};
  return {};
}

std::string list(const std::vector<std::int64_t>& v) {
  std::string s = "[";
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s + "]";
}

nn::Sequential conv_bn(std::int64_t in, std::int64_t out, std::int64_t kernel, std::int64_t stride,
                       bool relu) {
  nn::Sequential s(
      nn::Conv2d(nn::Conv2dOptions(in, out, kernel).stride(stride).padding(kernel / 2).bias(false)),
      FoldableBatchNorm2d(out));
  if (relu) s->push_back(nn::ReLU());
  return s;
}

/// `count` blocks of type `block` at `channels` (output `channels * expansion`), stride 1.
nn::Sequential block_chain(const std::string& block, std::int64_t in, std::int64_t channels,
                           std::int64_t count) {
  nn::Sequential chain;
  for (std::int64_t b = 0; b < count; ++b) {
    if (block == "bottleneck")
      chain->push_back(Bottleneck(BottleneckOptions(in, channels)));
    else
      chain->push_back(BasicBlock(BasicBlockOptions(in, channels)));
    in = channels * block_expansion(block);
  }
  return chain;
}

/// The steps as a ModuleList (keys 0, 1, ...), for registration only.
std::shared_ptr<nn::Module> registered_list(const Steps& steps) {
  nn::ModuleList list;
  for (const auto& s : steps) list->push_back(s);
  return list.ptr();
}

torch::Tensor run(Steps& steps, torch::Tensor x) {
  for (auto& s : steps) x = forward_sequential(s, x);
  return x;
}

std::vector<std::int64_t> widths(const HRNetStage& s) {
  std::vector<std::int64_t> w;
  for (const std::int64_t c : s.channels) w.push_back(c * block_expansion(s.block));
  return w;
}

}  // namespace

std::int64_t block_expansion(const std::string& block) {
  return block == "bottleneck" ? BottleneckImpl::kExpansion : 1;
}

std::vector<HRNetStage> hrnet_stages(const HRNetOptions& o, const std::string& path) {
  const std::string at = path + ".stages";
  std::vector<HRNetStage> stages;
  if (o.preset == "custom") {
    if (o.stages.empty())
      config_error(at + ": preset \"custom\" needs the stages listed, got none");
    stages = o.stages;
  } else {
    stages = preset_stages(o.preset);
    if (stages.empty())
      config_error(path + ".preset: expected one of w18_small_v2, w18, w32, tiny, custom, got \"" +
                   o.preset + "\"");
    if (!o.stages.empty())
      config_error(at + ": explicit stages need preset \"custom\", got " +
                   std::to_string(o.stages.size()) + " stages with preset \"" + o.preset + "\"");
  }
  if (stages.size() > 4)
    config_error(at + ": expected 1 to 4 stages, got " + std::to_string(stages.size()));
  for (std::size_t k = 0; k < stages.size(); ++k) {
    const HRNetStage& s = stages[k];
    const std::string here = at + "[" + std::to_string(k) + "]";
    const std::size_t branches = k + 1;
    const std::string has = "stage " + std::to_string(k + 1) + " has " + std::to_string(branches) +
                            (branches == 1 ? " branch" : " branches");
    if (s.block != "basic" && s.block != "bottleneck")
      config_error(here + ".block: expected one of basic, bottleneck, got \"" + s.block + "\"");
    if (s.modules < 1 || (k == 0 && s.modules != 1))
      config_error(here + ".modules: " +
                   (k == 0 ? std::string("stage 1 is one block chain (layer1), expected 1")
                           : std::string("expected >= 1")) +
                   ", got " + std::to_string(s.modules));
    for (const auto& [name, v] :
         {std::pair<const char*, const std::vector<std::int64_t>*>{"blocks", &s.blocks},
          {"channels", &s.channels}}) {
      if (v->size() != branches)
        config_error(here + "." + name + ": " + has + ", expected " + std::to_string(branches) +
                     (branches == 1 ? " value" : " values") + ", got " + list(*v));
      for (const std::int64_t n : *v)
        if (n < 1) config_error(here + "." + name + ": expected values >= 1, got " + list(*v));
    }
  }
  return stages;
}

std::int64_t hrnet_stem_channels(const HRNetOptions& o) {
  if (o.stem_channels > 0) return o.stem_channels;
  return o.preset == "tiny" ? 16 : 64;
}

torch::Tensor upsample_nearest_to(const torch::Tensor& x, std::int64_t factor, std::int64_t height,
                                  std::int64_t width) {
  TORCH_CHECK(factor >= 1 && height <= x.size(2) * factor && width <= x.size(3) * factor,
              "upsample_nearest_to: ", x.sizes(), " x", factor, " cannot cover ", height, "x",
              width);
  torch::Tensor y = x;
  if (factor > 1) {
    const double f = static_cast<double>(factor);
    y = torch::upsample_nearest2d(x, c10::nullopt, std::vector<double>{f, f});
  }
  return y.slice(2, 0, height).slice(3, 0, width);
}

BottleneckImpl::BottleneckImpl(const BottleneckOptions& o) : options(o) {
  const std::int64_t p = o.planes(), out = p * kExpansion;
  conv1 =
      register_module("conv1", nn::Conv2d(nn::Conv2dOptions(o.in_channels(), p, 1).bias(false)));
  bn1 = register_module("bn1", FoldableBatchNorm2d(p));
  conv2 = register_module("conv2", nn::Conv2d(nn::Conv2dOptions(p, p, 3).padding(1).bias(false)));
  bn2 = register_module("bn2", FoldableBatchNorm2d(p));
  conv3 = register_module("conv3", nn::Conv2d(nn::Conv2dOptions(p, out, 1).bias(false)));
  bn3 = register_module("bn3", FoldableBatchNorm2d(out));
  if (o.in_channels() != out)
    downsample = register_module("downsample", conv_bn(o.in_channels(), out, 1, 1, false));
}

torch::Tensor BottleneckImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = bn1->forward_conv(*conv1, x);
  y = bn2->forward_conv(*conv2, y);
  return bn3->forward_conv(*conv3, y, downsample ? forward_sequential(downsample, x) : x);
}

HighResolutionModuleImpl::HighResolutionModuleImpl(const std::vector<std::int64_t>& in_channels,
                                                   const HRNetStage& stage) {
  const std::size_t n = in_channels.size();
  TORCH_CHECK(n >= 2 && stage.blocks.size() == n && stage.channels.size() == n,
              "HighResolutionModule: ", n, " input branches for a stage with ",
              stage.channels.size());
  const std::vector<std::int64_t> out = widths(stage);
  branches = register_module("branches", nn::ModuleList());
  for (std::size_t i = 0; i < n; ++i) {
    branch_.push_back(block_chain(stage.block, in_channels[i], stage.channels[i], stage.blocks[i]));
    branches->push_back(branch_.back());
  }
  fuse_layers = register_module("fuse_layers", nn::ModuleList());
  fuse_.assign(n, std::vector<Steps>(n));
  for (std::size_t i = 0; i < n; ++i) {
    std::vector<std::pair<std::string, std::shared_ptr<nn::Module>>> row;
    for (std::size_t j = 0; j < n; ++j) {
      if (j > i) {
        // The upsampling has no weights; forward applies it (official index 2 is nn.Upsample).
        fuse_[i][j] = {conv_bn(out[j], out[i], 1, 1, false)};
        row.emplace_back(std::to_string(j), fuse_[i][j][0].ptr());
      } else if (j < i) {
        for (std::size_t k = 0; k < i - j; ++k) {
          const bool last = k + 1 == i - j;
          fuse_[i][j].push_back(conv_bn(out[j], last ? out[i] : out[j], 3, 2, !last));
        }
        row.emplace_back(std::to_string(j), registered_list(fuse_[i][j]));
      }
    }
    fuse_layers->push_back(nn::ModuleDict(row));
  }
}

std::vector<torch::Tensor> HighResolutionModuleImpl::forward(std::vector<torch::Tensor> x) {
  const std::size_t n = branch_.size();
  TORCH_CHECK(x.size() == n, "HighResolutionModule: expected ", n, " branches, got ", x.size());
  for (std::size_t i = 0; i < n; ++i) x[i] = branch_[i]->forward(x[i]);
  std::vector<torch::Tensor> fused;
  for (std::size_t i = 0; i < n; ++i) {
    const std::int64_t h = x[i].size(2), w = x[i].size(3);
    torch::Tensor y = x[i];
    for (std::size_t j = 0; j < n; ++j) {
      if (j > i)
        y = y + upsample_nearest_to(run(fuse_[i][j], x[j]), std::int64_t(1) << (j - i), h, w);
      else if (j < i)
        y = y + run(fuse_[i][j], x[j]);
    }
    fused.push_back(torch::relu(y));
  }
  return fused;
}

HRNetImpl::HRNetImpl(const HRNetOptions& o) : options(o), stages(hrnet_stages(o)) {
  const std::int64_t stem = hrnet_stem_channels(o);
  conv1 = register_module(
      "conv1",
      nn::Conv2d(nn::Conv2dOptions(o.in_channels, stem, 3).stride(2).padding(1).bias(false)));
  bn1 = register_module("bn1", FoldableBatchNorm2d(stem));
  conv2 = register_module(
      "conv2", nn::Conv2d(nn::Conv2dOptions(stem, stem, 3).stride(2).padding(1).bias(false)));
  bn2 = register_module("bn2", FoldableBatchNorm2d(stem));
  const HRNetStage& first = stages.front();
  layer1 =
      register_module("layer1", block_chain(first.block, stem, first.channels[0], first.blocks[0]));
  std::vector<std::int64_t> pre = widths(first);
  for (std::size_t s = 1; s < stages.size(); ++s) {
    const std::vector<std::int64_t> cur = widths(stages[s]);
    std::vector<std::pair<std::string, std::shared_ptr<nn::Module>>> transition;
    std::vector<Steps> steps(cur.size());
    for (std::size_t i = 0; i < cur.size(); ++i) {
      if (i < pre.size()) {
        if (pre[i] == cur[i]) continue;
        steps[i] = {conv_bn(pre[i], cur[i], 3, 1, true)};
        transition.emplace_back(std::to_string(i), steps[i][0].ptr());
      } else {
        // A new, half-resolution branch from the lowest-resolution existing one.
        steps[i] = {conv_bn(pre.back(), cur[i], 3, 2, true)};
        transition.emplace_back(std::to_string(i), registered_list(steps[i]));
      }
    }
    transitions.push_back(
        register_module("transition" + std::to_string(s), nn::ModuleDict(transition)));
    transition_.push_back(std::move(steps));
    nn::ModuleList stage;
    for (std::int64_t m = 0; m < stages[s].modules; ++m)
      stage->push_back(HighResolutionModule(cur, stages[s]));
    hr_stages.push_back(register_module("stage" + std::to_string(s + 1), stage));
    pre = cur;
  }
  out_channels_ = pre;
  // As the official classification HRNet: Kaiming (fan-out) convs, BN weight 1 and bias 0.
  for (auto& m : modules(/*include_self=*/false)) {
    if (auto* c = m->as<nn::Conv2d>())
      nn::init::kaiming_normal_(c->weight, 0.0, torch::kFanOut, torch::kReLU);
  }
}

std::vector<torch::Tensor> HRNetImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == options.in_channels, "HRNet: expected [N, ",
              options.in_channels, ", H, W], got ", x.sizes());
  torch::Tensor y = bn1->forward_conv(*conv1, x);
  y = bn2->forward_conv(*conv2, y);
  std::vector<torch::Tensor> branches{layer1->forward(y)};
  for (std::size_t s = 0; s < hr_stages.size(); ++s) {
    std::vector<torch::Tensor> in;
    for (std::size_t i = 0; i < transition_[s].size(); ++i) {
      in.push_back(run(transition_[s][i], i < branches.size() ? branches[i] : branches.back()));
    }
    for (const auto& m : *hr_stages[s]) in = m->as<HighResolutionModuleImpl>()->forward(in);
    branches = std::move(in);
  }
  return branches;
}

}  // namespace airtrack::models
