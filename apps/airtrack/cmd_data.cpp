// `airtrack data stats` (filled in by the reader work).
#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"

namespace airtrack::cli {

void add_data_commands(CLI::App& app) {
  CLI::App* data = app.add_subcommand("data", "inspect AOT-layout datasets");
  data->require_subcommand(1);
  CLI::App* stats = data->add_subcommand("stats", "dataset statistics");
  on_run(*stats, []() -> int { runtime_error("data stats: not wired yet"); });
}

}  // namespace airtrack::cli
