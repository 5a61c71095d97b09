#pragma once
// The frame-alignment loss of paper section III-A:
//   L = flow_weight * (1/N) sum_cells C_target * MSE(F, F_hat)
//     + confidence_weight * BCE(confidence logits, C_target),
// N = number of cells in the batch, MSE = mean over (dx, dy). Computed in fp32 whatever the
// input dtype (bf16 autocast upstream must not lose the small residuals).

#include <torch/types.h>

#include "core/config.hpp"

namespace airtrack::losses {

struct FlowLossConfig {
  double flow_weight = 1.0;
  double confidence_weight = 1.0;

  template <class V>
  void fields(V& v) {
    v("flow_weight", flow_weight, config::in_range(0.0, 1e6));
    v("confidence_weight", confidence_weight, config::in_range(0.0, 1e6));
  }
};

struct FlowLoss {
  torch::Tensor total;       ///< scalar: the weighted sum that is backpropagated
  torch::Tensor flow;        ///< scalar: px^2, unweighted
  torch::Tensor confidence;  ///< scalar: BCE, unweighted
};

/// `flow`, `target_flow`: [N, 2, h, w] px; `confidence`: [N, 1, h, w] logits; `target_valid`:
/// [N, 1, h, w] in {0, 1}. All on one device.
FlowLoss flow_loss(const torch::Tensor& flow, const torch::Tensor& confidence,
                   const torch::Tensor& target_flow, const torch::Tensor& target_valid,
                   const FlowLossConfig& config = {});

}  // namespace airtrack::losses
