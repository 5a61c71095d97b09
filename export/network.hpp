#pragma once
// The three networks as export sees them: a loaded module, the forward that the files
// reproduce (outputs in a fixed, documented order), and what a runtime needs to feed it and read
// it (input layout and normalisation, output meanings and stride), for the bundle manifest.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <torch/nn/module.h>

#include "core/config.hpp"
#include "export/torchscript.hpp"
#include "models/checkpoint.hpp"

namespace airtrack::exporter {

struct OutputSpec {
  std::string name;
  std::string meaning;
  int stride = 0;  ///< output stride in input px (0: not a map)
};

/// A network ready to trace.
struct ExportNet {
  std::string kind;                           ///< "flownet", "detector", "classifier"
  std::string class_name;                     ///< TorchScript class: "airtrack.FlowNet", ...
  std::shared_ptr<torch::nn::Module> module;  ///< in eval mode, on the CPU
  ForwardFn forward;                          ///< the outputs below, in order
  std::string input_name = "x";
  std::string input_meaning;  ///< channels and value range
  Json normalisation;         ///< what the caller does and what the net does inside
  std::vector<OutputSpec> outputs;
  std::int64_t in_channels = 2;
  /// Divisibility the input's H and W need (FlowNet: 32), else 1.
  std::int64_t size_multiple = 1;
  /// Input H x W used when none is given: the training patch or crop size of the checkpoint.
  std::int64_t default_height = 0, default_width = 0;
  models::CheckpointInfo info;  ///< header of the checkpoint it came from
};

/// Loads a `train align` (FlowNet), `train detect` (Detector) or `train classify`
/// (SecondaryClassifier) checkpoint, by the kind its header names. Outputs:
/// - flownet: flow [N, 2, H/32, W/32] (px, t-1 -> t), confidence [N, 1, H/32, W/32] (logits);
/// - detector: heatmap, size, offset, track, log_distance (models/detector.hpp), stride 8;
/// - classifier: logit [N] (sigmoid = P(aircraft)).
/// An input Error naming the file when it is missing or not an airtrack checkpoint.
ExportNet load_export_net(const std::filesystem::path& checkpoint);

/// The same descriptions for networks built in memory (tests; `info.config` empty).
ExportNet describe(std::shared_ptr<torch::nn::Module> module, const std::string& kind);

}  // namespace airtrack::exporter
