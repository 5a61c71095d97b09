#include "core/runtime.hpp"

#include <malloc.h>
#include <unistd.h>

#include <map>
#include <mutex>
#include <string>
#include <unordered_map>

#include <thread>

#include <ATen/Parallel.h>
#include <c10/core/Allocator.h>
#include <c10/core/CPUAllocator.h>
#include <c10/core/impl/alloc_cpu.h>
#include <spdlog/spdlog.h>
#include <torch/cuda.h>
#include <torch/utils.h>

#include "core/error.hpp"
#include "core/log.hpp"

// jemalloc's control interface, when the process runs on jemalloc (weak: null otherwise).
extern "C" int mallctl(const char* name, void* oldp, std::size_t* oldlenp, void* newp,
                       std::size_t newlen) __attribute__((weak));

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

namespace {

/// A CPU allocator that keeps freed blocks of 256 KiB and more for reuse, by exact (rounded)
/// size, instead of returning them to the system. A training or inference loop allocates the
/// same activation sizes every step; with the default allocator each large block is a fresh
/// mmap whose pages fault (and are zeroed) again on first touch, which for HRNet's thin,
/// memory-bound layers cost as much as the arithmetic (docs/BENCHMARKS.md). Cached bytes are
/// capped at a quarter of physical memory; past the cap blocks are freed. Thread-safe.
class CachingCpuAllocator final : public c10::Allocator {
 public:
  c10::DataPtr allocate(std::size_t n) const override {
    const std::size_t size = rounded(n);
    void* p = nullptr;
    if (size >= kMinCached) {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto it = free_.find(size);
      if (it != free_.end()) {
        p = it->second;
        free_.erase(it);
        cached_ -= size;
      }
    }
    if (!p) p = c10::alloc_cpu(size);
    if (size >= kMinCached) {
      std::lock_guard<std::mutex> lock(mutex_);
      sizes_[p] = size;
    }
    return {p, p, &release, c10::Device(c10::kCPU)};
  }

  // oneDNN allocates through raw_allocate / raw_deallocate, which need the context to be the
  // pointer itself (it is) and one deleter for every block.
  c10::DeleterFnPtr raw_deleter() const override { return &release; }

  static CachingCpuAllocator& instance() {
    static auto* a = new CachingCpuAllocator;  // never destroyed: tensors may outlive statics
    return *a;
  }

 private:
  static constexpr std::size_t kMinCached = 256 << 10, kRound = 64 << 10;

  static std::size_t rounded(std::size_t n) {
    return n < kMinCached ? n : (n + kRound - 1) / kRound * kRound;
  }

  static void release(void* p) {
    CachingCpuAllocator& a = instance();
    std::unique_lock<std::mutex> lock(a.mutex_);
    const auto it = a.sizes_.find(p);
    if (it == a.sizes_.end()) {  // a small block: never cached
      lock.unlock();
      c10::free_cpu(p);
      return;
    }
    const std::size_t size = it->second;
    a.sizes_.erase(it);
    if (a.cached_ + size > a.cap_) {
      lock.unlock();
      c10::free_cpu(p);
      return;
    }
    a.free_.emplace(size, p);
    a.cached_ += size;
  }

  CachingCpuAllocator()
      : cap_(std::size_t(sysconf(_SC_PHYS_PAGES)) * std::size_t(sysconf(_SC_PAGE_SIZE)) / 4) {}

  mutable std::mutex mutex_;
  mutable std::multimap<std::size_t, void*> free_;        ///< size -> cached block
  mutable std::unordered_map<void*, std::size_t> sizes_;  ///< live large block -> its size
  mutable std::size_t cached_ = 0;
  std::size_t cap_;
};

}  // namespace

void configure_allocator() {
  // Small blocks: glibc serves blocks over its dynamic mmap threshold with fresh mmap()s; keep
  // them in the heap (up to the largest threshold it allows, 32 MiB) and do not trim it.
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  // Large blocks (activations): reuse them across steps.
  c10::SetCPUAllocator(&CachingCpuAllocator::instance(), /*priority=*/100);
}

bool return_idle_malloc_pages(int decay_ms) {
  if (!mallctl) return false;
  ssize_t ms = decay_ms;
  // The default of arenas made later, then every arena made so far (an index not in use fails).
  bool ok = mallctl("arenas.dirty_decay_ms", nullptr, nullptr, &ms, sizeof ms) == 0 &&
            mallctl("arenas.muzzy_decay_ms", nullptr, nullptr, &ms, sizeof ms) == 0;
  unsigned arenas = 0;
  std::size_t len = sizeof arenas;
  ok = ok && mallctl("arenas.narenas", &arenas, &len, nullptr, 0) == 0;
  for (unsigned i = 0; ok && i < arenas; ++i)
    for (const char* what : {"dirty_decay_ms", "muzzy_decay_ms"}) {
      const std::string name = "arena." + std::to_string(i) + "." + what;
      mallctl(name.c_str(), nullptr, nullptr, &ms, sizeof ms);
    }
  ssize_t now = 0;
  len = sizeof now;
  ok = ok && mallctl("arena.0.dirty_decay_ms", &now, &len, nullptr, 0) == 0 && now == ms;
  if (ok) spdlog::debug("malloc: jemalloc gives idle pages back after {} ms", decay_ms);
  return ok;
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
