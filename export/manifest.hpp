#pragma once
// The bundle manifest (`<bundle>/manifest.json`, written by export_run_bundle and
// export_checkpoint) as the runtimes read it: checked strictly once, so that a hand-edited,
// truncated or foreign file is a one-line input Error naming the file and the field, never a
// JSON type error from deep inside a runtime. No LibTorch here: the fuzz target
// (fuzz/manifest.cpp) builds it alone.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/config.hpp"

namespace airtrack::exporter {

/// One `models` entry.
struct ManifestModel {
  std::string name;         ///< "flownet", "primary", "secondary", "classifier"
  std::string kind;         ///< "detector", "flownet", "classifier"
  std::string torchscript;  ///< file in the bundle folder, "" when none was exported
  std::string sha256;       ///< of `torchscript` (`files/<torchscript>/sha256`), "" when none
  std::vector<std::int64_t> input_shape;  ///< [N, C, H, W] the files were exported at
  Json config;                            ///< the checkpoint's resolved config (an object)
  Json thresholds;  ///< an object; its known keys (score, confidence, operating) are numbers
  Json entry;       ///< the whole entry, as written

  /// `thresholds[key]` when present.
  std::optional<double> threshold(const std::string& key) const;
};

struct Manifest {
  std::vector<ManifestModel> models;  ///< in file order; names are unique

  /// The model named `name`, or null.
  const ManifestModel* find(const std::string& name) const;
  std::vector<std::string> names() const;
};

/// Strict: a missing or mistyped field is an input Error naming `where` and the JSON path
/// (`manifest.json: models/1/inputs/0/shape: expected 4 positive integers [N, C, H, W], got
/// [1, 3]`). A file path that leaves the bundle folder (absolute, or with `..`) is an error.
Manifest manifest_from_json(const Json& j, const std::string& where);

/// `<bundle_dir>/manifest.json`; an input Error when there is none (not a bundle) or it does not
/// parse.
Manifest read_manifest(const std::filesystem::path& bundle_dir);

}  // namespace airtrack::exporter
