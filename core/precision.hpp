#pragma once
// Numeric precision of the networks' forward passes: fp32, or
// mixed precision through LibTorch autocast with fp32 master weights (bf16 on CPUs with
// AVX512-BF16 or AMX, bf16 / fp16 on CUDA). Autocast runs the convolutions and matrix products
// in the lower precision and leaves the rest in the inputs' dtype; callers convert outputs to fp32
// before losses and decoding, so every loss and every score is computed in fp32.

#include <string>

#include <c10/core/Device.h>
#include <c10/core/ScalarType.h>

namespace airtrack {

enum class Precision { kFp32, kBf16, kFp16 };

/// "fp32", "bf16", "fp16".
std::string precision_name(Precision p);

/// True when this CPU runs bf16 matrix products natively (the cpuid bits of AVX512-BF16 or
/// AMX-BF16); oneDNN then uses them under bf16 autocast.
bool cpu_has_native_bf16();

/// The precision a `precision` setting means on `device`: "fp32", "bf16", "fp16", or "auto"
/// (bf16 on a CPU with native bf16, fp32 on other CPUs and on CUDA). A config Error naming
/// `field` for another value, and for fp16 on the CPU (CPU autocast has no fp16).
Precision resolve_precision(const std::string& setting, c10::Device device,
                            const std::string& field);

/// Checks a setting without a device (config validation): one of auto, fp32, bf16, fp16.
void validate_precision(const std::string& setting, const std::string& field);

/// Autocast on `device` to `p` for the guard's lifetime, like `with torch.autocast(...)`:
/// enables it, sets the dtype and the nesting level, and restores all of it (clearing the cast
/// cache at the outermost exit). fp32 changes nothing. Thread-local, as autocast's state.
class AutocastGuard {
 public:
  AutocastGuard(c10::Device device, Precision p);
  ~AutocastGuard();
  AutocastGuard(const AutocastGuard&) = delete;
  AutocastGuard& operator=(const AutocastGuard&) = delete;

 private:
  bool active_ = false, cuda_ = false, was_enabled_ = false;
  c10::ScalarType was_dtype_ = c10::ScalarType::Undefined;
};

}  // namespace airtrack
