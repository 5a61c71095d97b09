#pragma once
// Timing helpers shared by the C++ benchmarks.

#include <chrono>

namespace airtrack::bench {

/// Mean seconds of `reps` calls of f after `warmup` untimed ones.
template <class F>
double mean_seconds(F&& f, int warmup, int reps) {
  for (int i = 0; i < warmup; ++i) f();
  const auto t = std::chrono::steady_clock::now();
  for (int i = 0; i < reps; ++i) f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count() / reps;
}

}  // namespace airtrack::bench
