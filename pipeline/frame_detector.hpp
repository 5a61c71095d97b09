#pragma once
// The detector stage of the chain on one aligned frame pair, as `airtrack mine`, `track` and
// `eval` run it: the primary detector decoded on the full frame, or, with a secondary detector,
// the cascade of paper III-B (pipeline/cascade.hpp) whose crops are decoded with the same
// options.

#include <functional>
#include <memory>
#include <vector>

#include <torch/types.h>

#include "core/types.hpp"
#include "models/decode.hpp"
#include "models/detector.hpp"
#include "models/inference.hpp"
#include "pipeline/cascade.hpp"

namespace airtrack::pipeline {

class FrameDetector {
 public:
  /// The primary detector alone, or with `secondary` (not null) the cascade, prepared for
  /// `inference` (its device, precision and memory format: models/inference.hpp).
  /// `cascade.secondary_decode` is replaced by `decode`.
  FrameDetector(models::Detector primary, models::Detector secondary,
                const models::DecodeOptions& decode, CascadeOptions cascade,
                const models::Inference& inference);

  /// The primary network behind `forward` (another runtime, e.g. a bundle's TorchScript file,
  /// export/bundle_runtime.hpp), run under `inference` (precision, input format), decoded with
  /// `decode`; no cascade.
  using ForwardFn = std::function<models::DetectorOutput(const torch::Tensor&)>;
  FrameDetector(ForwardFn forward, const models::DecodeOptions& decode,
                const models::Inference& inference);

  /// `input`: [1, 2, H, W] float in [0, 1] (models/input.hpp pair_tensor), any device.
  /// Detections in frame px, by descending score.
  std::vector<Detection> detect(const torch::Tensor& input);

 private:
  models::Inference inference_;
  models::DecodeOptions decode_;
  ForwardFn primary_;
  std::unique_ptr<CascadeDetector> cascade_;
};

}  // namespace airtrack::pipeline
