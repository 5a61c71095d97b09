#include "models/max_pool.hpp"

#include <cmath>
#include <limits>
#include <vector>

#include <ATen/Parallel.h>
#include <c10/util/Exception.h>
#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/torch.h>

namespace airtrack::models {

namespace {

/// max that keeps a NaN of either side (as ATen's pooling does).
inline float nan_max(float a, float b) { return (b > a || std::isnan(b)) ? b : a; }

/// Input rows [2 oy - 1, 2 oy + 1] inside [0, h).
inline void row_window(std::int64_t oy, std::int64_t h, std::int64_t& lo, std::int64_t& hi) {
  lo = std::max<std::int64_t>(2 * oy - 1, 0);
  hi = std::min<std::int64_t>(2 * oy + 1, h - 1);
}

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && \
    !defined(__SANITIZE_ADDRESS__)
#define AIRTRACK_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define AIRTRACK_CLONES
#endif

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

/// NHWC: one task per output row of an image; each output is the maximum of up to 9 input
/// vectors of C channels.
template <class T>
void pool_nhwc(const T* in, T* out, std::int64_t n, std::int64_t ch, std::int64_t h, std::int64_t w,
               std::int64_t oh, std::int64_t ow) {
  at::parallel_for(0, n * oh, 1, [&](std::int64_t begin, std::int64_t end) {
    std::vector<float> acc(static_cast<std::size_t>(ch));
    for (std::int64_t r = begin; r < end; ++r) {
      const std::int64_t b = r / oh, oy = r % oh;
      std::int64_t lo, hi;
      row_window(oy, h, lo, hi);
      for (std::int64_t ox = 0; ox < ow; ++ox) {
        const std::int64_t x0 = std::max<std::int64_t>(2 * ox - 1, 0);
        const std::int64_t x1 = std::min<std::int64_t>(2 * ox + 1, w - 1);
        std::fill(acc.begin(), acc.end(), -std::numeric_limits<float>::infinity());
        for (std::int64_t y = lo; y <= hi; ++y)
          for (std::int64_t x = x0; x <= x1; ++x)
            max_into(acc.data(), in + ((b * h + y) * w + x) * ch, ch);
        T* o = out + ((b * oh + oy) * ow + ox) * ch;
        for (std::int64_t k = 0; k < ch; ++k) o[k] = T(acc[std::size_t(k)]);
      }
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

}  // namespace airtrack::models
