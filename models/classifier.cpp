#include "models/classifier.hpp"

#include <cmath>

#include <torch/nn/init.h>
#include <torch/torch.h>

namespace airtrack::models {

namespace nn = torch::nn;

SecondaryClassifierImpl::SecondaryClassifierImpl(const ClassifierOptions& o) : options(o) {
  TORCH_CHECK(o.prior > 0 && o.prior < 1, "SecondaryClassifier: prior must be in (0, 1), got ",
              o.prior);
  trunk = register_module("trunk", ResNet(o.trunk));
  fc = register_module("fc", nn::Linear(trunk->out_channels(), 1));
  // RetinaNet's classification-head init: small weights, bias at the prior's logit, so every
  // crop starts near P = prior whatever its features.
  torch::NoGradGuard no_grad;
  nn::init::normal_(fc->weight, 0.0, 0.01);
  nn::init::constant_(fc->bias, std::log(o.prior / (1 - o.prior)));
}

torch::Tensor SecondaryClassifierImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4, "SecondaryClassifier: input must be [N, C, H, W], got ", x.sizes());
  TORCH_CHECK(x.size(1) == options.trunk.in_channels, "SecondaryClassifier: expected ",
              options.trunk.in_channels, " input channels, got ", x.size(1), " (input ", x.sizes(),
              ")");
  const torch::Tensor features = trunk->forward(x).mean({2, 3});  // [N, widths.back()]
  return fc->forward(features).squeeze(1);                        // [N]
}

}  // namespace airtrack::models
