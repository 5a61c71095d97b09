#pragma once
// The process's memory, from /proc/self/status (Linux): for the benchmarks' "peak RSS stays
// flat" checks and the chain's run summary. NaN where /proc is not available.

namespace airtrack {

/// Resident set size now (VmRSS), MiB.
double resident_mb();
/// Peak resident set size so far (VmHWM), MiB.
double peak_resident_mb();

}  // namespace airtrack
