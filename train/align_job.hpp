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
#include "train/trainer.hpp"

namespace airtrack::train {

struct AlignDataConfig {
  double val_fraction = 0.1;  ///< flights held out (data/split.hpp; paper: 90/10)
  int max_frame_gap = 1;      ///< successive frames for real pairs (data/split.hpp)
  int val_samples = 32;       ///< fixed validation pairs (same mix as training)
  int loader_threads = 1;     ///< background threads preparing batches
  int prefetch_batches = 4;   ///< batches prepared ahead of the step
  /// Decoded frames kept in memory (PNG decoding of full frames otherwise dominates small
  /// steps); 0 = no cache.
  int cache_mb = 2048;

  template <class V>
  void fields(V& v) {
    v("val_fraction", val_fraction, config::in_range(0.0, 0.9));
    v("max_frame_gap", max_frame_gap, config::in_range(1, 100));
    v("val_samples", val_samples, config::in_range(0, 100000));
    v("loader_threads", loader_threads, config::in_range(1, 64));
    v("prefetch_batches", prefetch_batches, config::in_range(1, 1024));
    v("cache_mb", cache_mb, config::in_range(0, 1 << 20));
  }
};

struct AlignConfig {
  static constexpr int kVersion = 1;
  int version = kVersion;
  std::int64_t seed = 0;  ///< data sampling and weight init
  int batch_size = 8;
  /// Confidence (sigmoid) a cell needs to enter the validation affine fit.
  double confidence_threshold = 0.5;
  data::ReaderConfig reader;
  AlignDataConfig data;
  data::AlignSampleParams sample;
  models::FlowNetOptions model;
  losses::FlowLossConfig loss;
  TrainerConfig trainer;

  template <class V>
  void fields(V& v) {
    v("version", version);
    v("seed", seed, config::at_least<std::int64_t>(0));
    v("batch_size", batch_size, config::in_range(1, 4096));
    v("confidence_threshold", confidence_threshold, config::in_range(0.0, 1.0));
    v("reader", reader);
    v("data", data);
    v("sample", sample);
    v("model", model);
    v("loss", loss);
    v("trainer", trainer);
  }
};

/// Cross-field checks (patch fits a multiple of the cell, etc.); a config Error.
void validate(const AlignConfig& config);

struct AlignTrainSummary {
  std::int64_t steps = 0;
  double final_loss = 0;
  double best_val = 0;  ///< best validation loss (NaN without validation)
  std::int64_t synthetic = 0, real = 0, rejected = 0;  ///< pairs drawn and LK pairs rejected
  double seconds = 0;
};

/// Trains into `out` (`config.resolved.json`, `metrics.jsonl`, `loss.png`,
/// `checkpoints/last.pt`, `checkpoints/best.pt`). Without `resume`, `out` must be empty or new.
/// `init` starts from another align checkpoint's weights.
AlignTrainSummary train_align(const AlignConfig& config, const std::filesystem::path& data_root,
                              const std::filesystem::path& out, bool resume,
                              c10::Device device = c10::Device(c10::kCPU),
                              const std::optional<std::filesystem::path>& init = std::nullopt);

/// Builds a FlowNet from a `train align` checkpoint (weights, eval mode, on `device`); its
/// config is returned through `config` when not null.
models::FlowNet load_flownet(const std::filesystem::path& checkpoint, c10::Device device,
                             AlignConfig* config = nullptr);

}  // namespace airtrack::train
