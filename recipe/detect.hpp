#pragma once
// `airtrack train detect` (the primary and secondary detectors, paper III-B, IV): the run's
// config.

#include <cstdint>

#include "core/config.hpp"
#include "data/aot.hpp"
#include "data/det_crops.hpp"
#include "data/det_targets.hpp"
#include "data/split.hpp"
#include "eval/detection_metrics.hpp"
#include "eval/match.hpp"
#include "losses/det_loss.hpp"
#include "models/decode.hpp"
#include "models/detector.hpp"
#include "pipeline/alignment.hpp"
#include "recipe/run_config.hpp"
#include "recipe/trainer.hpp"

namespace airtrack::recipe {

struct DetectDataConfig {
  /// Flights held out (data::held_out_flights; paper: 90/10); 0 = no validation (best.pt is
  /// then the last checkpoint).
  double val_fraction = 0.1;
  int max_frame_gap = 1;     ///< which frames count as (t-1, t) pairs (data/split.hpp)
  int val_crops = 16;        ///< fixed validation crops (half around objects, half random)
  int val_frames = 16;       ///< full validation frames for P, R, FPPI (evenly spaced)
  int loader_threads = 1;    ///< threads preparing batches while the network trains
  int prefetch_batches = 4;  ///< batches prepared ahead of the step
  int cache_mb = 2048;       ///< decoded frames kept in memory; 0 = none
  /// Seed of the train / val flight split; -1: the run's seed. Runs that differ only in their
  /// seed (initialisation, crops) then hold out the same flights and compare on them.
  std::int64_t split_seed = -1;

  /// The split seed in force for a run seeded `seed`.
  std::int64_t split_seed_for(std::int64_t seed) const {
    return split_seed >= 0 ? split_seed : seed;
  }

  template <class V>
  void fields(V& v) {
    v("val_fraction", val_fraction, config::in_range(0.0, 0.9));
    v("max_frame_gap", max_frame_gap, config::in_range(1, 100));
    v("val_crops", val_crops, config::in_range(0, 100000));
    v("val_frames", val_frames, config::in_range(0, 100000));
    v("loader_threads", loader_threads, config::in_range(1, 64));
    v("prefetch_batches", prefetch_batches, config::in_range(1, 1024));
    v("cache_mb", cache_mb, config::in_range(0, 1 << 20));
    v("split_seed", split_seed, config::at_least<std::int64_t>(-1));
  }
};

/// Hard-negative mining during training (paper IV).
struct MiningConfig {
  bool enabled = true;
  double threshold = 0.2;  ///< detections scoring over this that match nothing are saved
  int top_k = 20;          ///< peaks decoded per crop
  eval::MatchParams match;

  template <class V>
  void fields(V& v) {
    v("enabled", enabled);
    v("threshold", threshold, config::in_range(0.0, 1.0));
    v("top_k", top_k, config::in_range(1, 10000));
    v("match", match);
  }
};

struct DetectValConfig {
  models::DecodeOptions decode;
  eval::DetectionMetricsParams metrics;

  template <class V>
  void fields(V& v) {
    v("decode", decode);
    v("metrics", metrics);
  }
};

struct DetectConfig {
  static constexpr const char* kKind = "detect";
  static constexpr int kVersion = 1;
  int version = kVersion;
  std::int64_t seed = 0;  ///< data sampling and weight init
  int batch_size = 8;
  data::ReaderConfig reader;
  DetectDataConfig data;
  pipeline::DetectAlignConfig alignment;
  data::CropParams crops;
  data::TargetParams targets;
  models::DetectorOptions model;
  losses::DetLossConfig loss;
  MiningConfig mining;
  DetectValConfig validation;
  TrainerConfig trainer;

  /// The run's train / val flights (data::held_out_flights): data.split_seed, else the seed.
  data::SplitParams split() const {
    return {data.val_fraction, std::uint64_t(data.split_seed_for(seed))};
  }

  template <class V>
  void fields(V& v) {
    v("version", version);
    v("seed", seed, config::at_least<std::int64_t>(0));
    v("batch_size", batch_size, config::in_range(1, 4096));
    v("reader", reader);
    v("data", data);
    v("alignment", alignment);
    v("crops", crops);
    v("targets", targets);
    v("model", model);
    v("loss", loss);
    v("mining", mining);
    v("validation", validation);
    v("trainer", trainer);
  }
};

/// Cross-field checks (crop shares, backbone stages, stride, alignment checkpoint); a config
/// Error naming the field.
void validate(const DetectConfig& config);

}  // namespace airtrack::recipe
