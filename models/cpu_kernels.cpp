#include "models/cpu_kernels.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <ATen/Parallel.h>
#include <c10/util/Exception.h>
#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/torch.h>

#include "models/simd.hpp"

namespace airtrack::models {

namespace {

/// max that keeps a NaN of either side (as ATen's pooling does).
inline float nan_max(float a, float b) { return (b > a || std::isnan(b)) ? b : a; }

/// Input rows [2 oy - 1, 2 oy + 1] inside [0, h).
inline void row_window(std::int64_t oy, std::int64_t h, std::int64_t& lo, std::int64_t& hi) {
  lo = std::max<std::int64_t>(2 * oy - 1, 0);
  hi = std::min<std::int64_t>(2 * oy + 1, h - 1);
}

/// acc[i] = nan_max(acc[i], row[i]) for i < n (one overload per dtype: GCC clones no templates).
AIRTRACK_CLONES void max_into(float* __restrict acc, const float* __restrict row, std::int64_t n) {
  for (std::int64_t i = 0; i < n; ++i) acc[i] = nan_max(acc[i], row[i]);
}
AIRTRACK_CLONES void max_into(float* __restrict acc, const c10::BFloat16* __restrict row,
                              std::int64_t n) {
  for (std::int64_t i = 0; i < n; ++i) acc[i] = nan_max(acc[i], float(row[i]));
}

/// NCHW: one task per output row of a plane; the column maxima of its 3 input rows, then the
/// maximum of each 3-wide window of them.
template <class T>
void pool_nchw(const T* in, T* out, std::int64_t planes, std::int64_t h, std::int64_t w,
               std::int64_t oh, std::int64_t ow) {
  at::parallel_for(0, planes * oh, 16, [&](std::int64_t begin, std::int64_t end) {
    std::vector<float> col(static_cast<std::size_t>(w + 2),
                           -std::numeric_limits<float>::infinity());
    float* c = col.data() + 1;  // c[-1] and c[w] stay -inf: the padding
    for (std::int64_t r = begin; r < end; ++r) {
      const std::int64_t p = r / oh, oy = r % oh;
      std::int64_t lo, hi;
      row_window(oy, h, lo, hi);
      const T* plane = in + p * h * w;
      for (std::int64_t x = 0; x < w; ++x) c[x] = float(plane[lo * w + x]);
      for (std::int64_t y = lo + 1; y <= hi; ++y) max_into(c, plane + y * w, w);
      T* o = out + (p * oh + oy) * ow;
      for (std::int64_t ox = 0; ox < ow; ++ox)
        o[ox] = T(nan_max(nan_max(c[2 * ox - 1], c[2 * ox]), c[2 * ox + 1]));
    }
  });
}

/// out[ox, k] = the maximum of c[2 ox - 1 .. 2 ox + 1, k] for ox < ow, k < ch (c: column
/// maxima of [w, ch] with an -inf column at -1 and at w).
template <class T>
inline void window_max_nhwc(T* __restrict out, const float* __restrict c, std::int64_t ow,
                            std::int64_t ch) {
  for (std::int64_t ox = 0; ox < ow; ++ox) {
    const float* a = c + (2 * ox - 1) * ch;
    for (std::int64_t k = 0; k < ch; ++k)
      out[ox * ch + k] = T(nan_max(nan_max(a[k], a[ch + k]), a[2 * ch + k]));
  }
}
AIRTRACK_CLONES void window_max(float* out, const float* c, std::int64_t ow, std::int64_t ch) {
  window_max_nhwc(out, c, ow, ch);
}
AIRTRACK_CLONES void window_max(c10::BFloat16* out, const float* c, std::int64_t ow,
                                std::int64_t ch) {
  window_max_nhwc(out, c, ow, ch);
}

/// NHWC: one task per output row of an image; the maxima over its 3 input rows of whole
/// [w, C] rows (contiguous), then over each 3-wide window of columns, C at a time.
template <class T>
void pool_nhwc(const T* in, T* out, std::int64_t n, std::int64_t ch, std::int64_t h, std::int64_t w,
               std::int64_t oh, std::int64_t ow) {
  at::parallel_for(0, n * oh, 4, [&](std::int64_t begin, std::int64_t end) {
    std::vector<float> col(static_cast<std::size_t>((w + 2) * ch),
                           -std::numeric_limits<float>::infinity());
    float* c = col.data() + ch;  // columns -1 and w stay -inf: the padding
    for (std::int64_t r = begin; r < end; ++r) {
      const std::int64_t b = r / oh, oy = r % oh;
      std::int64_t lo, hi;
      row_window(oy, h, lo, hi);
      const T* image = in + b * h * w * ch;
      for (std::int64_t i = 0; i < w * ch; ++i) c[i] = float(image[lo * w * ch + i]);
      for (std::int64_t y = lo + 1; y <= hi; ++y) max_into(c, image + y * w * ch, w * ch);
      window_max(out + (b * oh + oy) * ow * ch, c, ow, ch);
    }
  });
}

template <class T>
torch::Tensor pool(const torch::Tensor& x) {
  const std::int64_t n = x.size(0), c = x.size(1), h = x.size(2), w = x.size(3);
  const std::int64_t oh = (h - 1) / 2 + 1, ow = (w - 1) / 2 + 1;  // floor((h + 2 - 3) / 2) + 1
  if (x.is_contiguous(c10::MemoryFormat::ChannelsLast) && !x.is_contiguous()) {
    torch::Tensor out = torch::empty({n, c, oh, ow}, x.options(), c10::MemoryFormat::ChannelsLast);
    pool_nhwc(x.data_ptr<T>(), out.data_ptr<T>(), n, c, h, w, oh, ow);
    return out;
  }
  const torch::Tensor in = x.contiguous();
  torch::Tensor out = torch::empty({n, c, oh, ow}, x.options());
  pool_nchw(in.data_ptr<T>(), out.data_ptr<T>(), n * c, h, w, oh, ow);
  return out;
}

AIRTRACK_CLONES void add_row(double* __restrict acc, const float* __restrict row, std::int64_t n,
                             double sign) {
  for (std::int64_t i = 0; i < n; ++i) acc[i] += sign * double(row[i]);
}

AIRTRACK_CLONES void scale_row(float* __restrict out, const double* __restrict acc, double scale,
                               std::int64_t n) {
  for (std::int64_t i = 0; i < n; ++i) out[i] = float(acc[i] * scale);
}

/// Window [i - p, i + p] inside [0, n): its first and last index.
inline void window(std::int64_t i, std::int64_t p, std::int64_t n, std::int64_t& lo,
                   std::int64_t& hi) {
  lo = std::max<std::int64_t>(i - p, 0);
  hi = std::min<std::int64_t>(i + p, n - 1);
}

}  // namespace

torch::Tensor max_pool3x3s2_cpu(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(2) > 0 && x.size(3) > 0, "max_pool3x3s2_cpu: expected ",
              "[N, C, H, W], got ", x.sizes());
  TORCH_CHECK(x.device().is_cpu(), "max_pool3x3s2_cpu: a CPU tensor, got ", x.device());
  if (x.scalar_type() == torch::kFloat) return pool<float>(x);
  if (x.scalar_type() == torch::kBFloat16) return pool<c10::BFloat16>(x);
  TORCH_CHECK(false, "max_pool3x3s2_cpu: fp32 or bf16, got ", x.scalar_type());
}

torch::Tensor stem_max_pool(const torch::Tensor& x) {
  if (x.device().is_cpu() && !torch::GradMode::is_enabled() && !torch::jit::tracer::isTracing() &&
      x.dim() == 4 && (x.scalar_type() == torch::kFloat || x.scalar_type() == torch::kBFloat16))
    return max_pool3x3s2_cpu(x);
  return torch::max_pool2d(x, 3, 2, 1);
}

torch::Tensor box_mean_cpu(const torch::Tensor& x, std::int64_t k) {
  TORCH_CHECK(x.dim() == 4 && x.device().is_cpu() && x.scalar_type() == torch::kFloat,
              "box_mean_cpu: expected a [N, C, H, W] fp32 CPU tensor, got ", x.sizes(), " ",
              x.scalar_type(), " on ", x.device());
  TORCH_CHECK(k >= 1 && k % 2 == 1, "box_mean_cpu: the window must be odd, got ", k);
  const torch::Tensor in = x.contiguous();
  const std::int64_t planes = x.size(0) * x.size(1), h = x.size(2), w = x.size(3), p = k / 2;
  torch::Tensor rows = torch::empty_like(in), out = torch::empty_like(in);
  const float* src = in.data_ptr<float>();
  float* mid = rows.data_ptr<float>();
  float* dst = out.data_ptr<float>();
  // Along each row: prefix sums, each window's sum their difference.
  at::parallel_for(0, planes * h, 16, [&](std::int64_t begin, std::int64_t end) {
    std::vector<double> prefix(static_cast<std::size_t>(w + 1), 0.0);
    for (std::int64_t r = begin; r < end; ++r) {
      const float* row = src + r * w;
      for (std::int64_t i = 0; i < w; ++i) prefix[i + 1] = prefix[i] + double(row[i]);
      float* o = mid + r * w;
      for (std::int64_t i = 0; i < w; ++i) {
        std::int64_t lo, hi;
        window(i, p, w, lo, hi);
        o[i] = float((prefix[hi + 1] - prefix[lo]) / double(hi - lo + 1));
      }
    }
  });
  // Down each column block: a running sum of the rows in the window, one row in and one out.
  constexpr std::int64_t kBlock = 512;
  const std::int64_t blocks = (w + kBlock - 1) / kBlock;
  at::parallel_for(0, planes * blocks, 1, [&](std::int64_t begin, std::int64_t end) {
    std::vector<double> acc(static_cast<std::size_t>(kBlock));
    for (std::int64_t t = begin; t < end; ++t) {
      const std::int64_t plane = t / blocks, x0 = (t % blocks) * kBlock;
      const std::int64_t n = std::min(kBlock, w - x0);
      const float* m = mid + plane * h * w + x0;
      float* o = dst + plane * h * w + x0;
      std::fill(acc.begin(), acc.end(), 0.0);
      for (std::int64_t y = 0; y <= std::min(p, h - 1); ++y) add_row(acc.data(), m + y * w, n, 1.0);
      for (std::int64_t y = 0; y < h; ++y) {
        std::int64_t lo, hi;
        window(y, p, h, lo, hi);
        scale_row(o + y * w, acc.data(), 1.0 / double(hi - lo + 1), n);
        if (y + p + 1 < h) add_row(acc.data(), m + (y + p + 1) * w, n, 1.0);
        if (y - p >= 0) add_row(acc.data(), m + (y - p) * w, n, -1.0);
      }
    }
  });
  return out;
}

namespace {

AIRTRACK_CLONES float sum_squares(const float* __restrict v, std::int64_t n) {
  float s = 0.0f;
  for (std::int64_t i = 0; i < n; ++i) s += v[i] * v[i];
  return s;
}

template <class T>
void unit_rms_rows(const T* in, T* out, std::int64_t pixels, std::int64_t c, float eps) {
  at::parallel_for(0, pixels, 256, [&](std::int64_t begin, std::int64_t end) {
    std::vector<float> v(static_cast<std::size_t>(c));
    for (std::int64_t p = begin; p < end; ++p) {
      const T* src = in + p * c;
      for (std::int64_t i = 0; i < c; ++i) v[i] = static_cast<float>(src[i]);
      const float inv = 1.0f / std::sqrt(sum_squares(v.data(), c) / float(c) + eps);
      T* dst = out + p * c;
      for (std::int64_t i = 0; i < c; ++i) dst[i] = static_cast<T>(v[i] * inv);
    }
  });
}

}  // namespace

bool unit_rms_cpu_applies(const torch::Tensor& x) {
  return x.device().is_cpu() && !torch::GradMode::is_enabled() &&
         !torch::jit::tracer::isTracing() && x.dim() == 4 &&
         (x.scalar_type() == torch::kFloat || x.scalar_type() == torch::kBFloat16) &&
         x.is_contiguous(torch::MemoryFormat::ChannelsLast);
}

torch::Tensor unit_rms_cpu(const torch::Tensor& x, double eps) {
  TORCH_CHECK(unit_rms_cpu_applies(x), "unit_rms_cpu: expected a channels-last fp32 or bf16 CPU ",
              "tensor, got ", x.sizes(), " ", x.scalar_type());
  torch::Tensor out = torch::empty_like(x, torch::MemoryFormat::ChannelsLast);
  const std::int64_t pixels = x.size(0) * x.size(2) * x.size(3), c = x.size(1);
  if (x.scalar_type() == torch::kFloat)
    unit_rms_rows(x.data_ptr<float>(), out.data_ptr<float>(), pixels, c, float(eps));
  else
    unit_rms_rows(x.data_ptr<c10::BFloat16>(), out.data_ptr<c10::BFloat16>(), pixels, c,
                  float(eps));
  return out;
}

}  // namespace airtrack::models
