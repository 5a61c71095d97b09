// `airtrack demo`: the whole chain on its embedded default dataset.
#include "apps/airtrack/cli.hpp"
#include "jobs/demo.hpp"

namespace airtrack::cli {

void add_demo_command(CLI::App& app) {
  struct Args {
    ConfigArgs config;
    std::string out = "runs/demo";
    bool overwrite = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "demo", "generate a small synthetic dataset and run every stage of the chain on it");
  args->config.add_to(*cmd, "none needed: the defaults are the embedded demo");
  cmd->add_option("--out", args->out, "output folder")->capture_default_str();
  cmd->add_flag("--overwrite", args->overwrite, "reuse a non-empty output folder");
  on_run(*cmd, [args] {
    jobs::run_demo(args->config.load<jobs::DemoConfig>(), args->out, args->overwrite,
                   runtime_options().seed, parse_device(runtime_options().device));
    return 0;
  });
}

}  // namespace airtrack::cli
