#pragma once
// `airtrack train classify`: trains the ResNet-18 secondary classifier (paper III-D: "trained on
// mined detector outputs", true vs false positives, focal loss, quick to retrain) with the
// common trainer (train/trainer.hpp) on a detection bank of true and false positives filled by
// `airtrack mine` (data/hard_negative_bank.hpp; `train detect`'s own bank holds only false
// positives, so alone it is refused).
//
// Data: the bank's entries scoring >= data.min_score, split by flight (data/split.hpp's rule
// over the bank's distinct flight ids, so the same seed and val_fraction hold out the same
// flights as detector training on the same flights). Each sample is the square window around
// the entry's box (data/cls_crops.hpp) cut from its frame t and, with frames == 2, from its
// frame t-1 through the entry's prev_to_cur homography: [frames, S, S] in [0, 1]. A training
// batch draws round(batch_size * positive_fraction) true positives and the rest false positives,
// uniformly with replacement, from a generator seeded by (seed, step); window jitter and
// augment_channels on each sample.
//
// The bank is read once: opened (it takes an exclusive flock), copied, closed, so that `mine`
// may append while the classifier trains. A resumed run uses only the entries the checkpoint's
// run saw (the first `bank_entries`, the bank being append-only) and its flight split.
//
// Validation on every entry of the held-out flights after every epoch, in bank order, without
// augmentation: focal loss (checkpoints/best.pt = lowest), P and R at validation.threshold, and
// the operating threshold = the highest threshold whose recall >= validation.target_recall
// (eval/classification_metrics.hpp), with P and R there.
//
// Checkpoint task state (train/trainer.hpp): {"bank", "bank_entries", "val_flights",
// "operating": {"step", "threshold", "precision", "recall", "target_recall"}}. The operating
// point is that of the validation at the checkpoint's step: best.pt is written after its
// validation, and last.pt is written again after each validation so that it carries it too.
// load_secondary_filter reads it from there.
//
// Presets (configs/classify/): `smoke` (a tiny trunk, 32 px crops, 30 steps: about a second on
// CPU, for tests); `default` (ResNet-18, 64 px crops, batch 64, Adam 1e-3 with one cosine cycle,
// 1000 steps = 64k crops, several passes over the true positives of a mined bank, the scarce
// class; 3.5 steps/s on the 2-core development machine alone, 21 minutes while sharing it; Adam
// because the classifier has to be quick to retrain, paper III-D); `paper` (ResNet-18, SGD with
// momentum and cosine warm restarts as the paper trains its networks, and FP-heavy batches,
// positive_fraction 0.25, with RetinaNet's alpha 0.25 and prior: "a training batch contains more
// false-positive samples than true positives").

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <c10/core/Device.h>
#include <torch/types.h>
#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "data/cls_crops.hpp"
#include "data/frame_cache.hpp"
#include "data/hard_negative_bank.hpp"
#include "eval/classification_metrics.hpp"
#include "losses/cls_loss.hpp"
#include "models/classifier.hpp"
#include "recipe/classify.hpp"
#include "train/loader.hpp"
#include "train/trainer.hpp"

namespace airtrack::train {

/// True positives in a training batch: round(batch_size * positive_fraction), halves away from
/// zero (8 x 0.5 -> 4, 5 x 0.5 -> 3, 3 x 0.1 -> 0).
int batch_positives(int batch_size, double positive_fraction);

/// The entries of a bank that a run uses, split by flight.
struct BankSplit {
  std::vector<std::string> train_flights, val_flights;  ///< sorted ids; disjoint
  std::vector<data::MinedDetection> train, val;         ///< in bank order
};

/// Drops entries scoring below data.min_score, then holds out whole flights: the flight ids of
/// the remaining entries, split by data::split_flights (round(val_fraction * flights), at least
/// one of two or more when val_fraction > 0, never all; chosen by seed and id only). With
/// `val_flights` given (a resumed run, an evaluation), exactly those flights are held out.
BankSplit split_bank(const std::vector<data::MinedDetection>& entries, double val_fraction,
                     double min_score, std::int64_t seed,
                     const std::optional<std::vector<std::string>>& val_flights = std::nullopt);

/// One batch of classifier samples.
struct ClsBatch {
  torch::Tensor input;   ///< [B, frames, S, S] float in [0, 1], CPU
  torch::Tensor target;  ///< [B] float, 1 = true positive (aircraft), 0 = false positive
  std::vector<std::size_t> entries;  ///< index of each sample into the source's entries
};

/// Cuts classifier samples from bank entries: their frames (cv::imread grayscale through a
/// shared ImageFileCache), the window, the crops, the augmentation. Thread-safe (loader threads
/// share one).
class ClsSampleSource {
 public:
  /// `bank` names the bank in error messages: an input Error when an entry has no image path
  /// (or no prev_image with frames == 2). `config` must outlive the source.
  ClsSampleSource(std::vector<data::MinedDetection> entries, const recipe::ClassifyConfig& config,
                  std::shared_ptr<data::ImageFileCache> images, std::string bank);

  /// The training batch of `step`, a pure function of (seed, step): batch_positives(...) true
  /// positives first, then false positives, each drawn uniformly with replacement, jittered
  /// and augmented. An input Error naming the bank when a class the batch needs has no entry.
  ClsBatch train_batch(std::int64_t step);
  /// Entries [first, first + count) in order, without augmentation.
  ClsBatch batch(std::size_t first, std::size_t count);
  /// The crops of entry `i`: [frames] CV_8UC1 [S, S] (pipeline::cls_channels); window jitter
  /// and augment_channels drawn from `rng` when given.
  std::vector<cv::Mat> sample(std::size_t i, std::mt19937_64* rng = nullptr);

  /// Every image path the entries use exists; else an input Error naming it and the bank.
  void check_images() const;

  const std::vector<data::MinedDetection>& entries() const { return entries_; }
  std::size_t size() const { return entries_.size(); }
  std::size_t positives() const { return positive_.size(); }
  std::size_t negatives() const { return negative_.size(); }

 private:
  ClsBatch collate(const std::vector<std::size_t>& indices, std::mt19937_64* rng);

  std::vector<data::MinedDetection> entries_;
  const recipe::ClassifyConfig& config_;
  std::shared_ptr<data::ImageFileCache> images_;
  std::string bank_;
  std::vector<std::size_t> positive_, negative_;  ///< indices of true / false positives
};

/// Metrics of a classifier on a set of entries.
struct ClassifyEvalResult {
  std::int64_t entries = 0, positives = 0, negatives = 0;
  int flights = 0;
  double loss = 0;               ///< mean focal loss (config.loss); NaN without entries
  eval::BinaryCounts at;         ///< at validation.threshold
  eval::BinaryCounts operating;  ///< at the operating threshold (NaN threshold without positives)
  double target_recall = 0;
  std::vector<float> scores;  ///< P(aircraft) per entry, in order
};

Json to_json(const ClassifyEvalResult& r);

/// The classifier's validation: P(aircraft) and the mean focal loss of every entry of `source`,
/// in order, in batches of config.batch_size, without augmentation and gradient (the caller
/// puts `net` in eval mode); P and R at validation.threshold and at the operating threshold.
ClassifyEvalResult evaluate_entries(models::SecondaryClassifier& net, ClsSampleSource& source,
                                    const recipe::ClassifyConfig& config, c10::Device device);

struct ClassifyTrainSummary {
  std::int64_t steps = 0;
  double seconds = 0;
  double final_loss = 0;  ///< last logged training loss
  double best_val = 0;    ///< best validation loss (NaN without validation)
  std::int64_t train_entries = 0, train_positives = 0, train_negatives = 0;
  int train_flights = 0, val_flights = 0;
  /// The final checkpoint (best.pt, else last.pt) on the held-out flights; entries == 0
  /// without validation data.
  ClassifyEvalResult val;
};

/// One line: steps, time, losses, train counts, val P/R at the threshold and the operating
/// threshold with its P/R.
std::string format_summary(const ClassifyTrainSummary& s);

/// Trains into `out` (`config.resolved.json`, `metrics.jsonl`, `loss.png`, `checkpoints/`,
/// `log.txt`) from the bank file `bank`. Without `resume`, `out` must be empty or new (nothing
/// is made when the bank or its images are unusable); `init` starts from another classify
/// checkpoint's weights. An input Error when the bank is missing, an image is missing or
/// unreadable (naming it and the bank), or the train split lacks true or false positives.
ClassifyTrainSummary train_classify(const recipe::ClassifyConfig& config,
                                    const std::filesystem::path& bank,
                                    const std::filesystem::path& out, bool resume,
                                    const std::optional<std::filesystem::path>& init = std::nullopt,
                                    c10::Device device = c10::Device(c10::kCPU));

}  // namespace airtrack::train
