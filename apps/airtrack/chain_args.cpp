#include "apps/airtrack/chain_args.hpp"

#include "core/error.hpp"

namespace airtrack::cli {

void ChainArgs::add_to(CLI::App& cmd, bool with_thresholds) {
  config.add_to(cmd, "configs/track/default.json");
  cmd.add_option("--models", source.models,
                 "a bundle (`airtrack export --run`) or a run folder with detect/ [secondary/] "
                 "[classify/] (the demo's layout); replaces --detector/--secondary/--classifier");
  cmd.add_option("--backend", source.backend,
                 "libtorch (C++ modules from checkpoints) or torchscript (a bundle's files); "
                 "default: torchscript for a bundle, libtorch otherwise")
      ->check(CLI::IsMember({"libtorch", "torchscript"}));
  cmd.add_option("--detector", source.detector, "`train detect` checkpoint (primary)");
  cmd.add_option("--secondary", source.secondary,
                 "secondary detector checkpoint: run the cascade (paper III-B)");
  cmd.add_option("--classifier", source.classifier,
                 "`train classify` checkpoint: the SC-on branch (paper III-D)");
  cmd.add_option(
      "--aligner", source.aligner,
      "`train align` checkpoint: FlowNet alignment (default: the alignment setting, onboard: "
      "the detector run's FlowNet, else LK)");
  // Not ->required(): on `eval` that would also bind its subcommands (checked in require()).
  cmd.add_option("--data", data, "AOT-layout dataset root (required)");
  cmd.add_option("--flight", flight, "only this flight id (default: every flight)");
  if (with_thresholds)
    cmd.add_option("--thresholds", thresholds,
                   "a thresholds.json of `airtrack eval thresholds`: the SC-off and SC-on score "
                   "thresholds chosen on the detector run's val flights, one per size band with "
                   "thresholds.size_edges_px (replaces metrics.score_threshold, "
                   "metrics.size_thresholds and sc_on_*)");
  cmd.add_option("--split", split, "all, or the detector run's train or val flights")
      ->check(CLI::IsMember({"all", "train", "val"}))
      ->capture_default_str();
  cmd.add_option("--out", out, "output folder, empty or new (required)");
  cmd.add_option("--json", json, "also write the run summary as JSON to this file");
  cmd.add_flag("--overwrite", overwrite, "write into a non-empty output folder");
}

jobs::TrackConfig ChainArgs::load_config() const {
  auto c = config.load<jobs::TrackConfig>();
  if (!thresholds.empty()) jobs::apply_thresholds(thresholds, c);
  return c;
}

void ChainArgs::require() const {
  if (data.empty()) usage_error("--data is required");
  if (out.empty()) usage_error("--out is required");
}

jobs::ResolvedChain ChainArgs::resolve(const jobs::TrackConfig& config, c10::Device device) const {
  require();
  jobs::TrackInputs in;
  in.data = data;
  in.split = split;
  if (!flight.empty()) in.flight = flight;
  return jobs::resolve_chain(source, in, config, device);
}

}  // namespace airtrack::cli
