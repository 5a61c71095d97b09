#include "losses/flow_loss.hpp"

#include <torch/nn/functional/loss.h>

namespace airtrack::losses {

FlowLoss flow_loss(const torch::Tensor& flow, const torch::Tensor& confidence,
                   const torch::Tensor& target_flow, const torch::Tensor& target_valid,
                   const FlowLossConfig& config) {
  TORCH_CHECK(flow.dim() == 4 && flow.size(1) == 2, "flow_loss: flow must be [N, 2, h, w], got ",
              flow.sizes());
  TORCH_CHECK(flow.sizes() == target_flow.sizes(), "flow_loss: flow ", flow.sizes(), " and target ",
              target_flow.sizes(), " differ");
  TORCH_CHECK(confidence.dim() == 4 && confidence.size(1) == 1 &&
                  confidence.sizes() == target_valid.sizes() &&
                  confidence.size(2) == flow.size(2) && confidence.size(3) == flow.size(3),
              "flow_loss: confidence ", confidence.sizes(), " and target validity ",
              target_valid.sizes(), " must be [N, 1, h, w] matching the flow");
  const torch::Tensor f = flow.to(torch::kFloat), tf = target_flow.to(torch::kFloat);
  const torch::Tensor c = confidence.to(torch::kFloat), tc = target_valid.to(torch::kFloat);
  // Per-cell MSE over (dx, dy), weighted by the target validity, averaged over all cells.
  const torch::Tensor mse = (f - tf).pow(2).mean(1, /*keepdim=*/true);
  FlowLoss out;
  out.flow = (tc * mse).mean();
  out.confidence = torch::nn::functional::binary_cross_entropy_with_logits(c, tc);
  out.total = config.flow_weight * out.flow + config.confidence_weight * out.confidence;
  return out;
}

}  // namespace airtrack::losses
