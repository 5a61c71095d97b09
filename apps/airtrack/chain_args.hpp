#pragma once
// The options `track` and bare `eval` share: which models run the chain, on which data, into
// which folder.

#include <string>

#include <c10/core/Device.h>
#include <CLI/CLI.hpp>

#include "apps/airtrack/cli.hpp"
#include "jobs/chain.hpp"
#include "jobs/eval_chain.hpp"
#include "jobs/track.hpp"

namespace airtrack::cli {

struct ChainArgs {
  ConfigArgs config;
  jobs::ChainSource source;
  std::string data, flight, out, json;
  std::string split = "all";
  std::string thresholds;  ///< a thresholds.json of `eval thresholds`
  bool overwrite = false;

  /// The options on `cmd` (the current `split` is --split's default); `with_thresholds` adds
  /// --thresholds.
  void add_to(CLI::App& cmd, bool with_thresholds = true);
  /// The config (--config, --set), then the score thresholds of --thresholds when given.
  jobs::TrackConfig load_config() const;
  /// Usage errors for a missing --data or --out.
  void require() const;
  /// The run's inputs and, for a bundle, its networks (jobs::resolve_chain).
  jobs::ResolvedChain resolve(const jobs::TrackConfig& config, c10::Device device) const;
};

}  // namespace airtrack::cli
