#pragma once
// What the three training runs are: their typed configs (configs/<kind>/*.json, strictly
// parsed, `--set` overrides), carried as the resolved config in every checkpoint they write
// (models/checkpoint.hpp), and read back by every job that runs their models. The configs of
// the runs live here, below train/, so that pipeline/'s users, export/ and jobs/ can read a
// checkpoint's run without the trainer.

#include <filesystem>
#include <string>

#include "core/config.hpp"
#include "models/checkpoint.hpp"

namespace airtrack::recipe {

/// The resolved config a checkpoint carries, strictly parsed as `Config` (AlignConfig,
/// DetectConfig, ClassifyConfig; Config::kKind is the checkpoint kind). A usage Error for a
/// checkpoint of another kind; a config Error naming the file and the key otherwise.
template <class Config>
Config config_of(const models::CheckpointInfo& info, const std::string& where) {
  if (info.kind != Config::kKind)
    usage_error(where + ": a '" + info.kind + "' checkpoint, expected '" + Config::kKind + "'");
  return config::from_json<Config>(info.config, where);
}

template <class Config>
Config read_config(const std::filesystem::path& checkpoint) {
  return config_of<Config>(models::read_checkpoint_info(checkpoint), checkpoint.string());
}

}  // namespace airtrack::recipe
