#pragma once
// `airtrack train classify` (the secondary classifier, paper III-D): the run's config.

#include <cstdint>

#include "core/config.hpp"
#include "data/cls_crops.hpp"
#include "losses/cls_loss.hpp"
#include "models/classifier.hpp"
#include "recipe/run_config.hpp"
#include "recipe/trainer.hpp"

namespace airtrack::recipe {

struct ClassifyDataConfig {
  /// Share of the bank's flights held out (whole flights); 0 = no validation (best.pt is then
  /// the last checkpoint, the filter threshold validation.threshold).
  double val_fraction = 0.2;
  double min_score = 0;  ///< entries whose detector score is below this are ignored
  /// Share of each training batch drawn from true positives (the rest: false positives).
  double positive_fraction = 0.5;
  int cache_mb = 2048;       ///< decoded frames kept in memory; 0 = none
  int loader_threads = 1;    ///< threads preparing batches while the network trains
  int prefetch_batches = 4;  ///< batches prepared ahead of the step

  template <class V>
  void fields(V& v) {
    v("val_fraction", val_fraction, config::in_range(0.0, 0.9));
    v("min_score", min_score, config::in_range(0.0, 1.0));
    v("positive_fraction", positive_fraction, config::in_range(0.0, 1.0));
    v("cache_mb", cache_mb, config::in_range(0, 1 << 20));
    v("loader_threads", loader_threads, config::in_range(1, 64));
    v("prefetch_batches", prefetch_batches, config::in_range(1, 1024));
  }
};

struct ClassifyValConfig {
  double target_recall = 0.98;  ///< the operating threshold keeps this share of the aircraft
  double threshold = 0.5;       ///< P and R are also reported here (and the fallback threshold)

  template <class V>
  void fields(V& v) {
    v("target_recall", target_recall, config::in_range(1e-6, 1.0));
    v("threshold", threshold, config::in_range(0.0, 1.0));
  }
};

struct ClassifyConfig {
  static models::ClassifierOptions balanced_model() {
    models::ClassifierOptions o;
    o.prior = 0.5;
    return o;
  }

  static constexpr const char* kKind = "classify";
  static constexpr int kVersion = 1;
  int version = kVersion;
  std::int64_t seed = 0;  ///< flight split, batch sampling, augmentation and weight init
  int batch_size = 64;
  ClassifyDataConfig data;
  /// Channels: 1 = crop of I_t; 2 = plus the same window of I_{t-1} aligned onto I_t. Must equal
  /// model.trunk.in_channels.
  int frames = 2;
  data::ClsCropParams crops;
  data::ClsAugmentParams augment;
  /// ResNet-18 on the pair. The prior 0.5 and the loss's alpha 0.5 match balanced batches
  /// (positive_fraction 0.5): RetinaNet's 0.1 / 0.25 assume mostly negatives, and would only
  /// bias the probabilities towards "false positive" here (configs/classify/paper.json keeps
  /// the paper's FP-heavy batches with RetinaNet's values).
  models::ClassifierOptions model = balanced_model();
  losses::ClsLossConfig loss{/*alpha=*/0.5, /*gamma=*/2.0};
  ClassifyValConfig validation;
  TrainerConfig trainer;

  template <class V>
  void fields(V& v) {
    v("version", version);
    v("seed", seed, config::at_least<std::int64_t>(0));
    v("batch_size", batch_size, config::in_range(1, 4096));
    v("data", data);
    v("frames", frames, config::in_range(1, 2));
    v("crops", crops);
    v("augment", augment);
    v("model", model);
    v("loss", loss);
    v("validation", validation);
    v("trainer", trainer);
  }
};

/// Cross-field checks (frames vs model.trunk.in_channels, the trunk's stages); a config Error
/// naming the field.
void validate(const ClassifyConfig& config);

}  // namespace airtrack::recipe
