#include "export/bundle_runtime.hpp"

#include <algorithm>

#include <torch/script.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "export/exporter.hpp"
#include "export/torchscript.hpp"

namespace airtrack::exporter {
namespace {

Json read_manifest(const std::filesystem::path& bundle_dir) {
  const auto file = bundle_dir / "manifest.json";
  if (!std::filesystem::is_regular_file(file))
    input_error(file.string() + ": no such file (not an airtrack export bundle)");
  const Json m = config::read_json_file(file);
  if (!m.contains("models") || !m["models"].is_array())
    input_error(file.string() + ": models: expected a list");
  return m;
}

}  // namespace

std::vector<std::string> bundle_model_names(const std::filesystem::path& bundle_dir) {
  std::vector<std::string> names;
  const Json manifest = read_manifest(bundle_dir);
  for (const Json& e : manifest["models"]) names.push_back(e.value("name", ""));
  return names;
}

BundleModel::BundleModel(const std::filesystem::path& bundle_dir, const std::string& name)
    : name_(name) {
  const Json manifest = read_manifest(bundle_dir);
  const std::string where = (bundle_dir / "manifest.json").string();
  for (const Json& e : manifest["models"])
    if (e.value("name", "") == name) entry_ = e;
  if (entry_.is_null())
    input_error(where + ": models: no model named '" + name + "' (the bundle has " +
                Json(bundle_model_names(bundle_dir)).dump() + ")");
  kind_ = entry_.value("kind", "");
  if (!entry_.contains("torchscript") || !entry_["torchscript"].is_string())
    input_error(where + ": models/" + name + "/torchscript: no TorchScript file");
  const std::string file = entry_["torchscript"];
  const auto path = bundle_dir / file;
  if (!std::filesystem::is_regular_file(path)) input_error(path.string() + ": no such file");
  const std::string expected = entry_["files"][file].value("sha256", "");
  const std::string actual = sha256_file(path);
  if (expected != actual)
    input_error(path.string() + ": SHA-256 " + actual + " differs from the manifest's " + expected);
  input_shape_ = entry_["inputs"][0]["shape"].get<std::vector<std::int64_t>>();
  module_ = torch::jit::load(path.string());
  module_.eval();
}

std::vector<torch::Tensor> BundleModel::run(const torch::Tensor& x, bool any_batch) {
  const std::vector<std::int64_t> s(x.sizes().begin(), x.sizes().end());
  bool ok = s.size() == input_shape_.size();
  for (std::size_t i = any_batch ? 1 : 0; ok && i < s.size(); ++i) ok = s[i] == input_shape_[i];
  if (!ok)
    runtime_error("bundle model " + name_ + ": input " + c10::str(x.sizes()) +
                  ", the file was exported for " + c10::str(torch::IntArrayRef(input_shape_)));
  return run_torchscript(module_, x);
}

models::DetectorOutput BundleModel::detect(const torch::Tensor& x) {
  if (kind_ != "detector") runtime_error("bundle model " + name_ + " is a " + kind_);
  const auto o = run(x, false);
  return {o.at(0), o.at(1), o.at(2), o.at(3), o.at(4)};
}

models::FlowNetOutput BundleModel::align(const torch::Tensor& x) {
  if (kind_ != "flownet") runtime_error("bundle model " + name_ + " is a " + kind_);
  const auto o = run(x, false);
  return {o.at(0), o.at(1)};
}

torch::Tensor BundleModel::classify(const torch::Tensor& x) {
  if (kind_ != "classifier") runtime_error("bundle model " + name_ + " is a " + kind_);
  return run(x, true).at(0);
}

bool is_bundle(const std::filesystem::path& dir) {
  return std::filesystem::is_regular_file(dir / "manifest.json");
}

}  // namespace airtrack::exporter
