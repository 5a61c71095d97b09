#include "models/correlation.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <vector>

#include <ATen/Parallel.h>
#include <c10/util/BFloat16.h>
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

// exp(x) for x <= 0 (Cephes' expf: 2^n e^r, |r| <= ln 2 / 2, a degree-6 polynomial; relative
// error ~1e-7), branch-free so that the loops calling it vectorise; exp(-87) and below ~ 0.
AIRTRACK_ALWAYS_INLINE float exp_nonpositive(float x) {
  x = x < -87.0f ? -87.0f : x;
  const float n = std::floor(x * 1.44269504f + 0.5f);
  const float r = x - n * 0.693359375f + n * 2.12194440e-4f;
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * r * r + r + 1.0f;
  const std::int32_t bits = (static_cast<std::int32_t>(n) + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

// out[m][x] = sum_k softmax_k(t cost[k][x]) values[m][k] for one row of K x w costs; `mx`,
// `sum`: w floats of scratch.
AIRTRACK_CLONES void soft_argmax_row(const float* __restrict cost, std::int64_t k_count,
                                     std::int64_t w, float t, const float* __restrict values,
                                     std::int64_t m_count, float* __restrict mx,
                                     float* __restrict sum, float* __restrict out) {
  for (std::int64_t x = 0; x < w; ++x) mx[x] = cost[x];
  for (std::int64_t k = 1; k < k_count; ++k)
    for (std::int64_t x = 0; x < w; ++x) mx[x] = std::max(mx[x], cost[k * w + x]);
  for (std::int64_t x = 0; x < w; ++x) sum[x] = 0.0f;
  for (std::int64_t m = 0; m < m_count; ++m)
    for (std::int64_t x = 0; x < w; ++x) out[m * w + x] = 0.0f;
  for (std::int64_t k = 0; k < k_count; ++k) {
    const float* __restrict c = cost + k * w;
    for (std::int64_t x = 0; x < w; ++x) {
      const float e = exp_nonpositive(t * (c[x] - mx[x]));
      sum[x] += e;
      for (std::int64_t m = 0; m < m_count; ++m) out[m * w + x] += e * values[m * k_count + k];
    }
  }
  for (std::int64_t x = 0; x < w; ++x) {
    const float inv = 1.0f / sum[x];
    for (std::int64_t m = 0; m < m_count; ++m) out[m * w + x] *= inv;
  }
}

// dst = one image's [C, H, W] in fp32 planes of (H + 2 pad) x (W + 2 pad), zero borders, each
// channel times scale[c] (null: 1), from src: NCHW (`cl` false) or NHWC (`cl` true) of T. One
// task per padded row y, all its channels: each source row is read once (in NHWC, C planes
// are written side by side).
template <class T>
void to_padded_planes(const T* src, bool cl, std::int64_t c, std::int64_t h, std::int64_t w,
                      const float* scale, std::int64_t pad, float* dst) {
  const std::int64_t ph = h + 2 * pad, pw = w + 2 * pad;
  at::parallel_for(0, ph, 1, [&](std::int64_t begin, std::int64_t end) {
    for (std::int64_t py = begin; py < end; ++py) {
      const std::int64_t y = py - pad;
      for (std::int64_t ch = 0; ch < c; ++ch) {
        float* out = dst + (ch * ph + py) * pw;
        if (y < 0 || y >= h) {
          std::fill(out, out + pw, 0.0f);
        } else {
          std::fill(out, out + pad, 0.0f);
          std::fill(out + pad + w, out + pw, 0.0f);
        }
      }
      if (y < 0 || y >= h) continue;
      if (cl) {  // in blocks of 16 pixels: each plane gets a whole cache line at a time
        const T* in = src + y * w * c;
        float* out = dst + py * pw + pad;
        for (std::int64_t x0 = 0; x0 < w; x0 += 16) {
          const std::int64_t x1 = std::min(w, x0 + 16);
          for (std::int64_t ch = 0; ch < c; ++ch) {
            const float s = scale ? scale[ch] : 1.0f;
            float* o = out + ch * ph * pw;
            for (std::int64_t x = x0; x < x1; ++x) o[x] = static_cast<float>(in[x * c + ch]) * s;
          }
        }
      } else {
        for (std::int64_t ch = 0; ch < c; ++ch) {
          const T* in = src + (ch * h + y) * w;
          float* out = dst + (ch * ph + py) * pw + pad;
          const float s = scale ? scale[ch] : 1.0f;
          for (std::int64_t x = 0; x < w; ++x) out[x] = static_cast<float>(in[x]) * s;
        }
      }
    }
  });
}

template <class T>
Correlation correlate(const torch::Tensor& prev, const torch::Tensor& cur, std::int64_t d,
                      const std::vector<float>& weight, const torch::Tensor& values,
                      float temperature) {
  const std::int64_t n = prev.size(0), c = prev.size(1), h = prev.size(2), w = prev.size(3);
  const std::int64_t side = 2 * d + 1, kk = side * side, ph = h + 2 * d, pw = w + 2 * d;
  const auto cl_format = at::MemoryFormat::ChannelsLast;
  const bool cl = prev.suggest_memory_format() == cl_format && c > 1;
  // Both maps as fp32 planes (prev with the weights folded in, cur zero-padded by d); the maps
  // themselves in their dtype, NCHW or NHWC, contiguous.
  const auto layout = cl ? cl_format : at::MemoryFormat::Contiguous;
  const torch::Tensor pin = prev.contiguous(layout), cin = cur.contiguous(layout);
  const std::unique_ptr<float[]> p(new float[std::size_t(n * c * h * w)]),
      q(new float[std::size_t(n * c * ph * pw)]);  // uninitialised: every value is written
  for (std::int64_t b = 0; b < n; ++b) {
    to_padded_planes(pin.data_ptr<T>() + b * c * h * w, cl, c, h, w, weight.data(), 0,
                     p.get() + b * c * h * w);
    to_padded_planes(cin.data_ptr<T>() + b * c * h * w, cl, c, h, w, nullptr, d,
                     q.get() + b * c * ph * pw);
  }
  Correlation out;
  out.cost = torch::empty({n, kk, h, w}, prev.options().memory_format(cl ? cl_format : layout));
  const std::int64_t m_count = values.defined() ? values.size(0) : 0;
  if (m_count) out.expected = torch::empty({n, m_count, h, w}, prev.options().dtype(torch::kFloat));
  const torch::Tensor vals = m_count ? values.to(torch::kFloat).contiguous() : torch::Tensor();
  T* cost = out.cost.data_ptr<T>();
  // One task per output row (image, y): its inputs are C rows of prev and (2d + 1) C rows of cur;
  // its K x w costs stay in a row buffer until they are stored and soft-argmaxed.
  at::parallel_for(0, n * h, 1, [&](std::int64_t begin, std::int64_t end) {
    const std::size_t ws = static_cast<std::size_t>(w);
    std::vector<float> row(std::size_t(kk) * ws), mx(ws), sum(ws),
        expected(std::size_t(std::max<std::int64_t>(m_count, 1)) * ws);
    for (std::int64_t r = begin; r < end; ++r) {
      const std::int64_t b = r / h, y = r % h;
      const float* prow = p.get() + (b * c * h + y) * w;
      for (std::int64_t dy = 0; dy < side; ++dy) {
        const float* qrow = q.get() + (b * c * ph + y + dy) * pw;
        for (std::int64_t dx = 0; dx < side; ++dx)
          channel_dot_row(row.data() + (dy * side + dx) * w, prow, h * w, qrow + dx, ph * pw, c, w);
      }
      if (cl) {
        T* o = cost + (b * h + y) * w * kk;
        for (std::int64_t x = 0; x < w; ++x)
          for (std::int64_t k = 0; k < kk; ++k) o[x * kk + k] = static_cast<T>(row[k * w + x]);
      } else {
        for (std::int64_t k = 0; k < kk; ++k) {
          T* o = cost + ((b * kk + k) * h + y) * w;
          for (std::int64_t x = 0; x < w; ++x) o[x] = static_cast<T>(row[k * w + x]);
        }
      }
      if (m_count) {
        soft_argmax_row(row.data(), kk, w, temperature, vals.data_ptr<float>(), m_count, mx.data(),
                        sum.data(), expected.data());
        float* e = out.expected.data_ptr<float>();
        for (std::int64_t m = 0; m < m_count; ++m)
          std::memcpy(e + ((b * m_count + m) * h + y) * w, expected.data() + m * w,
                      std::size_t(w) * sizeof(float));
      }
    }
  });
  return out;
}

}  // namespace

Correlation correlation_cpu(const torch::Tensor& prev, const torch::Tensor& cur, std::int64_t d,
                            const torch::Tensor& weight, const torch::Tensor& values,
                            double temperature) {
  TORCH_CHECK(prev.dim() == 4 && prev.sizes() == cur.sizes(), "correlation_cpu: feature maps ",
              prev.sizes(), " and ", cur.sizes());
  TORCH_CHECK(prev.device().is_cpu() && cur.device().is_cpu(),
              "correlation_cpu: CPU tensors only, got ", prev.device(), " and ", cur.device());
  TORCH_CHECK(prev.scalar_type() == cur.scalar_type() &&
                  (prev.scalar_type() == torch::kFloat || prev.scalar_type() == torch::kBFloat16),
              "correlation_cpu: fp32 or bf16 maps of one dtype, got ", prev.scalar_type(), " and ",
              cur.scalar_type());
  TORCH_CHECK(weight.numel() == prev.size(1), "correlation_cpu: ", weight.numel(), " weights for ",
              prev.size(1), " channels");
  TORCH_CHECK(d >= 0, "correlation_cpu: displacement ", d);
  const std::int64_t kk = (2 * d + 1) * (2 * d + 1);
  TORCH_CHECK(!values.defined() || (values.dim() == 2 && values.size(1) == kk),
              "correlation_cpu: values must be [M, ", kk, "], got ",
              values.defined() ? values.sizes() : at::IntArrayRef{});
  TORCH_CHECK(temperature > 0, "correlation_cpu: temperature ", temperature);
  const torch::Tensor wf = weight.to(torch::kFloat).contiguous().flatten();
  const std::vector<float> wv(wf.data_ptr<float>(), wf.data_ptr<float>() + wf.numel());
  if (prev.scalar_type() == torch::kBFloat16)
    return correlate<c10::BFloat16>(prev, cur, d, wv, values, float(temperature));
  return correlate<float>(prev, cur, d, wv, values, float(temperature));
}

}  // namespace airtrack::models
