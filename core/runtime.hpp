#pragma once
// Process-wide runtime settings every subcommand accepts: threads, device, seed, log level.

#include <cstdint>
#include <string>

#include <c10/core/Device.h>

namespace airtrack {

struct RuntimeOptions {
  int threads = 0;             ///< intra-op threads; 0 = all hardware threads
  std::string device = "cpu";  ///< cpu | cuda | cuda:N
  std::uint64_t seed = 0;
  bool seed_given = false;  ///< --seed was on the command line (it then overrides configs' seeds)
  std::string log_level = "info";
};

/// "cpu", "cuda", "cuda:N" -> a c10::Device (= torch::Device). A usage Error for anything else, and
/// for CUDA when this LibTorch build or machine has no CUDA device.
c10::Device parse_device(const std::string& text);

/// Applies the options: logging, LibTorch's thread count (it starts with one here: see
/// runtime.cpp), the global seeds; checks the device. Logs what it chose.
/// Tunes CPU memory for tensor workloads: glibc malloc settings and a caching CPU allocator for
/// LibTorch, so a training loop reuses its activation memory instead of page-faulting it in
/// every step (see runtime.cpp). `apply_runtime` calls it; benchmarks and tests may too.
void configure_allocator();

void apply_runtime(const RuntimeOptions& options);

/// Has jemalloc (the airtrack command's malloc: apps/jemalloc_conf.cpp) give pages back to the
/// system once they have been idle about `decay_ms`, in every arena now and later; false, and
/// nothing changes, when the process runs on another malloc. The command keeps freed pages for
/// ever (PyTorch's CPU guide: no page fault when they are used again; the chain runs 1.26x faster
/// with it), but kept for ever the pages a training run's loaders free grew a resumed detector
/// run by 7.5 MB a step, to 23 GB; given back after 5 s it stays at 3.6 GB, no slower
/// (docs/bench/malloc.md). `airtrack train` calls it.
bool return_idle_malloc_pages(int decay_ms);

/// The number of hardware threads (at least 1).
int hardware_threads();

}  // namespace airtrack
