#include "models/decode.hpp"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

namespace airtrack::models {

HeatmapPeaks heatmap_peaks(const torch::Tensor& prob, int k) {
  TORCH_CHECK(prob.dim() == 4 && prob.size(1) == 1, "heatmap_peaks: expected [N, 1, h, w], got ",
              prob.sizes());
  TORCH_CHECK(k >= 1, "heatmap_peaks: k must be >= 1, got ", k);
  const torch::Tensor pooled = torch::max_pool2d(prob, 3, 1, 1);
  const torch::Tensor kept = prob * (pooled == prob).to(prob.scalar_type());
  const torch::Tensor flat = kept.flatten(1);  // [N, h * w]
  const auto [score, index] = flat.topk(std::min<std::int64_t>(k, flat.size(1)), 1);
  return {score, index};
}

std::vector<std::vector<Detection>> decode(const DetectorOutput& out, const DecodeOptions& o) {
  const torch::Tensor& hm = out.heatmap;
  TORCH_CHECK(hm.dim() == 4 && hm.size(1) == 1, "decode: heatmap must be [N, 1, h, w], got ",
              hm.sizes());
  const std::int64_t n = hm.size(0), w = hm.size(3);
  for (const auto* t : {&out.size, &out.offset, &out.track, &out.log_distance}) {
    TORCH_CHECK(t->dim() == 4 && t->size(0) == n && t->size(2) == hm.size(2) && t->size(3) == w,
                "decode: every map must be [", n, ", C, ", hm.size(2), ", ", w, "], got ",
                t->sizes());
  }
  torch::NoGradGuard no_grad;
  const HeatmapPeaks peaks = heatmap_peaks(torch::sigmoid(hm.to(torch::kFloat)), o.top_k);
  const std::int64_t k = peaks.index.size(1);
  // [N, C, h, w] -> [N, C, K] at the peaks, float on the CPU.
  const auto at_peaks = [&](const torch::Tensor& map) {
    const torch::Tensor idx = peaks.index.unsqueeze(1).expand({n, map.size(1), k});
    return map.flatten(2).gather(2, idx).to(torch::kCPU, torch::kFloat).contiguous();
  };
  const torch::Tensor score = peaks.score.to(torch::kCPU, torch::kFloat).contiguous();
  const torch::Tensor index = peaks.index.to(torch::kCPU).contiguous();
  const torch::Tensor size = at_peaks(out.size), offset = at_peaks(out.offset),
                      track = at_peaks(out.track), log_distance = at_peaks(out.log_distance);
  const auto s = score.accessor<float, 2>();
  const auto idx = index.accessor<std::int64_t, 2>();
  const auto sz = size.accessor<float, 3>(), off = offset.accessor<float, 3>(),
             tr = track.accessor<float, 3>(), ld = log_distance.accessor<float, 3>();
  constexpr double kStride = DetectorImpl::kStride;

  std::vector<std::vector<Detection>> result(n);
  for (std::int64_t b = 0; b < n; ++b) {
    for (std::int64_t j = 0; j < k; ++j) {
      // Scores descend; 0 marks a suppressed non-maximum (a sigmoid is never exactly 0).
      if (s[b][j] < o.threshold || s[b][j] <= 0) break;
      const std::int64_t x = idx[b][j] % w, y = idx[b][j] / w;
      Detection d;
      d.box = Box::from_center(
          (double(x) + off[b][0][j]) * kStride, (double(y) + off[b][1][j]) * kStride,
          std::max(0.0f, sz[b][0][j]) * kStride, std::max(0.0f, sz[b][1][j]) * kStride);
      d.score = s[b][j];
      d.track_dx = tr[b][0][j] * kStride;
      d.track_dy = tr[b][1][j] * kStride;
      d.range_m = static_cast<float>(std::exp(double(ld[b][0][j])));
      result[b].push_back(d);
    }
  }
  return result;
}

}  // namespace airtrack::models
