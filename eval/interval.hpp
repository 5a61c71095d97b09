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
//
// The flight bootstrap (Efron & Tibshirani 1993, the cluster or block bootstrap) takes that
// dependence in: a ratio sum(num) / sum(den) over clusters (flights) is recomputed on
// `resamples` draws of as many clusters with replacement, and the interval is the draws'
// 2.5th and 97.5th percentiles. False positives come in runs (one building tracked for 95
// frames of one flight), so P and FPPI over flights can be far wider than over detections.

#include <cstdint>
#include <limits>
#include <vector>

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

/// One cluster's share of a ratio: num / den over every cluster together.
struct RatioPart {
  double num = 0, den = 0;
};

/// The percentile bootstrap interval (`level`, 0.95: the 2.5th and 97.5th percentiles) of
/// sum(num) / sum(den) over `parts` resampled with replacement `resamples` times; draws whose
/// den sums to 0 are left out. Seeded (splitmix64 from `seed`), so a rerun gives the same
/// interval. Both NaN for no parts, no resamples or no draw with den > 0. A usage error for a
/// negative num or den or a level outside (0, 1).
Interval bootstrap_ratio_interval(const std::vector<RatioPart>& parts, int resamples,
                                  std::uint64_t seed = 0, double level = 0.95);

/// One flight's counts behind P = TP / (TP + FP), R = TP / truth and FPPI = FP / frames.
struct FlightCounts {
  std::int64_t tp = 0, fp = 0, truth = 0, frames = 0;
};
struct FlightIntervals {
  Interval precision, recall, fppi;
};
/// The flight bootstrap intervals (bootstrap_ratio_interval, `resamples` draws) of P, R and FPPI.
FlightIntervals flight_intervals(const std::vector<FlightCounts>& flights, int resamples);

/// [lo, hi], or null when undefined.
Json to_json(const Interval& i);

}  // namespace airtrack::eval
