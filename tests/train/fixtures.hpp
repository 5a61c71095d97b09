#pragma once
// Fixtures shared by the train/ tests: a tiny generated dataset, a two-step detector, a
// classifier of known output, and the metrics.jsonl reader.

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "core/config.hpp"
#include "data/synth/generator.hpp"
#include "models/classifier.hpp"
#include "train/classify_job.hpp"
#include "train/detect_job.hpp"
#include "train/trainer.hpp"

namespace airtrack::train::testing {

/// The lines of a run's metrics.jsonl whose "split" is `split` ("train" or "val").
inline std::vector<Json> read_lines(const std::filesystem::path& file, const std::string& split) {
  std::ifstream in(file);
  std::vector<Json> out;
  for (std::string line; std::getline(in, line);) {
    Json j = Json::parse(line);
    if (j.value("split", "") == split) out.push_back(j);
  }
  return out;
}

/// 2 flights x 4 frames of 256x192, two intruders each (generator seed 11).
inline data::synth::GenerateConfig tiny_flights() {
  data::synth::GenerateConfig g;
  g.seed = 11;
  g.flights = 2;
  g.frames_per_flight = 4;
  g.camera.width = 256, g.camera.height = 192;
  g.intruders.min_per_flight = 2, g.intruders.max_per_flight = 2;
  g.output.threads = 1;
  return g;
}

/// tiny_flights() into `dir`.
inline void generate_tiny_flights(const std::filesystem::path& dir) {
  data::synth::generate_dataset(tiny_flights(), dir, false);
}

/// A tiny detector trained for two steps into `out`: its outputs are arbitrary but
/// deterministic, and with decode threshold 0 every frame with a pair yields exactly top_k peaks.
inline void train_two_step_detector(const std::filesystem::path& data,
                                    const std::filesystem::path& out) {
  recipe::DetectConfig c;
  c.batch_size = 2;
  c.data.val_fraction = 0.5;
  c.data.val_crops = 0;
  c.data.val_frames = 0;
  c.crops.width = 64, c.crops.height = 64;
  c.model.backbone.preset = "tiny";
  c.model.head.head_channels = 8;
  c.trainer.steps = 2;
  c.trainer.steps_per_epoch = 2;
  c.trainer.progress = false;
  c.reader.progress = false;
  train_detect(c, data, out, false);
}

/// A `train classify` checkpoint of a tiny classifier whose every crop scores sigmoid(bias)
/// (fc weights 0); no stored operating threshold, so filters use validation.threshold 0.5.
/// With `weight_std` > 0 the fc weights are N(0, weight_std) instead: a classifier whose score
/// depends on the crops (both frames), the same for every call (torch's seed 0 for the weights).
inline void write_constant_classifier(const std::filesystem::path& file, double bias,
                                      double weight_std = 0) {
  recipe::ClassifyConfig cc;
  cc.model.trunk.blocks = {1, 1, 1, 1};
  cc.model.trunk.widths = {4, 4, 4, 4};
  cc.model.trunk.stem_channels = 4;
  torch::manual_seed(0);
  models::SecondaryClassifier cls(cc.model);
  torch::NoGradGuard no_grad;
  if (weight_std > 0)
    cls->fc->weight.normal_(0, weight_std);
  else
    cls->fc->weight.zero_();
  cls->fc->bias.fill_(bias);
  models::save_checkpoint_file(
      file, *cls, nullptr,
      models::CheckpointInfo{"classify", recipe::ClassifyConfig::kVersion, config::to_json(cc), 0,
                             1e300, Json::object()});
}

}  // namespace airtrack::train::testing
