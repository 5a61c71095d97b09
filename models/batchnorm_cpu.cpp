#include "models/batchnorm_cpu.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numeric>
#include <vector>

#include <ATen/Parallel.h>
#include <c10/util/Exception.h>
#include <torch/csrc/autograd/custom_function.h>
#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/torch.h>

#include "models/simd.hpp"

namespace airtrack::models {

namespace {

using torch::Tensor;
using BF16 = c10::BFloat16;

constexpr std::int64_t kLanes = 16;            // floats per AVX-512 register
constexpr std::int64_t kBlockRuns = 64;        // runs summed in float before the sums go to double
constexpr std::int64_t kTaskValues = 1 << 15;  // values per parallel task, at least

// ---- Per-value kernels over `runs` runs of `p` values (lane i is channel i % C) ---------------

AIRTRACK_ALWAYS_INLINE float load(float v) { return v; }
AIRTRACK_ALWAYS_INLINE float load(BF16 v) {
  const std::uint32_t bits = std::uint32_t(v.x) << 16;
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}
AIRTRACK_ALWAYS_INLINE void store(float& out, float v) { out = v; }
// Round to nearest even, NaN kept (as c10::BFloat16's constructor), written so that it vectorises.
AIRTRACK_ALWAYS_INLINE void store(BF16& out, float v) {
  std::uint32_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  const std::uint32_t rounded = (bits + 0x7FFFu + ((bits >> 16) & 1u)) >> 16;
  out.x = (bits & 0x7FFFFFFFu) > 0x7F800000u ? std::uint16_t(0x7FC0) : std::uint16_t(rounded);
}
// ReLU that keeps NaN (torch::relu is clamp_min(x, 0)).
AIRTRACK_ALWAYS_INLINE float relu_of(float v) { return v < 0.0f ? 0.0f : v; }

/// s1[i] += x - k[i], s2[i] += (x - k[i])^2 over the runs.
template <class T>
AIRTRACK_ALWAYS_INLINE void shifted_sums_impl(const T* __restrict x, std::int64_t runs,
                                              std::int64_t p, const float* __restrict k,
                                              float* __restrict s1, float* __restrict s2) {
  for (std::int64_t r = 0; r < runs; ++r, x += p)
    for (std::int64_t i = 0; i < p; ++i) {
      const float v = load(x[i]) - k[i];
      s1[i] += v;
      s2[i] += v * v;
    }
}

/// y = relu?(x a[i] + b[i] + residual?).
template <bool kResidual, bool kRelu, class T>
AIRTRACK_ALWAYS_INLINE void affine_impl(const T* __restrict x, const T* __restrict res,
                                        T* __restrict y, std::int64_t runs, std::int64_t p,
                                        const float* __restrict a, const float* __restrict b) {
  for (std::int64_t r = 0; r < runs; ++r, x += p, y += p, res += kResidual ? p : 0)
    for (std::int64_t i = 0; i < p; ++i) {
      float v = load(x[i]) * a[i] + b[i];
      if constexpr (kResidual) v += load(res[i]);
      if constexpr (kRelu) v = relu_of(v);
      store(y[i], v);
    }
}

/// g = dy, zero where the ReLU's output y <= 0 (as threshold_backward); sg[i] += g,
/// sgx[i] += g (x - m[i]); g written to dres when it is given.
template <bool kRelu, bool kResidual, class T>
AIRTRACK_ALWAYS_INLINE void grad_sums_impl(const T* __restrict dy, const T* __restrict y,
                                           const T* __restrict x, T* __restrict dres,
                                           std::int64_t runs, std::int64_t p,
                                           const float* __restrict m, float* __restrict sg,
                                           float* __restrict sgx) {
  for (std::int64_t r = 0; r < runs;
       ++r, dy += p, x += p, y += kRelu ? p : 0, dres += kResidual ? p : 0)
    for (std::int64_t i = 0; i < p; ++i) {
      float g = load(dy[i]);
      if constexpr (kRelu) g = load(y[i]) <= 0.0f ? 0.0f : g;
      if constexpr (kResidual) store(dres[i], g);
      sg[i] += g;
      sgx[i] += g * (load(x[i]) - m[i]);
    }
}

/// dx = g a[i] - x b[i] + c[i], g as in grad_sums_impl.
template <bool kRelu, class T>
AIRTRACK_ALWAYS_INLINE void grad_input_impl(const T* __restrict dy, const T* __restrict y,
                                            const T* __restrict x, T* __restrict dx,
                                            std::int64_t runs, std::int64_t p,
                                            const float* __restrict a, const float* __restrict b,
                                            const float* __restrict c) {
  for (std::int64_t r = 0; r < runs; ++r, dy += p, x += p, dx += p, y += kRelu ? p : 0)
    for (std::int64_t i = 0; i < p; ++i) {
      float g = load(dy[i]);
      if constexpr (kRelu) g = load(y[i]) <= 0.0f ? 0.0f : g;
      store(dx[i], g * a[i] - load(x[i]) * b[i] + c[i]);
    }
}

// The cloned entry points: one overload per dtype, the variants chosen outside the loops.
#define AIRTRACK_BN_KERNELS(T)                                                                     \
  AIRTRACK_CLONES void shifted_sums(const T* x, std::int64_t runs, std::int64_t p, const float* k, \
                                    float* s1, float* s2) {                                        \
    shifted_sums_impl(x, runs, p, k, s1, s2);                                                      \
  }                                                                                                \
  AIRTRACK_CLONES void affine(const T* x, const T* res, T* y, std::int64_t runs, std::int64_t p,   \
                              const float* a, const float* b, bool relu) {                         \
    if (res && relu) affine_impl<true, true>(x, res, y, runs, p, a, b);                            \
    if (res && !relu) affine_impl<true, false>(x, res, y, runs, p, a, b);                          \
    if (!res && relu) affine_impl<false, true>(x, res, y, runs, p, a, b);                          \
    if (!res && !relu) affine_impl<false, false>(x, res, y, runs, p, a, b);                        \
  }                                                                                                \
  AIRTRACK_CLONES void grad_sums(const T* dy, const T* y, const T* x, T* dres, std::int64_t runs,  \
                                 std::int64_t p, const float* m, float* sg, float* sgx) {          \
    if (y && dres) grad_sums_impl<true, true>(dy, y, x, dres, runs, p, m, sg, sgx);                \
    if (y && !dres) grad_sums_impl<true, false>(dy, y, x, dres, runs, p, m, sg, sgx);              \
    if (!y && dres) grad_sums_impl<false, true>(dy, y, x, dres, runs, p, m, sg, sgx);              \
    if (!y && !dres) grad_sums_impl<false, false>(dy, y, x, dres, runs, p, m, sg, sgx);            \
  }                                                                                                \
  AIRTRACK_CLONES void grad_input(const T* dy, const T* y, const T* x, T* dx, std::int64_t runs,   \
                                  std::int64_t p, const float* a, const float* b,                  \
                                  const float* c) {                                                \
    if (y) grad_input_impl<true>(dy, y, x, dx, runs, p, a, b, c);                                  \
    if (!y) grad_input_impl<false>(dy, y, x, dx, runs, p, a, b, c);                                \
  }
AIRTRACK_BN_KERNELS(float)
AIRTRACK_BN_KERNELS(BF16)
#undef AIRTRACK_BN_KERNELS

// ---- Layout ---------------------------------------------------------------------------------

/// A channels-last [N, C, H, W] tensor as `rows` rows of `c` values, read as `runs` runs of `p`
/// = lcm(c, 16) values and `tail` rows after them.
struct Layout {
  std::int64_t c, rows, p, runs, tail_begin;
  explicit Layout(const Tensor& x)
      : c(x.size(1)),
        rows(x.numel() / std::max<std::int64_t>(x.size(1), 1)),
        p(c / std::gcd(c, kLanes) * kLanes),
        runs(rows * c / p),
        tail_begin(runs * p / c) {}
  /// The per-channel values v[C] repeated over one run's lanes.
  std::vector<float> lanes(const std::vector<double>& v) const {
    std::vector<float> out(static_cast<std::size_t>(p));
    for (std::int64_t i = 0; i < p; ++i) out[i] = static_cast<float>(v[i % c]);
    return out;
  }
};

/// Calls f(first_run, count, acc) per block of at most kBlockRuns runs, in parallel; acc points to
/// `arrays` zeroed float arrays of p lanes that f adds into, which are then added into `out`
/// (arrays x c doubles, lane i into channel i % c).
template <class F>
void reduce_runs(const Layout& l, int arrays, std::vector<double>& out, F f) {
  const int threads = at::get_num_threads();
  std::vector<double> partial(static_cast<std::size_t>(threads * arrays * l.p), 0.0);
  const std::int64_t blocks = (l.runs + kBlockRuns - 1) / kBlockRuns;
  const std::int64_t grain = std::max<std::int64_t>(1, kTaskValues / (kBlockRuns * l.p));
  at::parallel_for(0, blocks, grain, [&](std::int64_t b0, std::int64_t b1) {
    std::vector<float> acc(static_cast<std::size_t>(arrays * l.p));
    double* mine = partial.data() + at::get_thread_num() * arrays * l.p;
    for (std::int64_t b = b0; b < b1; ++b) {
      std::fill(acc.begin(), acc.end(), 0.0f);
      const std::int64_t first = b * kBlockRuns;
      f(first, std::min(kBlockRuns, l.runs - first), acc.data());
      for (std::int64_t i = 0; i < arrays * l.p; ++i) mine[i] += acc[i];
    }
  });
  out.assign(static_cast<std::size_t>(arrays * l.c), 0.0);
  for (int t = 0; t < threads; ++t)
    for (int a = 0; a < arrays; ++a)
      for (std::int64_t i = 0; i < l.p; ++i)
        out[a * l.c + i % l.c] += partial[(t * arrays + a) * l.p + i];
}

/// Calls f(first_run, count) over all runs, in parallel.
template <class F>
void map_runs(const Layout& l, F f) {
  const std::int64_t grain = std::max<std::int64_t>(1, kTaskValues / l.p);
  at::parallel_for(0, l.runs, grain, [&](std::int64_t r0, std::int64_t r1) { f(r0, r1 - r0); });
}

std::vector<double> to_vector(const Tensor& t) {
  const Tensor d = t.detach().to(torch::kCPU, torch::kDouble).contiguous();
  return std::vector<double>(d.data_ptr<double>(), d.data_ptr<double>() + d.numel());
}

Tensor from_vector(const std::vector<double>& v, const torch::Tensor& like) {
  return torch::tensor(v, torch::dtype(torch::kDouble)).to(like.dtype());
}

// ---- Forward and backward per dtype ---------------------------------------------------------

/// The batch statistics: mean and biased variance per channel (shifted sums).
template <class T>
void batch_stats(const Tensor& x, const Layout& l, std::vector<double>& mean,
                 std::vector<double>& var) {
  const T* xd = x.data_ptr<T>();
  std::vector<double> k(static_cast<std::size_t>(l.c));
  for (std::int64_t ch = 0; ch < l.c; ++ch) k[ch] = load(xd[ch]);  // the first row: near the mean
  const std::vector<float> kl = l.lanes(k);
  std::vector<double> sums;
  reduce_runs(l, 2, sums, [&](std::int64_t first, std::int64_t n, float* acc) {
    shifted_sums(xd + first * l.p, n, l.p, kl.data(), acc, acc + l.p);
  });
  for (std::int64_t r = l.tail_begin; r < l.rows; ++r)
    for (std::int64_t ch = 0; ch < l.c; ++ch) {
      const double v = double(load(xd[r * l.c + ch])) - double(kl[ch]);
      sums[ch] += v;
      sums[l.c + ch] += v * v;
    }
  mean.resize(static_cast<std::size_t>(l.c));
  var.resize(static_cast<std::size_t>(l.c));
  for (std::int64_t ch = 0; ch < l.c; ++ch) {
    const double m = sums[ch] / double(l.rows);
    var[ch] = std::max(sums[l.c + ch] / double(l.rows) - m * m, 0.0);
    mean[ch] = double(kl[ch]) + m;
  }
}

template <class T>
void affine_all(const Tensor& x, const Tensor& residual, Tensor& y, const Layout& l,
                const std::vector<double>& a, const std::vector<double>& b, bool relu) {
  const T* xd = x.data_ptr<T>();
  const T* rd = residual.defined() ? residual.data_ptr<T>() : nullptr;
  T* yd = y.data_ptr<T>();
  const std::vector<float> al = l.lanes(a), bl = l.lanes(b);
  map_runs(l, [&](std::int64_t first, std::int64_t n) {
    const std::int64_t o = first * l.p;
    affine(xd + o, rd ? rd + o : nullptr, yd + o, n, l.p, al.data(), bl.data(), relu);
  });
  for (std::int64_t r = l.tail_begin; r < l.rows; ++r)
    for (std::int64_t ch = 0; ch < l.c; ++ch) {
      const std::int64_t i = r * l.c + ch;
      float v = load(xd[i]) * al[ch] + bl[ch];
      if (rd) v += load(rd[i]);
      store(yd[i], relu ? relu_of(v) : v);
    }
}

/// Sums of g and g (x - mean) per channel; g into dres when it is defined.
template <class T>
void grad_stats(const Tensor& dy, const Tensor& y, const Tensor& x, Tensor& dres, const Layout& l,
                const std::vector<double>& mean, std::vector<double>& sums) {
  const T* dyd = dy.data_ptr<T>();
  const T* yd = y.defined() ? y.data_ptr<T>() : nullptr;
  const T* xd = x.data_ptr<T>();
  T* rd = dres.defined() ? dres.data_ptr<T>() : nullptr;
  const std::vector<float> ml = l.lanes(mean);
  reduce_runs(l, 2, sums, [&](std::int64_t first, std::int64_t n, float* acc) {
    const std::int64_t o = first * l.p;
    grad_sums(dyd + o, yd ? yd + o : nullptr, xd + o, rd ? rd + o : nullptr, n, l.p, ml.data(), acc,
              acc + l.p);
  });
  for (std::int64_t r = l.tail_begin; r < l.rows; ++r)
    for (std::int64_t ch = 0; ch < l.c; ++ch) {
      const std::int64_t i = r * l.c + ch;
      float g = load(dyd[i]);
      if (yd && load(yd[i]) <= 0.0f) g = 0.0f;
      if (rd) store(rd[i], g);
      sums[ch] += g;
      sums[l.c + ch] += double(g) * (double(load(xd[i])) - double(ml[ch]));
    }
}

template <class T>
void grad_input_all(const Tensor& dy, const Tensor& y, const Tensor& x, Tensor& dx, const Layout& l,
                    const std::vector<double>& a, const std::vector<double>& b,
                    const std::vector<double>& c) {
  const T* dyd = dy.data_ptr<T>();
  const T* yd = y.defined() ? y.data_ptr<T>() : nullptr;
  const T* xd = x.data_ptr<T>();
  T* dxd = dx.data_ptr<T>();
  const std::vector<float> al = l.lanes(a), bl = l.lanes(b), cl = l.lanes(c);
  map_runs(l, [&](std::int64_t first, std::int64_t n) {
    const std::int64_t o = first * l.p;
    grad_input(dyd + o, yd ? yd + o : nullptr, xd + o, dxd + o, n, l.p, al.data(), bl.data(),
               cl.data());
  });
  for (std::int64_t r = l.tail_begin; r < l.rows; ++r)
    for (std::int64_t ch = 0; ch < l.c; ++ch) {
      const std::int64_t i = r * l.c + ch;
      float g = load(dyd[i]);
      if (yd && load(yd[i]) <= 0.0f) g = 0.0f;
      store(dxd[i], g * al[ch] - load(xd[i]) * bl[ch] + cl[ch]);
    }
}

template <class F>
void by_dtype(const Tensor& x, F f) {
  if (x.scalar_type() == torch::kFloat)
    f(float{});
  else
    f(BF16{});
}

bool channels_last(const Tensor& t) {
  return t.dim() == 4 && t.is_contiguous(torch::MemoryFormat::ChannelsLast);
}

// ---- The autograd function -------------------------------------------------------------------

struct BatchNormAct : public torch::autograd::Function<BatchNormAct> {
  static Tensor forward(torch::autograd::AutogradContext* ctx, const Tensor& x,
                        const Tensor& weight, const Tensor& bias, const Tensor& residual_in,
                        bool has_residual, Tensor running_mean, Tensor running_var, double momentum,
                        double eps, bool relu) {
    const Tensor residual = has_residual ? residual_in : Tensor();
    const Layout l(x);
    TORCH_CHECK(l.rows > 1,
                "batch_norm_act_cpu: expected more than 1 value per channel when "
                "training, got input of size ",
                x.sizes());
    std::vector<double> mean, var;
    by_dtype(x, [&](auto t) { batch_stats<decltype(t)>(x, l, mean, var); });
    const std::vector<double> w = to_vector(weight), b = to_vector(bias);
    std::vector<double> invstd(l.c), a(l.c), shift(l.c), unbiased(l.c);
    for (std::int64_t ch = 0; ch < l.c; ++ch) {
      invstd[ch] = 1.0 / std::sqrt(var[ch] + eps);
      a[ch] = w[ch] * invstd[ch];
      shift[ch] = b[ch] - mean[ch] * a[ch];
      unbiased[ch] = var[ch] * double(l.rows) / double(l.rows - 1);
    }
    Tensor y = torch::empty_like(x, torch::MemoryFormat::ChannelsLast);
    by_dtype(x, [&](auto t) { affine_all<decltype(t)>(x, residual, y, l, a, shift, relu); });
    running_mean.mul_(1.0 - momentum).add_(from_vector(mean, running_mean), momentum);
    running_var.mul_(1.0 - momentum).add_(from_vector(unbiased, running_var), momentum);

    ctx->save_for_backward({x, weight, relu ? y : Tensor()});
    ctx->saved_data["mean"] = torch::tensor(mean, torch::dtype(torch::kDouble));
    ctx->saved_data["invstd"] = torch::tensor(invstd, torch::dtype(torch::kDouble));
    ctx->saved_data["residual"] = residual.defined();
    return y;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    if (!grads[0].defined()) return torch::autograd::variable_list(10);
    const auto saved = ctx->get_saved_variables();
    const Tensor& x = saved[0];
    const Tensor& weight = saved[1];
    const Tensor y = saved[2];  // defined when the ReLU is fused
    const Tensor dy = grads[0].to(x.scalar_type()).contiguous(torch::MemoryFormat::ChannelsLast);
    const Layout l(x);
    const std::vector<double> mean = to_vector(ctx->saved_data["mean"].toTensor());
    const std::vector<double> invstd = to_vector(ctx->saved_data["invstd"].toTensor());
    const std::vector<double> w = to_vector(weight);

    Tensor dres;
    if (ctx->saved_data["residual"].toBool())
      dres = torch::empty_like(x, torch::MemoryFormat::ChannelsLast);
    std::vector<double> sums;
    by_dtype(x, [&](auto t) { grad_stats<decltype(t)>(dy, y, x, dres, l, mean, sums); });
    // dx = w invstd (g - mean(g) - xhat mean(g xhat)), xhat = (x - mean) invstd.
    const double n = double(l.rows);
    std::vector<double> dw(l.c), a(l.c), b(l.c), c(l.c);
    for (std::int64_t ch = 0; ch < l.c; ++ch) {
      const double sg = sums[ch], sgx = sums[l.c + ch];
      dw[ch] = sgx * invstd[ch];
      a[ch] = w[ch] * invstd[ch];
      b[ch] = a[ch] * invstd[ch] * invstd[ch] * sgx / n;
      c[ch] = -a[ch] * sg / n + b[ch] * mean[ch];
    }
    Tensor dx;
    if (ctx->needs_input_grad(0)) {
      dx = torch::empty_like(x, torch::MemoryFormat::ChannelsLast);
      by_dtype(x, [&](auto t) { grad_input_all<decltype(t)>(dy, y, x, dx, l, a, b, c); });
    }
    const std::vector<double> db(sums.begin(), sums.begin() + l.c);
    torch::autograd::variable_list out(10);  // x, weight, bias, residual; the rest are not tensors
    out[0] = dx;
    out[1] = from_vector(dw, weight);
    out[2] = from_vector(db, weight);
    out[3] = dres;
    return out;
  }
};

std::atomic<bool> enabled{true};

}  // namespace

void set_batch_norm_act_cpu_enabled(bool on) { enabled = on; }

bool batch_norm_act_cpu_applies(const torch::Tensor& x, const torch::Tensor& residual,
                                const torch::Tensor& weight, const torch::Tensor& bias,
                                const torch::Tensor& running_mean,
                                const torch::Tensor& running_var) {
  if (!enabled || torch::jit::tracer::isTracing() || !x.defined() || !x.device().is_cpu() ||
      x.dim() != 4 || x.size(1) < 1 || !channels_last(x))
    return false;
  if (x.scalar_type() != torch::kFloat && x.scalar_type() != torch::kBFloat16) return false;
  for (const Tensor* t : {&weight, &bias, &running_mean, &running_var})
    if (!t->defined() || !t->device().is_cpu() || t->scalar_type() != torch::kFloat ||
        t->dim() != 1 || t->size(0) != x.size(1))
      return false;
  return !residual.defined() ||
         (residual.sizes() == x.sizes() && residual.scalar_type() == x.scalar_type() &&
          residual.device().is_cpu() && channels_last(residual));
}

bool affine_act_cpu_applies(const torch::Tensor& x, const torch::Tensor& residual) {
  if (torch::GradMode::is_enabled()) return false;
  const torch::Tensor c = torch::empty({x.defined() && x.dim() == 4 ? x.size(1) : 0});
  return batch_norm_act_cpu_applies(x, residual, c, c, c, c);
}

torch::Tensor affine_act_cpu(const torch::Tensor& x, const torch::Tensor& scale,
                             const torch::Tensor& shift, const torch::Tensor& residual, bool relu) {
  TORCH_CHECK(affine_act_cpu_applies(x, residual) && scale.numel() == x.size(1) &&
                  shift.numel() == x.size(1),
              "affine_act_cpu: inputs it does not take (", x.sizes(), ", ", x.scalar_type(), ")");
  const Layout l(x);
  Tensor y = torch::empty_like(x, torch::MemoryFormat::ChannelsLast);
  const std::vector<double> a = to_vector(scale), b = to_vector(shift);
  by_dtype(x, [&](auto t) { affine_all<decltype(t)>(x, residual, y, l, a, b, relu); });
  return y;
}

torch::Tensor batch_norm_act_cpu(const torch::Tensor& x, const torch::Tensor& weight,
                                 const torch::Tensor& bias, const torch::Tensor& residual,
                                 const torch::Tensor& running_mean,
                                 const torch::Tensor& running_var, double momentum, double eps,
                                 bool relu) {
  TORCH_CHECK(batch_norm_act_cpu_applies(x, residual, weight, bias, running_mean, running_var),
              "batch_norm_act_cpu: inputs it does not take (", x.sizes(), ", ", x.scalar_type(),
              ")");
  // A custom function's tensor inputs must be defined: without a residual, x stands in its
  // place (has_residual false) and gets no gradient from that slot.
  return BatchNormAct::apply(x, weight, bias, residual.defined() ? residual : x, residual.defined(),
                             running_mean, running_var, momentum, eps, relu);
}

}  // namespace airtrack::models
