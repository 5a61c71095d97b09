#pragma once
// The detector stage of the chain on one aligned frame pair, as `airtrack mine` and `airtrack
// track` run it: the primary detector decoded on the full frame, or, with a secondary detector,
// the cascade of paper III-B (pipeline/cascade.hpp) whose crops are decoded with the same
// options.

#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <c10/core/Device.h>
#include <torch/types.h>

#include "core/types.hpp"
#include "data/dataset.hpp"
#include "models/decode.hpp"
#include "models/detector.hpp"
#include "models/inference.hpp"
#include "pipeline/cascade.hpp"
#include "train/detect_job.hpp"

namespace airtrack::train {

/// The flights of `all` in `split` of a detector run: "all" (every flight), or the run's
/// "train" or "val" flights (its data.val_fraction and seed, as the run split them). A config
/// error for another name.
data::Dataset select_split(const data::Dataset& all, const std::string& split,
                           const DetectConfig& detector);

class FrameDetector {
 public:
  /// Loads the `train detect` checkpoints, prepared for `inference` (its device, precision and
  /// memory format: models/inference.hpp); the primary's config is returned through
  /// `primary_config` when not null. `cascade.secondary_decode` is replaced by `decode`.
  FrameDetector(const std::filesystem::path& primary,
                const std::optional<std::filesystem::path>& secondary,
                const models::DecodeOptions& decode, pipeline::CascadeOptions cascade,
                const models::Inference& inference, DetectConfig* primary_config = nullptr);

  /// The primary network behind `forward` (another runtime, e.g. a bundle's TorchScript file,
  /// export/bundle_runtime.hpp), run under `inference` (precision, input format), decoded with
  /// `decode`; no cascade.
  using ForwardFn = std::function<models::DetectorOutput(const torch::Tensor&)>;
  FrameDetector(ForwardFn forward, const models::DecodeOptions& decode,
                const models::Inference& inference);

  /// `input`: [1, 2, H, W] float in [0, 1] (train/loader.hpp pair_tensor), any device.
  /// Detections in frame px, by descending score.
  std::vector<Detection> detect(const torch::Tensor& input);

 private:
  models::Inference inference_;
  models::DecodeOptions decode_;
  ForwardFn primary_;
  std::unique_ptr<pipeline::CascadeDetector> cascade_;
};

}  // namespace airtrack::train
