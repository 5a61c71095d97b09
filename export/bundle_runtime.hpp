#pragma once
// Running the TorchScript files of a bundle (export_run_bundle) in place of the LibTorch
// modules: what `--backend torchscript` of track / eval runs (jobs/chain.hpp load_bundle_chain).
// Each model is loaded with torch::jit::load after its SHA-256 is checked against the manifest, and
// returns the same output structs as the frontend modules, so callers swap `net->forward(x)` for
// `model.detect(x)`. A file is traced at one input shape (the manifest's); another H x W is a
// runtime Error (the traced slices would be wrong), another batch is allowed for the
// classifier only.

#include <filesystem>
#include <string>
#include <vector>

#include <torch/csrc/jit/api/module.h>

#include "core/config.hpp"
#include "export/manifest.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"

namespace airtrack::exporter {

class BundleModel {
 public:
  /// The model `name` ("flownet", "primary", "secondary", "classifier") of the bundle at
  /// `bundle_dir`. An input Error naming the manifest when the model is not in it, or the file
  /// when it is missing or its SHA-256 differs from the manifest's.
  BundleModel(const std::filesystem::path& bundle_dir, const std::string& name);

  const std::string& name() const { return name_; }
  const std::string& kind() const { return model_.kind; }
  /// The manifest entry, checked (config, thresholds, input shape, the whole entry).
  const ManifestModel& model() const { return model_; }
  /// Moves the module's weights to `device` (inputs must be there too).
  void to(c10::Device device) { module_.to(device); }

  /// [N, C, H, W] the file was traced at.
  const std::vector<std::int64_t>& input_shape() const { return model_.input_shape; }

  /// kind "detector": the five maps (models/detector.hpp), for an input of the traced shape.
  models::DetectorOutput detect(const torch::Tensor& x);
  /// kind "flownet": flow and confidence (models/flownet.hpp).
  models::FlowNetOutput align(const torch::Tensor& x);
  /// kind "classifier": [N] logits, any N.
  torch::Tensor classify(const torch::Tensor& x);

 private:
  std::vector<torch::Tensor> run(const torch::Tensor& x, bool any_batch);

  std::string name_;
  ManifestModel model_;
  torch::jit::Module module_;
};

/// Names of the models a bundle holds, in manifest order.
std::vector<std::string> bundle_model_names(const std::filesystem::path& bundle_dir);

/// True when `dir` holds a bundle (a manifest.json), not a run folder.
bool is_bundle(const std::filesystem::path& dir);

}  // namespace airtrack::exporter
