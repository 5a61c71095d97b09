#pragma once
// Binary classification metrics of the secondary classifier (paper III-D): precision and recall
// of scored samples at a threshold, and the operating threshold that keeps a target recall (the
// classifier rejects false positives, so it is run where it loses almost no aircraft).
//
//   a sample is predicted "aircraft" when score >= threshold (ties count as aircraft)
//   P = TP / (TP + FP)   undefined (NaN, JSON null) when nothing is predicted aircraft
//   R = TP / (TP + FN)   undefined when there are no positives

#include <cstdint>
#include <limits>
#include <vector>

#include "core/config.hpp"

namespace airtrack::eval {

struct BinaryCounts {
  double threshold = 0.5;
  std::int64_t tp = 0, fp = 0, tn = 0, fn = 0;

  std::int64_t positives() const { return tp + fn; }
  std::int64_t negatives() const { return fp + tn; }
  double precision() const;
  double recall() const;
};

/// Counts of `scores` against `labels` (1 = aircraft, 0 = not; same length) at `threshold`.
BinaryCounts count_at(const std::vector<float>& scores, const std::vector<int>& labels,
                      double threshold);

/// The highest threshold whose recall is >= target_recall, target_recall in (0, 1]: the k-th
/// highest score of a positive, k = ceil(target_recall * positives) (computed with a 1e-9 slack,
/// so 0.98 * 50 is 49, not 50 by rounding). NaN without positives. E.g. scores {0.9, 0.8, 0.7,
/// 0.4, 0.3}, labels {1, 0, 1, 1, 0}: target 0.66 -> 0.7 (R = 2/3), target 0.98 -> 0.4 (R = 1).
double operating_threshold(const std::vector<float>& scores, const std::vector<int>& labels,
                           double target_recall);

/// `threshold`, P, R, TP, FP, TN, FN (P and R null when undefined).
Json to_json(const BinaryCounts& c);

}  // namespace airtrack::eval
