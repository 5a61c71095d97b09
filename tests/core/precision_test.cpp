// Precision settings and the autocast guard (core/precision.hpp): what each setting resolves to,
// the errors, and that the guard turns CPU autocast on for its scope only (nested too).
#include "core/precision.hpp"

#include <fstream>
#include <string>

#include <ATen/autocast_mode.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.hpp"

namespace airtrack {
namespace {

TEST(Precision, SettingsResolveOnTheCpu) {
  const c10::Device cpu(c10::kCPU);
  EXPECT_EQ(resolve_precision("fp32", cpu, "f"), Precision::kFp32);
  EXPECT_EQ(resolve_precision("bf16", cpu, "f"), Precision::kBf16);
  EXPECT_EQ(resolve_precision("auto", cpu, "f"),
            cpu_has_native_bf16() ? Precision::kBf16 : Precision::kFp32);
  EXPECT_EQ(precision_name(Precision::kBf16), "bf16");
  EXPECT_EQ(precision_name(Precision::kFp16), "fp16");
  EXPECT_EQ(precision_name(Precision::kFp32), "fp32");
}

TEST(Precision, BadSettingsAreConfigErrorsNamingTheField) {
  const c10::Device cpu(c10::kCPU);
  try {
    resolve_precision("fp16", cpu, "trainer.precision");
    FAIL() << "fp16 on the CPU must be an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kConfig);
    EXPECT_NE(std::string(e.what()).find("trainer.precision"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("CUDA"), std::string::npos) << e.what();
  }
  try {
    validate_precision("int8", "inference.precision");
    FAIL() << "int8 must be an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()),
              "inference.precision: expected auto, fp32, bf16 or fp16, got 'int8'");
  }
}

TEST(Precision, NativeBf16MatchesTheCpuFlags) {
  // /proc/cpuinfo names the same cpuid bits: avx512_bf16 or amx_bf16.
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  bool flag = false;
  while (std::getline(in, line))
    if (line.rfind("flags", 0) == 0) {
      flag = line.find(" avx512_bf16") != std::string::npos ||
             line.find(" amx_bf16") != std::string::npos;
      break;
    }
  EXPECT_EQ(cpu_has_native_bf16(), flag);
}

TEST(Precision, AutocastGuardRunsMatmulsInBf16ForItsScopeOnly) {
  const torch::Tensor a = torch::rand({4, 4}), b = torch::rand({4, 4});
  ASSERT_FALSE(at::autocast::is_cpu_enabled());
  {
    AutocastGuard outer(torch::kCPU, Precision::kBf16);
    EXPECT_TRUE(at::autocast::is_cpu_enabled());
    EXPECT_EQ(torch::mm(a, b).scalar_type(), torch::kBFloat16);
    EXPECT_EQ((a + b).scalar_type(), torch::kFloat);  // not a lower-precision op
    {
      AutocastGuard inner(torch::kCPU, Precision::kBf16);
      EXPECT_EQ(torch::mm(a, b).scalar_type(), torch::kBFloat16);
    }
    EXPECT_TRUE(at::autocast::is_cpu_enabled());  // the inner guard restored the outer state
    {
      AutocastGuard none(torch::kCPU, Precision::kFp32);  // changes nothing
      EXPECT_EQ(torch::mm(a, b).scalar_type(), torch::kBFloat16);
    }
  }
  EXPECT_FALSE(at::autocast::is_cpu_enabled());
  EXPECT_EQ(torch::mm(a, b).scalar_type(), torch::kFloat);
  // The bf16 product is the fp32 one to bf16's 8 significant bits.
  torch::Tensor lo;
  {
    AutocastGuard g(torch::kCPU, Precision::kBf16);
    lo = torch::mm(a, b);
  }
  const torch::Tensor hi = torch::mm(a, b);
  EXPECT_LT(((lo.to(torch::kFloat) - hi).abs() / hi.abs()).max().item<double>(), 1.6e-2);
}

}  // namespace
}  // namespace airtrack
