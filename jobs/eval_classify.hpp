#pragma once
// `airtrack eval classify`: a secondary classifier (its `train classify` checkpoint) on the
// entries of a detection bank, scored as its validation scores them.

#include <filesystem>
#include <string>

#include <c10/core/Device.h>

#include "train/classify_job.hpp"

namespace airtrack::jobs {

/// The classifier of `checkpoint` on the entries of `bank` (scoring >= the run's min_score):
/// split "val" = the flights the run held out (from the checkpoint, whatever the bank holds
/// now), "all" = every entry. A usage Error for another split, or "val" of a run that held out
/// nothing.
train::ClassifyEvalResult evaluate_classifier(const std::filesystem::path& checkpoint,
                                              const std::filesystem::path& bank,
                                              const std::string& split,
                                              c10::Device device = c10::Device(c10::kCPU));

/// The result as text: entries, flights, loss, P and R at the threshold and at the operating
/// threshold.
std::string format_result(const train::ClassifyEvalResult& r);

}  // namespace airtrack::jobs
