#include "core/memory.hpp"

#include <fstream>
#include <limits>
#include <string>

namespace airtrack {
namespace {

/// The value of `key` ("VmRSS:") in /proc/self/status, kB -> MiB.
double status_mb(const std::string& key) {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.compare(0, key.size(), key) == 0) return std::stod(line.substr(key.size())) / 1024.0;
  return std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

double resident_mb() { return status_mb("VmRSS:"); }
double peak_resident_mb() { return status_mb("VmHWM:"); }

}  // namespace airtrack
