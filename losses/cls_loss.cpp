#include "losses/cls_loss.hpp"

#include <algorithm>

#include <torch/torch.h>

namespace airtrack::losses {

torch::Tensor binary_focal_loss(const torch::Tensor& logits, const torch::Tensor& targets,
                                const ClsLossConfig& c) {
  TORCH_CHECK(logits.dim() == 1, "binary_focal_loss: logits must be [N], got ", logits.sizes());
  TORCH_CHECK(logits.sizes() == targets.sizes(), "binary_focal_loss: logits ", logits.sizes(),
              " and targets ", targets.sizes(), " differ");
  TORCH_CHECK(c.alpha >= 0 && c.alpha <= 1 && c.gamma >= 0,
              "binary_focal_loss: alpha must be in [0, 1] and gamma >= 0, got alpha ", c.alpha,
              ", gamma ", c.gamma);
  const torch::Tensor x = logits.to(torch::kFloat), t = targets.to(torch::kFloat);
  const torch::Tensor log_p = torch::log_sigmoid(x), log_q = torch::log_sigmoid(-x);  // q = 1 - p
  const torch::Tensor log_pt = t * log_p + (1 - t) * log_q;
  const torch::Tensor log_1m_pt = t * log_q + (1 - t) * log_p;
  // exp(gamma log(1 - p_t)) rather than pow(1 - p_t, gamma): 1 - p_t underflows to 0 for a
  // confident correct logit, where pow's gradient for 0 < gamma < 1 would be 0 * inf = NaN.
  const torch::Tensor modulating = torch::exp(c.gamma * log_1m_pt);
  const torch::Tensor alpha_t = c.alpha * t + (1 - c.alpha) * (1 - t);
  // Sum / max(N, 1): an empty batch gives 0, not the NaN of an empty mean.
  return -(alpha_t * modulating * log_pt).sum() / double(std::max<std::int64_t>(x.numel(), 1));
}

}  // namespace airtrack::losses
