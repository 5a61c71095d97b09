// `airtrack demo`: the whole chain on its embedded default dataset.
#include "apps/airtrack/cli.hpp"
#include "jobs/demo.hpp"

namespace airtrack::cli {

void add_demo_command(CLI::App& app) {
  struct Args {
    ConfigArgs config;
    std::string out = "runs/demo";
    bool overwrite = false;
    bool quick = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "demo",
      "generate a small synthetic dataset and run every stage of the chain on it (about 8 min on "
      "2 cores; --quick: 30 s)");
  args->config.add_to(*cmd, "none needed: the defaults are the embedded demo");
  cmd->add_option("--out", args->out, "output folder")->capture_default_str();
  cmd->add_flag("--overwrite", args->overwrite, "reuse a non-empty output folder");
  cmd->add_flag("--quick", args->quick,
                "smoke-sized models on 3 flights x 40 frames: the plumbing in 30 s (CI, tests), "
                "not quality");
  on_run(*cmd, [args] {
    const jobs::DemoConfig config = args->quick ? args->config.load<jobs::QuickDemoConfig>()
                                                : args->config.load<jobs::DemoConfig>();
    jobs::run_demo(config, args->out, args->overwrite, runtime_options().seed,
                   parse_device(runtime_options().device), args->quick);
    return 0;
  });
}

}  // namespace airtrack::cli
