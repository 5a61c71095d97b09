#pragma once
// `airtrack mine`: hard-negative mining reruns (paper III-D, IV). The detection cascade runs over
// the frames of a dataset at a low threshold; its outputs, matched to the ground truth with the
// AOT extended IoU (eval/match.hpp), go into a bank (data/hard_negative_bank.hpp) as true and
// false positives, with the images and the alignment needed to cut their crops again. The
// secondary classifier trains on that bank (train/classify_job.hpp); detector training samples
// its false positives.
//
// Reruns: a newer detector, or new data, adds to an existing bank; the bank skips what it holds
// already (same flight and frame, IoU >= 0.5). Every frame's detections are written with a frame
// mark for (model, threshold) in one durable append, so a killed run resumes after the last
// frame it finished and loses nothing. Frames are the t of every (t-1, t) pair (the first frame
// of a flight has no predecessor for the two-frame detector).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "core/config.hpp"
#include "eval/detection_metrics.hpp"
#include "eval/match.hpp"
#include "models/inference.hpp"
#include "pipeline/cascade.hpp"

namespace airtrack::jobs {

struct MineConfig {
  static constexpr int kVersion = 1;
  int version = kVersion;
  /// Detections scoring at least this are banked. Low, for recall: the classifier trained on
  /// the bank is what rejects the false positives (paper III-D).
  double threshold = 0.05;
  int top_k = 50;  ///< peaks decoded per frame (single detector) or per crop (cascade)
  /// Frames of the detector run's split: "all", "train" or "val" (its seed and val_fraction).
  std::string split = "all";
  std::vector<std::string> flights;  ///< only these flight ids (empty: every flight of the split)
  int max_frames = 0;                ///< frames mined, spread evenly over the pairs (0 = all)
  /// How frame t-1 is aligned (pipeline::resolve_alignment): "onboard" (the default: the
  /// detector run's FlowNet, else LK), "detector" (as the detector was trained, which may be the
  /// generator's truth), or a mode of pipeline::DetectAlignConfig; `--aligner` selects
  /// "flownet" with that checkpoint.
  std::string alignment = "onboard";
  /// With a secondary detector; its secondary_decode is replaced by top_k and threshold.
  pipeline::CascadeOptions cascade;
  eval::MatchParams match;
  /// Scores at which the end-of-run summary reports TP, FP and FPPI (those >= threshold).
  std::vector<double> summary_thresholds = {0.05, 0.1, 0.2, 0.3, 0.5, 0.7};
  /// Precision and memory format of the detectors (auto: bf16 on a CPU with native bf16).
  models::InferenceConfig inference;

  template <class V>
  void fields(V& v) {
    v("version", version);
    v("threshold", threshold, config::in_range(0.0, 1.0));
    v("top_k", top_k, config::in_range(1, 10000));
    v("split", split, config::one_of({"all", "train", "val"}));
    v("flights", flights);
    v("max_frames", max_frames, config::at_least(0));
    v("alignment", alignment,
      config::one_of({"onboard", "detector", "truth", "lk", "flownet", "none"}));
    v("cascade", cascade);
    v("match", match);
    v("summary_thresholds", summary_thresholds, config::in_range(0.0, 1.0));
    v("inference", inference);
  }
};

/// Cross-field checks (the match parameters); a config Error naming the field.
void validate(const MineConfig& config);

struct MineInputs {
  std::filesystem::path detector;                  ///< `train detect` checkpoint (primary)
  std::optional<std::filesystem::path> secondary;  ///< secondary detector: run the cascade
  std::optional<std::filesystem::path> aligner;    ///< `train align` checkpoint
  std::filesystem::path data;                      ///< AOT-layout dataset root
  std::filesystem::path bank;                      ///< bank file, created when missing
};

struct MineSummary {
  std::string source;               ///< the model id written into the entries
  std::int64_t frames = 0;          ///< frames mined by this run
  std::int64_t resumed = 0;         ///< frames skipped: already marked by this model
  std::int64_t skipped_frames = 0;  ///< unreadable frames (reader.missing_images "skip")
  std::int64_t true_positives = 0, false_positives = 0;  ///< found (before deduplication)
  std::int64_t ambiguous = 0;  ///< neither (eIoU between fp_iou and match_iou): not banked
  std::int64_t added = 0;      ///< new bank entries
  std::int64_t bank_size = 0;  ///< entries in the bank at the end
  /// TP, FP, P, R, FPPI over this run's frames at each summary threshold.
  std::vector<eval::DetectionMetrics> sweep;
  double seconds = 0;          ///< the whole run
  double network_seconds = 0;  ///< detector forward + decode only
  double frames_per_s = 0;     ///< frames / seconds
};

/// The model id of the entries: each checkpoint as given, with the CRC-32 of its bytes, so a
/// retrained checkpoint at the same path is a new model ("a.pt#1a2b3c4d+b.pt#5e6f7a8b").
std::string model_source(const std::filesystem::path& detector,
                         const std::optional<std::filesystem::path>& secondary);

/// Runs the mining (see the file comment). A config error for a bad config; input errors name
/// the checkpoint, dataset or bank file.
MineSummary mine(const MineConfig& config, const MineInputs& inputs,
                 c10::Device device = c10::Device(c10::kCPU));

Json to_json(const MineSummary& s);
/// The summary as text: counts, speed, and the threshold table (TP, FP, P, R, FPPI).
std::string format_summary(const MineSummary& s);

}  // namespace airtrack::jobs
