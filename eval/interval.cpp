#include "eval/interval.hpp"

#include <cmath>
#include <string>

#include "core/error.hpp"

namespace airtrack::eval {

Interval wilson_interval(std::int64_t k, std::int64_t n, double z) {
  if (k < 0 || n < 0 || k > n)
    usage_error("wilson_interval: expected 0 <= k <= n, got k " + std::to_string(k) + ", n " +
                std::to_string(n));
  if (n == 0) return {};
  const double nn = double(n), p = double(k) / nn, z2 = z * z;
  const double denom = 1 + z2 / nn;
  const double centre = (p + z2 / (2 * nn)) / denom;
  const double half = z / denom * std::sqrt(p * (1 - p) / nn + z2 / (4 * nn * nn));
  // Exact at the ends (k = 0 gives lo 0, k = n gives hi 1) up to rounding: clamp it away.
  return {k == 0 ? 0.0 : std::max(0.0, centre - half), k == n ? 1.0 : std::min(1.0, centre + half)};
}

Json to_json(const Interval& i) {
  if (std::isnan(i.lo)) return nullptr;
  return Json::array({i.lo, i.hi});
}

}  // namespace airtrack::eval
