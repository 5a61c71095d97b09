#pragma once
// The checkpoint format of every airtrack network (FlowNet, Detector, SecondaryClassifier).
//
// A checkpoint is one file (a torch::serialize archive): format tag, the job's kind and config
// version, its resolved config JSON, the step, the best metric so far, the task's own state (e.g.
// the hard-negative bank position), torch's CPU RNG state, the model's parameters and buffers
// (keys = registered names) and the optimizer state. Written atomically, so a crash never leaves
// a torn checkpoint. The trainer (train/trainer.hpp) writes and resumes them; everything that
// runs a trained model (pipeline/, export/, jobs/) reads them through this file.

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <string>

#include <c10/core/Device.h>
#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

#include "core/config.hpp"
#include "core/error.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"

namespace airtrack::models {

/// What a checkpoint says about itself.
struct CheckpointInfo {
  std::string kind;  ///< "align", "detect", "classify"
  int config_version = 0;
  Json config;                       ///< the resolved config of the run that wrote it
  std::int64_t step = 0;             ///< optimizer steps completed
  double best_metric = 1e300;        ///< best validation metric so far
  Json task_state = Json::object();  ///< Task::state() at the step
  double loss_scale = 0;             ///< fp16 training's loss scale (0: no loss scaling)
};

/// Writes a checkpoint to `out` (binary). `optimizer` may be null (weights only).
void save_checkpoint(std::ostream& out, torch::nn::Module& model,
                     torch::optim::Optimizer* optimizer, const CheckpointInfo& info);
/// Reads one into `model` (and `optimizer` when not null). A runtime Error naming `where` when
/// it is not an airtrack checkpoint or a key is missing.
CheckpointInfo load_checkpoint(std::istream& in, torch::nn::Module& model,
                               torch::optim::Optimizer* optimizer, const std::string& where);
/// The atomic file variants (core/fs.hpp write_file_atomic).
void save_checkpoint_file(const std::filesystem::path& file, torch::nn::Module& model,
                          torch::optim::Optimizer* optimizer, const CheckpointInfo& info);
CheckpointInfo load_checkpoint_file(const std::filesystem::path& file, torch::nn::Module& model,
                                    torch::optim::Optimizer* optimizer = nullptr);
/// Only the header (kind, version, config, step), without a model: to build the model first.
CheckpointInfo read_checkpoint_info(const std::filesystem::path& file);

/// The header of a checkpoint that must be of `kind` ("align", "detect", "classify"); a usage
/// Error naming the file for another kind.
CheckpointInfo read_checkpoint_info(const std::filesystem::path& file, const std::string& kind);

/// The networks of `train align`, `train detect` and `train classify` checkpoints: built from
/// the `model` section of the run's resolved config (strictly parsed), the weights loaded, in
/// eval mode, on `device`. The header is returned through `info` when not null (the run's whole
/// config is recipe/'s to parse). A usage Error for a checkpoint of another kind.
FlowNet load_flownet(const std::filesystem::path& checkpoint, c10::Device device,
                     CheckpointInfo* info = nullptr);
Detector load_detector(const std::filesystem::path& checkpoint, c10::Device device,
                       CheckpointInfo* info = nullptr);
SecondaryClassifier load_classifier(const std::filesystem::path& checkpoint, c10::Device device,
                                    CheckpointInfo* info = nullptr);

/// The checkpoint files of a run folder.
std::filesystem::path last_checkpoint(const std::filesystem::path& run_dir);
std::filesystem::path best_checkpoint(const std::filesystem::path& run_dir);

}  // namespace airtrack::models
