#pragma once
// `airtrack eval align`: a trained FlowNet (its `train align` checkpoint), LK + RANSAC and the
// identity scored against the generator's true homographies (pipeline/align_eval.hpp).

#include <filesystem>
#include <string>

#include <c10/core/Device.h>

#include "pipeline/align_eval.hpp"
#include "pipeline/aligner.hpp"

namespace airtrack::jobs {

struct AlignEvalOptions {
  std::string split = "val";         ///< "val": the flights the align run held out; "all"
  int max_pairs = 200;               ///< pairs evaluated, spread evenly (0 = all)
  double confidence_threshold = -1;  ///< -1: the checkpoint config's
  int passes = pipeline::AlignerParams{}.passes;          ///< FlowNet passes (pipeline::Aligner)
  std::string refine = pipeline::AlignerParams{}.refine;  ///< "image" or "features"
  /// The first pass's crop scale (pipeline::AlignerParams::first_pass_scale).
  double first_pass_scale = pipeline::AlignerParams{}.first_pass_scale;
  /// FlowNet's precision (fp32, bf16, fp16, auto); channels-last unless fp32.
  std::string precision = "fp32";
};

/// The Aligner of `checkpoint` (its LK settings, the confidence threshold) on the pairs of
/// `data_root`'s flights of `options.split` (the align run's split, data::held_out_flights).
/// An input Error naming the dataset when the split has no flight.
pipeline::AlignEvalResult evaluate_aligner(const std::filesystem::path& checkpoint,
                                           const std::filesystem::path& data_root,
                                           const AlignEvalOptions& options, c10::Device device);

}  // namespace airtrack::jobs
