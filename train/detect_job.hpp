#pragma once
// `airtrack train detect`: trains a primary or secondary detector (paper III-B and IV) with the
// common trainer (train/trainer.hpp).
//
// Data: pairs (t-1, t) of the train flights (data/split.hpp). Each sample is a crop of frame t
// and the same crop of frame t-1 warped onto t (the alignment: the generator's true homography,
// LK + RANSAC, or a trained FlowNet; `alignment.mode`, kept for ablations). A batch is 50 %
// random crops, 25 % crops around hard false positives from the bank, 25 % around true objects
// (data/det_crops.hpp; train/detect_source.hpp draws them). Targets: data/det_targets.hpp;
// losses: losses/det_loss.hpp.
//
// Hard negatives: the task's HardNegativeMiner (train/detect_miner.hpp) banks every step's false
// positives into `<out>/hard_negatives.bank`; later epochs sample them.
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
#include "recipe/detect.hpp"
#include "train/trainer.hpp"

namespace airtrack::train {

struct DetectTrainSummary {
  std::int64_t steps = 0;
  double final_loss = 0;
  double best_val = 0;             ///< best validation loss (NaN without validation)
  std::size_t bank_size = 0;       ///< hard negatives in the bank at the end
  std::size_t mined_size = 0;      ///< false positives taken from a mined bank (--bank)
  std::int64_t skipped_frames = 0;  ///< unreadable frames skipped (reader.missing_images)
  Json last_val = Json::object();  ///< the last validation line (losses, P, R, FPPI)
  double seconds = 0;
};

/// One line: steps, time, losses, the bank, and the last validation's P, R, FPPI.
std::string format_summary(const DetectTrainSummary& s);

/// Trains into `out` (`config.resolved.json`, `metrics.jsonl`, `loss.png`, `checkpoints/`,
/// `hard_negatives.bank`, `log.txt`). Without `resume`, `out` must be empty or new; `init`
/// starts from another detect checkpoint's weights. `mined_bank`: a bank of `airtrack mine`
/// whose false positives on the train flights join the hard-negative share from the first
/// step (the paper's mining-and-retraining loop: mine with a detector, retrain with --init and
/// the bank); a resumed run reads the same bank's first entries again by itself.
DetectTrainSummary train_detect(
    const recipe::DetectConfig& config, const std::filesystem::path& data_root,
    const std::filesystem::path& out, bool resume,
    const std::optional<std::filesystem::path>& init = std::nullopt,
    c10::Device device = c10::Device(c10::kCPU),
    const std::optional<std::filesystem::path>& mined_bank = std::nullopt);

/// The training loader of `train detect` on its own: the batches of steps 0 ..
/// steps - 1 of the run's train flights as the run draws them (decode, alignment, crops, target
/// rendering; `data.loader_threads` workers, `data.prefetch_batches` ahead), with no network
/// consuming them, so `samples_per_s` is the most the loader can feed. No bank: the
/// hard-negative share goes to random crops, as in a run's first epoch.
struct LoaderProbe {
  std::int64_t steps = 0, samples = 0;
  double seconds = 0, samples_per_s = 0;
  std::vector<torch::Tensor> inputs;    ///< with keep_batches: each step's [B, 2, H, W] input
  std::vector<torch::Tensor> heatmaps;  ///< and its [B, 1, h, w] target heatmap
};
LoaderProbe probe_detect_loader(const recipe::DetectConfig& config,
                                const std::filesystem::path& data_root, std::int64_t steps,
                                bool keep_batches = false,
                                c10::Device device = c10::Device(c10::kCPU));

}  // namespace airtrack::train
