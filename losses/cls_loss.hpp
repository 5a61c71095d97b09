#pragma once
// The secondary classifier's loss (paper III-D: "We use focal loss"): RetinaNet's binary focal
// loss (Lin et al. 2017), computed in fp32 whatever the input dtype.

#include <torch/types.h>

#include "core/config.hpp"

namespace airtrack::losses {

/// RetinaNet's defaults: alpha weighs the positives (aircraft), gamma down-weights the easy
/// crops.
struct ClsLossConfig {
  double alpha = 0.25, gamma = 2.0;

  template <class V>
  void fields(V& v) {
    v("alpha", alpha, config::in_range(0.0, 1.0));
    v("gamma", gamma, config::in_range(0.0, 10.0));
  }
};

/// Binary focal loss, scalar fp32. `logits`: [N] (any float dtype); `targets`: [N] float in
/// {0, 1} (1 = aircraft). With p = sigmoid(logit), p_t = p for target 1 and 1 - p for target 0,
/// alpha_t = alpha for target 1 and 1 - alpha for target 0:
///   mean_N  -alpha_t (1 - p_t)^gamma log p_t,
/// and 0 for N = 0. log p_t and log(1 - p_t) come from logsigmoid and (1 - p_t)^gamma as
/// exp(gamma log(1 - p_t)), none clamped: exact, finite and with a finite gradient for any
/// logit and any gamma >= 0. (A target strictly between 0 and 1 interpolates the two cases
/// linearly in log p_t and log(1 - p_t); the classifier's labels are hard.)
torch::Tensor binary_focal_loss(const torch::Tensor& logits, const torch::Tensor& targets,
                                const ClsLossConfig& c = {});

}  // namespace airtrack::losses
