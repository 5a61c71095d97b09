#pragma once
// `airtrack eval align`: the alignment benchmark. For every successive pair with a
// generator sidecar, the corner error (px) of each method's frame t-1 -> t estimate against the
// true ground homography, on the four corners of the alignment crop (full-frame pixels), and the
// time each method takes per pair (images already loaded).

#include <cstdint>
#include <string>

#include "core/config.hpp"
#include "data/dataset.hpp"
#include "pipeline/aligner.hpp"

namespace airtrack::pipeline {

struct AlignMethodStats {
  double median_corner_error_px = 0, p95_corner_error_px = 0, mean_corner_error_px = 0;
  double ms_per_pair = 0;
  std::int64_t pairs = 0;
  /// Pairs where the method gave no estimate (scored as identity).
  std::int64_t failed = 0;
};

struct AlignEvalResult {
  AlignMethodStats flownet, lk, identity;
  std::int64_t pairs_without_truth = 0;  ///< skipped: no sidecar or frame gap > 1
};

/// Evaluates at most `max_pairs` pairs, spread evenly over the dataset's successive pairs.
/// FlowNet is skipped (pairs = 0) when the Aligner has no net.
AlignEvalResult evaluate_alignment(const data::Dataset& dataset, const Aligner& aligner,
                                   int max_pairs, bool progress = true);

/// {"flownet": {...}, "lk": {...}, "identity": {...}, "pairs_without_truth": n}.
Json to_json(const AlignEvalResult& r);

/// The table printed by the command.
std::string format_table(const AlignEvalResult& r);

}  // namespace airtrack::pipeline
