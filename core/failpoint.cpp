#include "core/failpoint.hpp"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <string>

namespace airtrack {
namespace {

struct Armed {
  std::string name;  ///< "" when AIRTRACK_FAILPOINT is unset
  long hit = 1;      ///< the hit that kills
};

const Armed& armed() {
  static const Armed a = [] {
    Armed r;
    const char* env = std::getenv("AIRTRACK_FAILPOINT");
    if (!env) return r;
    r.name = env;
    const auto colon = r.name.find(':');
    if (colon != std::string::npos) {
      r.hit = std::max(1L, std::strtol(r.name.c_str() + colon + 1, nullptr, 10));
      r.name.resize(colon);
    }
    return r;
  }();
  return a;
}

}  // namespace

void failpoint(const char* name) {
  const Armed& a = armed();
  if (a.name.empty() || a.name != name) return;
  static std::atomic<long> hits{0};
  if (++hits == a.hit) ::kill(::getpid(), SIGKILL);
}

}  // namespace airtrack
