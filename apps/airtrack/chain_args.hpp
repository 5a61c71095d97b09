#pragma once
// The options `track` and bare `eval` share: which models run the chain, on which data, into
// which folder.

#include <string>

#include <c10/core/Device.h>
#include <CLI/CLI.hpp>

#include "apps/airtrack/cli.hpp"
#include "jobs/chain.hpp"
#include "jobs/track.hpp"

namespace airtrack::cli {

struct ChainArgs {
  ConfigArgs config;
  jobs::ChainSource source;
  std::string data, flight, out, json;
  std::string split = "all";
  bool overwrite = false;

  void add_to(CLI::App& cmd);
  /// Usage errors for a missing --data or --out.
  void require() const;
  /// The run's inputs and, for a bundle, its networks (jobs::resolve_chain).
  jobs::ResolvedChain resolve(const jobs::TrackConfig& config, c10::Device device) const;
};

}  // namespace airtrack::cli
