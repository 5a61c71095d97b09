// `airtrack demo`: the whole chain on its embedded default dataset.
#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"

namespace airtrack::cli {

void add_demo_command(CLI::App& app) {
  CLI::App* cmd =
      app.add_subcommand("demo", "generate a small dataset and run the whole chain on it");
  on_run(*cmd, []() -> int { runtime_error("demo: not wired yet"); });
}

}  // namespace airtrack::cli
