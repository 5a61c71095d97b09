// `airtrack mine`.
#include <filesystem>
#include <iostream>

#include "apps/airtrack/cli.hpp"
#include "core/fs.hpp"
#include "jobs/mine.hpp"

namespace airtrack::cli {
namespace {

struct MineArgs {
  ConfigArgs config;
  std::string detector, secondary, aligner, data, out, json;
};

/// `airtrack mine`: the cascade over a dataset at a low threshold; TPs and FPs into a bank.
void add_mine(CLI::App& app) {
  auto args = std::make_shared<MineArgs>();
  CLI::App* cmd = app.add_subcommand(
      "mine", "mine detector outputs (true and false positives) into a bank; reruns add to it");
  args->config.add_to(*cmd, "configs/mine/default.json");
  cmd->add_option("--detector", args->detector, "`train detect` checkpoint (primary)")->required();
  cmd->add_option("--secondary", args->secondary,
                  "secondary detector checkpoint: run the cascade (paper III-B)");
  cmd->add_option(
      "--aligner", args->aligner,
      "`train align` checkpoint: FlowNet alignment (default: the alignment setting, onboard: "
      "the detector run's FlowNet, else LK)");
  cmd->add_option("--data", args->data, "AOT-layout dataset root")->required();
  cmd->add_option("--out", args->out, "bank file, created or added to")->required();
  cmd->add_option("--json", args->json, "also write the summary as JSON to this file");
  on_run(*cmd, [args]() {
    const auto config = args->config.load<jobs::MineConfig>();
    jobs::MineInputs in;
    in.detector = args->detector;
    if (!args->secondary.empty()) in.secondary = args->secondary;
    if (!args->aligner.empty()) in.aligner = args->aligner;
    in.data = args->data;
    in.bank = args->out;
    const jobs::MineSummary s = jobs::mine(config, in, parse_device(runtime_options().device));
    std::cout << format_summary(s);
    if (!args->json.empty()) write_json_atomic(args->json, to_json(s));
    return 0;
  });
}

}  // namespace

void add_mine_command(CLI::App& app) { add_mine(app); }

}  // namespace airtrack::cli
