#include "core/precision.hpp"

#include <cpuid.h>

#include <ATen/autocast_mode.h>

#include "core/error.hpp"

namespace airtrack {

std::string precision_name(Precision p) {
  switch (p) {
    case Precision::kBf16:
      return "bf16";
    case Precision::kFp16:
      return "fp16";
    default:
      return "fp32";
  }
}

bool cpu_has_native_bf16() {
#if defined(__x86_64__) || defined(__i386__)
  unsigned a = 0, b = 0, c = 0, d = 0;
  if (__get_cpuid_max(0, nullptr) < 7) return false;
  __cpuid_count(7, 0, a, b, c, d);
  const bool amx_bf16 = (d >> 22) & 1u;
  const unsigned max_sub = a;
  bool avx512_bf16 = false;
  if (max_sub >= 1) {
    __cpuid_count(7, 1, a, b, c, d);
    avx512_bf16 = (a >> 5) & 1u;
  }
  return amx_bf16 || avx512_bf16;
#else
  return false;
#endif
}

void validate_precision(const std::string& setting, const std::string& field) {
  if (setting != "auto" && setting != "fp32" && setting != "bf16" && setting != "fp16")
    config_error(field + ": expected auto, fp32, bf16 or fp16, got '" + setting + "'");
}

Precision resolve_precision(const std::string& setting, c10::Device device,
                            const std::string& field) {
  validate_precision(setting, field);
  if (setting == "fp32") return Precision::kFp32;
  if (setting == "bf16") return Precision::kBf16;
  if (setting == "fp16") {
    if (!device.is_cuda())
      config_error(field + ": fp16 needs a CUDA device (CPU autocast has bf16 only), got " +
                   "device " + device.str());
    return Precision::kFp16;
  }
  // auto: bf16 where the CPU has it natively; CUDA stays fp32 unless asked (bf16 needs Ampere
  // or newer, fp16 a loss scale: a choice the user makes).
  return device.is_cpu() && cpu_has_native_bf16() ? Precision::kBf16 : Precision::kFp32;
}

AutocastGuard::AutocastGuard(c10::Device device, Precision p) {
  if (p == Precision::kFp32) return;
  active_ = true;
  cuda_ = device.is_cuda();
  const c10::ScalarType dtype = p == Precision::kBf16 ? at::kBFloat16 : at::kHalf;
  if (cuda_) {
    was_enabled_ = at::autocast::is_enabled();
    was_dtype_ = at::autocast::get_autocast_gpu_dtype();
    at::autocast::set_enabled(true);
    at::autocast::set_autocast_gpu_dtype(dtype);
  } else {
    was_enabled_ = at::autocast::is_cpu_enabled();
    was_dtype_ = at::autocast::get_autocast_cpu_dtype();
    at::autocast::set_cpu_enabled(true);
    at::autocast::set_autocast_cpu_dtype(dtype);
  }
  at::autocast::increment_nesting();
}

AutocastGuard::~AutocastGuard() {
  if (!active_) return;
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
  if (cuda_) {
    at::autocast::set_enabled(was_enabled_);
    at::autocast::set_autocast_gpu_dtype(was_dtype_);
  } else {
    at::autocast::set_cpu_enabled(was_enabled_);
    at::autocast::set_autocast_cpu_dtype(was_dtype_);
  }
}

}  // namespace airtrack
