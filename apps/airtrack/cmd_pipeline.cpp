// `airtrack mine|export|track|eval`: the stages after training.
#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"

namespace airtrack::cli {
namespace {

struct StageArgs {
  ConfigArgs config;
  std::string models, data, out;
};

CLI::App* add_stage(CLI::App& app, const std::string& name, const std::string& about,
                    const std::string& issue) {
  auto args = std::make_shared<StageArgs>();
  CLI::App* cmd = app.add_subcommand(name, about);
  args->config.add_to(*cmd, "configs/pipeline/*.json");
  cmd->add_option("--models", args->models, "model bundle or run folder");
  cmd->add_option("--data", args->data, "AOT-layout dataset root");
  cmd->add_option("--out", args->out, "output folder");
  on_run(*cmd, [name, issue]() -> int {
    runtime_error(name + " is not in this build yet (" + issue + ")");
  });
  return cmd;
}

}  // namespace

void add_pipeline_commands(CLI::App& app) {
  add_stage(app, "mine",
            "mine detector outputs (true and false positives) into a hard-negative bank",
            "issue 6");
  add_stage(app, "export", "export checkpoints to TorchScript and ONNX with a bundle manifest",
            "issue 8");
  add_stage(app, "track", "run the onboard chain offline and write tracks and results.json",
            "issue 7");
  add_stage(app, "eval", "score the chain or a results file: the paper's and the AOT metrics",
            "issue 7");
}

}  // namespace airtrack::cli
