#pragma once
// The secondary classifier of paper III-D: "A ResNet-18 module is used as a secondary classifier
// for false-positive rejection. The input to the network is a fixed-size crop (padded and
// resized) around the bounding boxes detected by the object detectors. It is a binary
// classification network". Its crops come from data/cls_crops.hpp, its loss is
// losses::binary_focal_loss (losses/cls_loss.hpp).

#include <cstdint>

#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>

#include "core/config.hpp"
#include "models/resnet.hpp"

namespace airtrack::models {

struct ClassifierOptions {
  /// ResNet-18 on the aligned pair: channel 0 = crop of I_t, channel 1 = the same window of
  /// I_{t-1} warped onto I_t (as the detector's input, models/detector.hpp).
  ResNetOptions trunk{/*in_channels=*/2, /*blocks=*/{2, 2, 2, 2}, /*widths=*/{64, 128, 256, 512},
                      /*stem_channels=*/64};
  /// Initial P(aircraft): the final bias starts at log(prior / (1 - prior)) (RetinaNet's prior
  /// init, Lin et al. 2017), so with most crops false positives the first steps are stable.
  double prior = 0.1;

  template <class V>
  void fields(V& v) {
    v("trunk", trunk);
    v("prior", prior, config::in_range(1e-4, 0.5));
  }
};

/// ResNet trunk, global average pool, one linear logit (sigmoid = P(aircraft)).
/// Checkpoint keys: `trunk.*` (models/resnet.hpp, torchvision names), `fc.weight`, `fc.bias`.
class SecondaryClassifierImpl : public torch::nn::Module {
 public:
  explicit SecondaryClassifierImpl(const ClassifierOptions& options = {});

  /// `x`: [N, trunk.in_channels, S, S'] float, grey / 255 (any size, square or not; the stem's
  /// BN absorbs the input scale, so there is no normalisation here). Returns [N] logits.
  torch::Tensor forward(const torch::Tensor& x);

  ClassifierOptions options;
  ResNet trunk{nullptr};
  torch::nn::Linear fc{nullptr};  ///< widths.back() -> 1
};
TORCH_MODULE(SecondaryClassifier);

}  // namespace airtrack::models
