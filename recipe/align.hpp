#pragma once
// `airtrack train align` (FlowNet, paper III-A): the run's config.

#include <cstdint>

#include "core/config.hpp"
#include "data/align_samples.hpp"
#include "data/aot.hpp"
#include "data/split.hpp"
#include "losses/flow_loss.hpp"
#include "models/flownet.hpp"
#include "recipe/run_config.hpp"
#include "recipe/trainer.hpp"

namespace airtrack::recipe {

struct AlignDataConfig {
  /// Flights held out (data::held_out_flights; paper: 90/10); 0 = no validation (best.pt is
  /// then the last checkpoint).
  double val_fraction = 0.1;
  int max_frame_gap = 1;     ///< successive frames for real pairs (data/split.hpp)
  int val_samples = 32;      ///< fixed validation pairs (same mix as training)
  int loader_threads = 1;    ///< background threads preparing batches
  int prefetch_batches = 4;  ///< batches prepared ahead of the step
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
  static constexpr const char* kKind = "align";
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

  /// The run's train / val flights (data::held_out_flights).
  data::SplitParams split() const { return {data.val_fraction, std::uint64_t(seed)}; }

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

}  // namespace airtrack::recipe
