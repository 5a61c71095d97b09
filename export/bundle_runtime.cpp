#include "export/bundle_runtime.hpp"

#include <algorithm>

#include <torch/script.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "export/exporter.hpp"
#include "export/manifest.hpp"
#include "export/torchscript.hpp"

namespace airtrack::exporter {
std::vector<std::string> bundle_model_names(const std::filesystem::path& bundle_dir) {
  return read_manifest(bundle_dir).names();
}

BundleModel::BundleModel(const std::filesystem::path& bundle_dir, const std::string& name)
    : name_(name) {
  const Manifest manifest = read_manifest(bundle_dir);
  const std::string where = (bundle_dir / "manifest.json").string();
  const ManifestModel* m = manifest.find(name);
  if (!m)
    input_error(where + ": models: no model named '" + name + "' (the bundle has " +
                Json(manifest.names()).dump() + ")");
  model_ = *m;
  if (model_.torchscript.empty())
    input_error(where + ": models/" + name + "/torchscript: no TorchScript file");
  const auto path = bundle_dir / model_.torchscript;
  if (!std::filesystem::is_regular_file(path)) input_error(path.string() + ": no such file");
  const std::string actual = sha256_file(path);
  if (model_.sha256 != actual)
    input_error(path.string() + ": SHA-256 " + actual + " differs from the manifest's " +
                model_.sha256);
  module_ = torch::jit::load(path.string());
  module_.eval();
}

std::vector<torch::Tensor> BundleModel::run(const torch::Tensor& x, bool any_batch) {
  const std::vector<std::int64_t> s(x.sizes().begin(), x.sizes().end());
  bool ok = s.size() == model_.input_shape.size();
  for (std::size_t i = any_batch ? 1 : 0; ok && i < s.size(); ++i)
    ok = s[i] == model_.input_shape[i];
  if (!ok)
    runtime_error("bundle model " + name_ + ": input " + c10::str(x.sizes()) +
                  ", the file was exported for " +
                  c10::str(torch::IntArrayRef(model_.input_shape)));
  return run_torchscript(module_, x);
}

models::DetectorOutput BundleModel::detect(const torch::Tensor& x) {
  if (model_.kind != "detector") runtime_error("bundle model " + name_ + " is a " + model_.kind);
  const auto o = run(x, false);
  return {o.at(0), o.at(1), o.at(2), o.at(3), o.at(4)};
}

models::FlowNetOutput BundleModel::align(const torch::Tensor& x) {
  if (model_.kind != "flownet") runtime_error("bundle model " + name_ + " is a " + model_.kind);
  const auto o = run(x, false);
  return {o.at(0), o.at(1)};
}

torch::Tensor BundleModel::classify(const torch::Tensor& x) {
  if (model_.kind != "classifier") runtime_error("bundle model " + name_ + " is a " + model_.kind);
  return run(x, true).at(0);
}

bool is_bundle(const std::filesystem::path& dir) {
  return std::filesystem::is_regular_file(dir / "manifest.json");
}

}  // namespace airtrack::exporter
