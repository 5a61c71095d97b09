#include "losses/det_loss.hpp"

#include <cmath>

#include <torch/torch.h>

namespace airtrack::losses {

torch::Tensor focal_loss(const torch::Tensor& logits, const torch::Tensor& target) {
  TORCH_CHECK(logits.dim() == 4 && logits.size(1) == 1,
              "focal_loss: logits must be [N, 1, h, w], got ", logits.sizes());
  TORCH_CHECK(logits.sizes() == target.sizes(), "focal_loss: logits ", logits.sizes(),
              " and target ", target.sizes(), " differ");
  const torch::Tensor x = logits.to(torch::kFloat), t = target.to(torch::kFloat);
  // log p and log(1 - p) from logsigmoid, NOT clamped. CenterNet clamps p to [1e-4, 1 - 1e-4],
  // which zeroes the gradient of every cell past the clamp: once a warm restart of the learning
  // rate had pushed all logits under log(1e-4), positives included, no gradient was left to
  // bring them back, and the default preset's validation heatmap loss sat at
  // -log(1e-4) = 9.2085 for good. logsigmoid is exact and finite for any logit.
  const torch::Tensor log_p = torch::log_sigmoid(x);
  const torch::Tensor log_1mp = torch::log_sigmoid(-x);
  const torch::Tensor p = torch::sigmoid(x);
  const torch::Tensor pos = t.eq(1).to(torch::kFloat), neg = 1 - pos;
  const torch::Tensor pos_sum = ((1 - p).pow(2) * log_p * pos).sum();
  const torch::Tensor neg_sum = ((1 - t).pow(4) * p.pow(2) * log_1mp * neg).sum();
  // pos_sum is 0 without positives, so dividing by max(num_pos, 1) gives -neg_sum there, with
  // no host synchronisation.
  return -(pos_sum + neg_sum) / pos.sum().clamp_min(1);
}

torch::Tensor masked_l1(const torch::Tensor& pred, const torch::Tensor& index,
                        const torch::Tensor& mask, const torch::Tensor& target) {
  TORCH_CHECK(pred.dim() == 4, "masked_l1: pred must be [N, C, h, w], got ", pred.sizes());
  const std::int64_t n = pred.size(0), c = pred.size(1);
  TORCH_CHECK(index.dim() == 2 && index.size(0) == n && index.scalar_type() == torch::kLong,
              "masked_l1: index must be int64 [N, M] with N = ", n, ", got ", index.sizes(), " ",
              index.scalar_type());
  const std::int64_t m = index.size(1);
  TORCH_CHECK(mask.sizes() == index.sizes(), "masked_l1: mask ", mask.sizes(), " must be [N, M] ",
              index.sizes());
  TORCH_CHECK(
      target.dim() == 3 && target.size(0) == n && target.size(1) == m && target.size(2) == c,
      "masked_l1: target must be [N, M, C] = [", n, ", ", m, ", ", c, "], got ", target.sizes());
  // [N, C, h*w] gathered at [N, C, M] -> [N, M, C].
  const torch::Tensor flat = pred.to(torch::kFloat).reshape({n, c, -1});
  const torch::Tensor gathered =
      flat.gather(2, index.unsqueeze(1).expand({n, c, m})).permute({0, 2, 1});
  const torch::Tensor keep = mask.to(torch::kFloat).unsqueeze(2);  // [N, M, 1]
  // Zeroing masked-out targets keeps a NaN there (an unknown range) out of the gradient too.
  const torch::Tensor tgt = target.to(torch::kFloat).masked_fill(keep.eq(0), 0);
  return ((gathered - tgt).abs() * keep).sum() / (keep.sum() * double(c) + 1e-4);
}

DetLoss detection_loss(const torch::Tensor& heatmap, const torch::Tensor& size,
                       const torch::Tensor& offset, const torch::Tensor& track,
                       const torch::Tensor& log_distance, const DetLossTargets& t,
                       const DetLossConfig& w) {
  // The slot indices address the target heatmap's cells, so every head must share its grid.
  const auto check_head = [&t](const torch::Tensor& head, std::int64_t channels, const char* name) {
    TORCH_CHECK(head.dim() == 4 && head.size(1) == channels && head.size(0) == t.heatmap.size(0) &&
                    head.size(2) == t.heatmap.size(2) && head.size(3) == t.heatmap.size(3),
                "detection_loss: ", name, " head ", head.sizes(), " must be [N, ", channels,
                ", h, w] on the target heatmap's grid ", t.heatmap.sizes());
  };
  TORCH_CHECK(t.heatmap.dim() == 4, "detection_loss: target heatmap must be [N, 1, h, w], got ",
              t.heatmap.sizes());
  check_head(size, 2, "size");
  check_head(offset, 2, "offset");
  check_head(track, 2, "track");
  check_head(log_distance, 1, "log distance");
  DetLoss out;
  out.heatmap = focal_loss(heatmap, t.heatmap);
  out.size = masked_l1(size, t.index, t.reg_mask, t.size);
  out.offset = masked_l1(offset, t.index, t.reg_mask, t.offset);
  out.track = masked_l1(track, t.index, t.track_mask, t.track);
  out.distance = masked_l1(log_distance, t.index, t.range_mask, t.log_range);
  out.total = w.heatmap * out.heatmap + w.size * out.size + w.offset * out.offset +
              w.track * out.track + w.distance * out.distance;
  return out;
}

}  // namespace airtrack::losses
