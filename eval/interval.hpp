#pragma once
// Confidence intervals of the rates the evaluation reports (P, R, EDR, P(track) per range bin).
//
// The Wilson score interval (Wilson 1927; Brown, Cai & DasGupta 2001 recommend it over the normal
// approximation, which collapses to a point at 0 % and 100 % and leaves [0, 1] for small n):
//   centre = (p + z^2 / 2n) / (1 + z^2 / n),
//   half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2),
// with p = k / n. It treats the n trials as independent; the frames of one encounter are not
// (a model that misses an aircraft at 900 m misses it in all its frames), so the reports give the
// number of encounters behind each figure beside it: read an interval over 3,000 frames of 5
// encounters as the interval of 5, not of 3,000.

#include <cstdint>
#include <limits>

#include "core/config.hpp"

namespace airtrack::eval {

/// A two-sided interval of a proportion; both NaN when it has no trials.
struct Interval {
  double lo = std::numeric_limits<double>::quiet_NaN();
  double hi = std::numeric_limits<double>::quiet_NaN();
};

/// The Wilson score interval of k successes in n trials at `z` standard deviations (1.96: 95 %).
/// A usage error for k < 0, n < 0 or k > n.
Interval wilson_interval(std::int64_t k, std::int64_t n, double z = 1.959963984540054);

/// [lo, hi], or null when undefined.
Json to_json(const Interval& i);

}  // namespace airtrack::eval
