#include "models/detector.hpp"

#include <numeric>

#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/conv.h>

namespace airtrack::models {

namespace nn = torch::nn;

namespace {

nn::Sequential make_head(std::int64_t in, std::int64_t mid, std::int64_t out, double bias) {
  nn::Sequential head(nn::Conv2d(nn::Conv2dOptions(in, mid, 3).padding(1)), nn::ReLU(),
                      nn::Conv2d(nn::Conv2dOptions(mid, out, 1)));
  // Small final weights: every map starts at its bias (heatmap at the prior, regressions at 0)
  // whatever the features, as CenterNet's regression heads; the gradients into the weights
  // themselves do not depend on their scale.
  torch::NoGradGuard g;
  auto last = head->ptr(2)->as<nn::Conv2d>();
  last->weight.normal_(0.0, 0.01);
  last->bias.fill_(bias);
  return head;
}

}  // namespace

torch::Tensor features_at_stride8(const std::vector<torch::Tensor>& branches) {
  TORCH_CHECK(!branches.empty() && branches.size() <= 4,
              "features_at_stride8: expected 1 to 4 branches, got ", branches.size());
  // ceil_mode: an odd stride-4 map (from an input H with ceil(H/4) odd) still gives ceil(H/8)
  // rows, the last from a one-row window.
  std::vector<torch::Tensor> parts{torch::avg_pool2d(branches[0], 2, 2, 0, /*ceil_mode=*/true)};
  const std::int64_t h = parts[0].size(2), w = parts[0].size(3);
  for (std::size_t i = 1; i < branches.size(); ++i)
    parts.push_back(upsample_nearest_to(branches[i], std::int64_t(1) << (i - 1), h, w));
  return torch::cat(parts, 1);
}

CenterHeadImpl::CenterHeadImpl(const CenterHeadOptions& o,
                               const std::vector<std::int64_t>& in_channels)
    : options(o) {
  const std::int64_t in = std::accumulate(in_channels.begin(), in_channels.end(), std::int64_t{0});
  const std::int64_t mid = o.head_channels;
  heatmap = register_module("heatmap", make_head(in, mid, 1, o.heatmap_bias));
  size = register_module("size", make_head(in, mid, 2, 0.0));
  offset = register_module("offset", make_head(in, mid, 2, 0.0));
  track = register_module("track", make_head(in, mid, 2, 0.0));
  log_distance = register_module("log_distance", make_head(in, mid, 1, o.distance_bias));
}

DetectorOutput CenterHeadImpl::forward(const std::vector<torch::Tensor>& branches) {
  const torch::Tensor f = features_at_stride8(branches);
  return {heatmap->forward(f), size->forward(f), offset->forward(f), track->forward(f),
          log_distance->forward(f)};
}

DetectorImpl::DetectorImpl(const DetectorOptions& o) : options(o) {
  backbone = register_module("backbone", HRNet(o.backbone));
  head = register_module("head", CenterHead(o.head, backbone->out_channels()));
}

DetectorOutput DetectorImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == options.backbone.in_channels, "Detector: expected [N, ",
              options.backbone.in_channels, ", H, W], got ", x.sizes());
  return head->forward(backbone->forward((x - options.input_mean) / options.input_std));
}

}  // namespace airtrack::models
