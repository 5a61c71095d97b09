#pragma once
// `airtrack export`: checkpoints -> TorchScript (.pt) + ONNX (.onnx) files proven equal to
// LibTorch, and the bundle of a whole run with its manifest.
//
// Every export is checked before it is kept: the files are written under temporary names
// (`.<file>.tmp`), the TorchScript file is loaded back with torch::jit::load and the ONNX file
// is read and run by OpenCV DNN, on `random_inputs` uniform [0, 1) inputs and, when a dataset is
// at hand, on a real input (two successive frames of its first flight); every output of every
// runtime must be within `tolerance` of LibTorch eager, relative to the output's scale
// max(1, max |reference|). Only then are the files renamed into place (and the manifest
// written last); otherwise the temporaries are removed and a runtime Error names the worst
// output.
//
// Output folder (one checkpoint or a bundle):
//   <name>.pt, <name>.onnx           the models (names: flownet, primary, secondary, classifier
//                                    in a bundle; the network kind for a single checkpoint)
//   reference/<name>.x.f32           one random input and LibTorch's outputs on it
//   reference/<name>.<output>.f32    (raw little-endian float32, shapes in the manifest), for
//                                    the cross-runtime check in scripts/check-exports
//   manifest.json                    see write_manifest below

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "export/check.hpp"
#include "export/network.hpp"

namespace airtrack::exporter {

struct ExportOptions {
  std::string format = "both";  ///< "torchscript", "onnx" or "both"
  int opset = 13;               ///< ONNX opset, 11 to 13
  /// Input H x W; 0 = the network's default (its training patch or crop size).
  std::int64_t height = 0, width = 0;
  std::int64_t batch = 1;  ///< N of the static input shape
  int random_inputs = 2;   ///< random inputs of the equivalence check
  std::uint64_t seed = 0;  ///< of those inputs
  double tolerance = 1e-4;
  bool reference = true;  ///< write reference/ (input and outputs) for scripts/check-exports
  /// A dataset (AOT layout) whose first flight gives the real input; none: random only.
  std::optional<std::filesystem::path> data;
  bool overwrite = false;  ///< allow a non-empty output folder
};

/// Checks of ExportOptions; a usage Error naming the option (`--format: 'pt' is not one of
/// torchscript, onnx, both`).
void validate(const ExportOptions& options);

struct ExportedModel {
  std::string name, kind;
  std::vector<std::int64_t> input_shape;  ///< [N, C, H, W]
  std::string torchscript, onnx;          ///< file names in the output folder ("" if not made)
  CheckReport check;
  Json entry;  ///< the manifest's `models` entry
};

/// Exports one network under `name` into `out_dir` (which must exist); nothing is left in
/// `out_dir` unless every check passed. `real` (optional, shape [N, C, H, W] of the export) is
/// the real input.
ExportedModel export_network(const ExportNet& net, const std::string& name,
                             const std::filesystem::path& out_dir, const ExportOptions& options,
                             const std::optional<torch::Tensor>& real = std::nullopt);

/// `airtrack export --checkpoint`: the network of one checkpoint (any of the three kinds) into
/// `out_dir`, named after its kind, with a manifest of that one model.
ExportedModel export_checkpoint(const std::filesystem::path& checkpoint,
                                const std::filesystem::path& out_dir, const ExportOptions& options);

struct BundleOptions {
  ExportOptions exports;  ///< format must be "both"; height / width are ignored
  /// The frame size when the run does not record one (its config's generate.camera) and has no
  /// data/ to read it from; 0 = not given.
  int frame_width = 0, frame_height = 0;
  /// Secondary detector crops (the cascade's crop_size and top_k: the secondary's batch).
  int crop_size = 512, top_k = 4;
  /// Static batch of the classifier file (detections per frame it takes at once).
  int classifier_batch = 8;
};

struct BundleSummary {
  std::vector<ExportedModel> models;
  std::filesystem::path manifest;
};

/// The models of a demo run folder, in bundle order: flownet = `align/`, primary = `detect/`,
/// secondary = `secondary/` (optional), classifier = `classify/`; each run's
/// checkpoints/best.pt, else checkpoints/last.pt. A run without align/ or classify/ exports
/// what it has; one without detect/ is an input Error naming the folder.
struct RunModels {
  std::optional<std::filesystem::path> flownet, primary, secondary, classifier;
};
RunModels find_run_models(const std::filesystem::path& run_dir);

/// `airtrack export --run`: every model of `run_dir` at its inference size into `bundle_dir`
/// (FlowNet on the frame's alignment crop, the primary on the full frame, the secondary on
/// crop_size crops, batch top_k, the classifier on its crop size, batch classifier_batch), the
/// real input from `run_dir/data` when it is there, and `manifest.json` (written last; when one
/// model fails its check, the files of the models before it are removed too):
///   {version, producer, run, frame: {width, height}, camera: {deg_per_px, hfov_deg},
///    cascade: {top_k, crop_size} or null, models: [entry...]}
/// entry: {name, kind, checkpoint, step, torchscript, onnx, opset, inputs: [{name, shape, dtype,
///   meaning, normalisation}], outputs: [{name, shape, meaning, stride}], output_order,
///   thresholds, config (the resolved training config), files: {<file>: {bytes, sha256}},
///   equivalence (worst figures per runtime and output), reference}.
BundleSummary export_run_bundle(const std::filesystem::path& run_dir,
                                const std::filesystem::path& bundle_dir,
                                const BundleOptions& options);

/// "HxW" (e.g. "512x640": 512 high, 640 wide) -> {H, W}; a usage Error naming `option` and the
/// value otherwise.
std::pair<std::int64_t, std::int64_t> parse_size(const std::string& text,
                                                 const std::string& option);

/// One line per model: name, kind, files, input shape, worst relative difference per runtime.
std::string format_summary(const std::vector<ExportedModel>& models);

/// Hex SHA-256 of a file (an input Error naming it when unreadable).
std::string sha256_file(const std::filesystem::path& file);

}  // namespace airtrack::exporter
