#pragma once
// Hard-negative mining during detector training (paper IV): every training step's detections
// over `mining.threshold` that match no object of their crop (AOT extended IoU, eval/match.hpp)
// go into the run's `hard_negatives.bank` (data/hard_negative_bank.hpp). A batch of epoch e
// samples only entries found before epoch e (paper: "sampled in later epochs"), so batches stay
// a pure function of the step, and a resumed run rewinds the bank to its checkpoint and replays
// exactly. The false positives of a bank of `airtrack mine` (`train detect --bank`) on the
// train flights are eligible from the first step.
//
// Distributed: rank 0 owns the run's bank file, the other ranks a private copy; every rank adds
// every rank's finds in rank order (= the single process's order), so the banks, and the
// batches drawn from them, agree.

#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

#include "core/config.hpp"
#include "data/hard_negative_bank.hpp"
#include "models/detector.hpp"
#include "recipe/detect.hpp"
#include "train/detect_source.hpp"
#include "train/distributed.hpp"

namespace airtrack::train {

class HardNegativeMiner {
 public:
  /// Opens (or creates) `bank_file`; `train` (the crops' source) must outlive the miner.
  HardNegativeMiner(const recipe::DetectConfig& config, const DetSource& train,
                    const std::filesystem::path& bank_file, std::shared_ptr<DistContext> dist);
  ~HardNegativeMiner();
  HardNegativeMiner(const HardNegativeMiner&) = delete;
  HardNegativeMiner& operator=(const HardNegativeMiner&) = delete;

  /// Adds the false positives of a mined bank (`airtrack mine`) on the train flights to the
  /// hard-negative share, eligible from the first step. Only the bank's first `count` entries
  /// when given (a resume replays what the checkpoint saw); the bank is read and closed.
  void use_mined(const std::filesystem::path& file, std::optional<std::size_t> count = {});

  /// What a checkpoint carries for an exact resume: {bank_size, mined_bank, mined_entries}.
  Json state() const;
  /// Rewinds the bank to the checkpoint's size and reloads its mined bank.
  void restore(const Json& state);

  /// The entries a batch of `step` may sample, once the steps before its epoch are mined
  /// (blocks until then; a runtime error after stop()).
  std::vector<data::MinedDetection> eligible(std::int64_t step);
  /// How many entries a batch of `step` may sample (without waiting).
  std::size_t eligible_count(std::int64_t step) const;
  /// Steps up to `step` are mined: their finds are in the bank.
  void mined_through(std::int64_t step);
  /// Decodes a training step's outputs and banks the false positives inside the frame, in
  /// frame pixels (all ranks' finds, in rank order).
  void mine(const models::DetectorOutput& out, const DetBatch& batch, std::int64_t step);
  /// Wakes and fails a loader thread waiting in eligible(): the run is ending.
  void stop();

  std::size_t bank_size() const { return bank_->size(); }
  std::size_t mined_size() const { return mined_.size(); }

 private:
  /// A false positive found before `cutoff` (a bank shared with `mine` holds true positives
  /// too, and entries of `mine` runs, step -1, are always eligible).
  static bool hard_negative(const data::MinedDetection& e, std::int64_t cutoff);
  /// Epoch e's batches sample only the entries found before epoch e began.
  std::int64_t epoch_start(std::int64_t step) const;
  /// Every rank's `found`, concatenated in rank order (CBOR through an all-gather of bytes).
  std::vector<data::MinedDetection> gather(const std::vector<data::MinedDetection>& found);
  /// Rank 0 (or the single process) opens the run's bank; the other ranks a private copy.
  void open_bank(const std::filesystem::path& file);

  const recipe::DetectConfig& config_;
  const DetSource& train_;
  std::shared_ptr<DistContext> dist_;
  std::unique_ptr<data::HardNegativeBank> bank_;
  std::filesystem::path mirror_;             ///< ranks other than 0: the private copy of the bank
  std::vector<data::MinedDetection> mined_;  ///< false positives of a `mine` bank (--bank)
  std::filesystem::path mined_file_;
  std::size_t mined_entries_ = 0;
  std::mutex mined_mutex_;
  std::condition_variable mined_cv_;
  std::int64_t through_ = -1;
  bool stopping_ = false;
};

}  // namespace airtrack::train
