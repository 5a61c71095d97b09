#include "models/correlation.hpp"

#include <ATen/Parallel.h>
#include <c10/util/Exception.h>
#include <torch/torch.h>

#include "models/simd.hpp"

namespace airtrack::models {

namespace {

// acc[x] = sum over channels of p[ch * p_stride + x] q[ch * q_stride + x], x < w. The loop over x
// is the vectorised one (no reduction order to keep); cloned per instruction set where the
// compiler can (models/simd.hpp).
AIRTRACK_CLONES void channel_dot_row(float* __restrict acc, const float* __restrict p,
                                     std::int64_t p_stride, const float* __restrict q,
                                     std::int64_t q_stride, std::int64_t channels, std::int64_t w) {
  for (std::int64_t x = 0; x < w; ++x) acc[x] = 0.0f;
  for (std::int64_t ch = 0; ch < channels; ++ch) {
    const float* __restrict pc = p + ch * p_stride;
    const float* __restrict qc = q + ch * q_stride;
    for (std::int64_t x = 0; x < w; ++x) acc[x] += pc[x] * qc[x];
  }
}

}  // namespace

torch::Tensor correlation_cpu(const torch::Tensor& prev, const torch::Tensor& cur, std::int64_t d,
                              const torch::Tensor& weight) {
  TORCH_CHECK(prev.dim() == 4 && prev.sizes() == cur.sizes(), "correlation_cpu: feature maps ",
              prev.sizes(), " and ", cur.sizes());
  TORCH_CHECK(prev.device().is_cpu() && cur.device().is_cpu(),
              "correlation_cpu: CPU tensors only, got ", prev.device(), " and ", cur.device());
  TORCH_CHECK(weight.numel() == prev.size(1), "correlation_cpu: ", weight.numel(), " weights for ",
              prev.size(1), " channels");
  TORCH_CHECK(d >= 0, "correlation_cpu: displacement ", d);
  const std::int64_t n = prev.size(0), c = prev.size(1), h = prev.size(2), w = prev.size(3);
  const std::int64_t side = 2 * d + 1, ph = h + 2 * d, pw = w + 2 * d;
  // The weights folded into prev; both fp32 NCHW, cur zero-padded by d on every side.
  const torch::Tensor p =
      (prev.to(torch::kFloat) * weight.to(torch::kFloat).reshape({1, c, 1, 1})).contiguous();
  const torch::Tensor q =
      torch::constant_pad_nd(cur.to(torch::kFloat), {d, d, d, d}, 0.0).contiguous();
  torch::Tensor out = torch::empty({n, side * side, h, w}, p.options());
  const float* pd = p.data_ptr<float>();
  const float* qd = q.data_ptr<float>();
  float* od = out.data_ptr<float>();
  // One task per output row (image, y): its inputs are C rows of prev and (2d + 1) C rows of cur.
  at::parallel_for(0, n * h, 1, [&](std::int64_t begin, std::int64_t end) {
    for (std::int64_t r = begin; r < end; ++r) {
      const std::int64_t b = r / h, y = r % h;
      const float* prow = pd + (b * c * h + y) * w;
      for (std::int64_t dy = 0; dy < side; ++dy) {
        const float* qrow = qd + (b * c * ph + y + dy) * pw;
        for (std::int64_t dx = 0; dx < side; ++dx)
          channel_dot_row(od + ((b * side * side + dy * side + dx) * h + y) * w, prow, h * w,
                          qrow + dx, ph * pw, c, w);
      }
    }
  });
  return out;
}

}  // namespace airtrack::models
