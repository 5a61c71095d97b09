#include "eval/interval.hpp"

#include <algorithm>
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

Interval bootstrap_ratio_interval(const std::vector<RatioPart>& parts, int resamples,
                                  std::uint64_t seed, double level) {
  if (!(level > 0 && level < 1))
    usage_error("bootstrap_ratio_interval: level must lie in (0, 1), got " + std::to_string(level));
  for (const RatioPart& p : parts)
    if (!(p.num >= 0 && p.den >= 0))
      usage_error("bootstrap_ratio_interval: expected num, den >= 0, got " + std::to_string(p.num) +
                  ", " + std::to_string(p.den));
  if (parts.empty() || resamples <= 0) return {};
  // splitmix64: the same draws on every platform (std's distributions are not specified).
  std::uint64_t state = seed;
  const auto next = [&state] {
    std::uint64_t z = (state += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  const std::uint64_t n = parts.size();
  std::vector<double> ratios;
  ratios.reserve(std::size_t(resamples));
  for (int r = 0; r < resamples; ++r) {
    double num = 0, den = 0;
    for (std::uint64_t i = 0; i < n; ++i) {
      const RatioPart& p = parts[std::size_t(next() % n)];
      num += p.num, den += p.den;
    }
    if (den > 0) ratios.push_back(num / den);
  }
  if (ratios.empty()) return {};
  std::sort(ratios.begin(), ratios.end());
  const auto at = [&](double q) {
    return ratios[std::size_t(std::lround(q * double(ratios.size() - 1)))];
  };
  const double tail = (1 - level) / 2;
  return {at(tail), at(1 - tail)};
}

FlightIntervals flight_intervals(const std::vector<FlightCounts>& flights, int resamples) {
  std::vector<RatioPart> p, r, f;
  for (const FlightCounts& c : flights) {
    p.push_back({double(c.tp), double(c.tp + c.fp)});
    r.push_back({double(c.tp), double(c.truth)});
    f.push_back({double(c.fp), double(c.frames)});
  }
  return {bootstrap_ratio_interval(p, resamples), bootstrap_ratio_interval(r, resamples),
          bootstrap_ratio_interval(f, resamples)};
}

Json to_json(const Interval& i) {
  if (std::isnan(i.lo)) return nullptr;
  return Json::array({i.lo, i.hi});
}

}  // namespace airtrack::eval
