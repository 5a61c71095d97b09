#pragma once
// `airtrack train align`: trains FlowNet (paper section III-A) with the common trainer.
// Data: training pairs from data/align_samples.hpp on the train flights (data/split.hpp), a
// fixed set of validation pairs from the val flights; each step's batch is drawn from a
// generator seeded by (seed, step), by background threads, so resumed runs see the same data.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include <c10/core/Device.h>

#include "core/config.hpp"
#include "data/align_samples.hpp"
#include "data/aot.hpp"
#include "losses/flow_loss.hpp"
#include "models/flownet.hpp"
#include "recipe/align.hpp"
#include "train/trainer.hpp"

namespace airtrack::train {

struct AlignTrainSummary {
  std::int64_t steps = 0;
  double final_loss = 0;
  double best_val = 0;  ///< best validation loss (NaN without validation)
  std::int64_t synthetic = 0, real = 0, rejected = 0;  ///< pairs drawn and LK pairs rejected
  std::int64_t skipped_frames = 0;  ///< unreadable frames skipped (reader.missing_images)
  double seconds = 0;
};

/// One line: steps, time, losses and the pairs drawn.
std::string format_summary(const AlignTrainSummary& s);

/// Trains into `out` (`config.resolved.json`, `metrics.jsonl`, `loss.png`,
/// `checkpoints/last.pt`, `checkpoints/best.pt`). Without `resume`, `out` must be empty or new.
/// `init` starts from another align checkpoint's weights.
AlignTrainSummary train_align(const recipe::AlignConfig& config,
                              const std::filesystem::path& data_root,
                              const std::filesystem::path& out, bool resume,
                              c10::Device device = c10::Device(c10::kCPU),
                              const std::optional<std::filesystem::path>& init = std::nullopt);

}  // namespace airtrack::train
