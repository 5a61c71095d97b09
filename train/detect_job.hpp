#pragma once
// `airtrack train detect`: trains a primary or secondary detector (paper III-B and IV) with the
// common trainer (train/trainer.hpp).
//
// Data: pairs (t-1, t) of the train flights (data/split.hpp). Each sample is a crop of frame t
// and the same crop of frame t-1 warped onto t (the alignment: the generator's true homography,
// LK + RANSAC, or a trained FlowNet; `alignment.mode`, kept for ablations). A batch is 50 %
// random crops, 25 % crops around hard false positives from the bank, 25 % around true objects
// (data/det_crops.hpp). Targets: data/det_targets.hpp; losses: losses/det_loss.hpp.
//
// Hard negatives: every training step's detections over `mining.threshold` that match no object
// of their crop (AOT extended IoU, eval/match.hpp) go into `<out>/hard_negatives.bank`
// (data/hard_negative_bank.hpp). A batch of epoch e samples only entries found before epoch e
// (paper: "sampled in later epochs"), so batches stay a pure function of the step, and a resumed
// run rewinds the bank to its checkpoint and replays exactly.
//
// Validation on the held-out flights after every epoch: the losses on a fixed set of crops, and
// P, R, FPPI on full frames at `validation.metrics.score_threshold`.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include <c10/core/Device.h>

#include "core/config.hpp"
#include "data/aot.hpp"
#include "data/det_crops.hpp"
#include "data/det_targets.hpp"
#include "eval/detection_metrics.hpp"
#include "eval/match.hpp"
#include "losses/det_loss.hpp"
#include "models/decode.hpp"
#include "models/detector.hpp"
#include "train/aligned_pairs.hpp"
#include "train/trainer.hpp"

namespace airtrack::train {

struct DetectDataConfig {
  double val_fraction = 0.1;  ///< flights held out (paper: 90/10)
  int max_frame_gap = 1;      ///< which frames count as (t-1, t) pairs (data/split.hpp)
  int val_crops = 16;         ///< fixed validation crops (half around objects, half random)
  int val_frames = 16;        ///< full validation frames for P, R, FPPI (evenly spaced)
  int loader_threads = 1;     ///< threads preparing batches while the network trains
  int prefetch_batches = 4;   ///< batches prepared ahead of the step
  int cache_mb = 2048;        ///< decoded frames kept in memory; 0 = none
  /// Seed of the train / val flight split; -1: the run's seed. Runs that differ only in their
  /// seed (initialisation, crops) then hold out the same flights and compare on them.
  std::int64_t split_seed = -1;

  /// The split seed in force for a run seeded `seed`.
  std::int64_t split_seed_for(std::int64_t seed) const { return split_seed >= 0 ? split_seed : seed; }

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
  static constexpr int kVersion = 1;
  int version = kVersion;
  std::int64_t seed = 0;  ///< data sampling and weight init
  int batch_size = 8;
  data::ReaderConfig reader;
  DetectDataConfig data;
  DetectAlignConfig alignment;
  data::CropParams crops;
  data::TargetParams targets;
  models::DetectorOptions model;
  losses::DetLossConfig loss;
  MiningConfig mining;
  DetectValConfig validation;
  TrainerConfig trainer;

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

struct DetectTrainSummary {
  std::int64_t steps = 0;
  double final_loss = 0;
  double best_val = 0;             ///< best validation loss (NaN without validation)
  std::size_t bank_size = 0;       ///< hard negatives in the bank at the end
  std::size_t mined_size = 0;      ///< false positives taken from a mined bank (--bank)
  Json last_val = Json::object();  ///< the last validation line (losses, P, R, FPPI)
  double seconds = 0;
};

/// Trains into `out` (`config.resolved.json`, `metrics.jsonl`, `loss.png`, `checkpoints/`,
/// `hard_negatives.bank`, `log.txt`). Without `resume`, `out` must be empty or new; `init`
/// starts from another detect checkpoint's weights. `mined_bank`: a bank of `airtrack mine`
/// whose false positives on the train flights join the hard-negative share from the first
/// step (the paper's mining-and-retraining loop: mine with a detector, retrain with --init and
/// the bank); a resumed run reads the same bank's first entries again by itself.
DetectTrainSummary train_detect(
    const DetectConfig& config, const std::filesystem::path& data_root,
    const std::filesystem::path& out, bool resume,
    const std::optional<std::filesystem::path>& init = std::nullopt,
    c10::Device device = c10::Device(c10::kCPU),
    const std::optional<std::filesystem::path>& mined_bank = std::nullopt);

/// The training loader of `train detect` on its own (issue 10): the batches of steps 0 ..
/// steps - 1 of the run's train flights as the run draws them (decode, alignment, crops, target
/// rendering; `data.loader_threads` workers, `data.prefetch_batches` ahead), with no network
/// consuming them, so `samples_per_s` is the most the loader can feed. No bank: the
/// hard-negative share goes to random crops, as in a run's first epoch.
struct LoaderProbe {
  std::int64_t steps = 0, samples = 0;
  double seconds = 0, samples_per_s = 0;
  std::vector<torch::Tensor> inputs;  ///< with keep_batches: each step's [B, 2, H, W] input
  std::vector<torch::Tensor> heatmaps;  ///< and its [B, 1, h, w] target heatmap
};
LoaderProbe probe_detect_loader(const DetectConfig& config, const std::filesystem::path& data_root,
                                std::int64_t steps, bool keep_batches = false,
                                c10::Device device = c10::Device(c10::kCPU));

struct DetectEvalOptions {
  std::string split = "val";    ///< "val": the checkpoint run's held-out flights; "all"
  int max_frames = 200;         ///< frames evaluated, spread evenly over the pairs (0 = all)
  double score_threshold = -1;  ///< -1: the checkpoint config's validation threshold
  /// A `train classify` checkpoint: also score with the secondary classifier on (paper
  /// III-D, Table II "SC: on"): detections it rejects are dropped.
  std::string classifier;
  double classifier_threshold = -1;  ///< -1: the classifier run's operating threshold
};

struct DetectEvalResult {
  eval::DetectionMetrics metrics;  ///< at the score threshold
  /// P, R, FPPI at thresholds 0.1, 0.2, ..., 0.9 (those >= the decode threshold): the
  /// operating curve, from the same matches (eval/match.hpp: greedy by score).
  std::vector<eval::DetectionMetrics> sweep;
  int flights = 0;
  double ms_per_frame = 0;  ///< detector forward + decode on the full frame
  /// With a classifier: the same at the same detector thresholds, the rejected detections
  /// dropped ("SC: on"); the above is "SC: off".
  bool has_sc = false;
  eval::DetectionMetrics sc_on;
  std::vector<eval::DetectionMetrics> sc_on_sweep;
  double classifier_threshold = 0;
  double classifier_ms_per_frame = 0;  ///< crops + classifier forward
};

/// The detector of `checkpoint` on full frames of `data_root` (each frame t with its aligned
/// t-1, aligned as the run was trained), matched with the AOT extended IoU: P, R, FPPI and
/// recall by range bin (eval/detection_metrics.hpp). With split "val", the flights are those
/// the run held out (its config's seed and val_fraction), so no training flight is counted.
DetectEvalResult evaluate_detector(const std::filesystem::path& checkpoint,
                                   const std::filesystem::path& data_root,
                                   const DetectEvalOptions& options,
                                   c10::Device device = c10::Device(c10::kCPU));

/// The metrics at the threshold plus `flights`, `ms_per_frame` and `sweep` (a list of the same
/// objects at each swept threshold); with a classifier, `sc_on` holds the SC-on metrics with
/// their `sweep`, `classifier_threshold` and `classifier_ms_per_frame`.
Json to_json(const DetectEvalResult& r);
/// The sweep as a small text table: threshold, P, R, FPPI; with `sc_on` (the same
/// thresholds), SC off and SC on side by side.
std::string format_sweep(const std::vector<eval::DetectionMetrics>& sweep,
                         const std::vector<eval::DetectionMetrics>& sc_on = {});

/// Builds a Detector from a `train detect` checkpoint (weights, eval mode, on `device`); its
/// config is returned through `config` when not null.
models::Detector load_detector(const std::filesystem::path& checkpoint, c10::Device device,
                               DetectConfig* config = nullptr);

}  // namespace airtrack::train
