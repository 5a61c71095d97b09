#include "core/runtime.hpp"

#include <malloc.h>

#include <thread>

#include <ATen/Parallel.h>
#include <spdlog/spdlog.h>
#include <torch/cuda.h>
#include <torch/utils.h>

#include "core/error.hpp"
#include "core/log.hpp"

namespace airtrack {

c10::Device parse_device(const std::string& text) {
  if (text == "cpu") return torch::kCPU;
  if (text.rfind("cuda", 0) != 0)
    usage_error("--device " + text + ": expected cpu, cuda or cuda:N");
  int index = 0;
  if (text.size() > 4) {
    const std::string rest = text.substr(4);
    if (rest.size() < 2 || rest[0] != ':' ||
        rest.find_first_not_of("0123456789", 1) != std::string::npos)
      usage_error("--device " + text + ": expected cpu, cuda or cuda:N");
    index = std::stoi(rest.substr(1));
  }
  if (!torch::cuda::is_available())
    usage_error("--device " + text + ": CUDA is not available (this LibTorch build or machine " +
                "has no CUDA device)");
  const int count = int(torch::cuda::device_count());
  if (index >= count)
    usage_error("--device " + text + ": only " + std::to_string(count) + " CUDA device(s)");
  return {torch::kCUDA, static_cast<c10::DeviceIndex>(index)};
}

int hardware_threads() {
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 1 : int(n);
}

void configure_allocator() {
  // LibTorch's CPU allocator calls malloc/free for every activation. glibc serves blocks over
  // its dynamic mmap threshold with fresh mmap()s, so every step of a training loop page-faults
  // (and zeroes) its whole activation memory again; for HRNet, whose thin layers are memory
  // bound, that was 40 % of the step (docs/BENCHMARKS.md). Keeping blocks up to the largest
  // threshold glibc allows (32 MiB) in the heap, and not trimming it, lets freed activations be
  // reused. The price: the process keeps its peak heap.
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
}

void apply_runtime(const RuntimeOptions& options) {
  init_logging(options.log_level);
  configure_allocator();
  if (options.threads < 0)
    usage_error("--threads " + std::to_string(options.threads) + ": expected >= 0");
  const int threads = options.threads == 0 ? hardware_threads() : options.threads;
  at::set_num_threads(threads);
  torch::manual_seed(options.seed);
  const c10::Device device = parse_device(options.device);
  spdlog::debug("runtime: {} intra-op threads, device {}, seed {}", threads, device.str(),
                options.seed);
}

}  // namespace airtrack
