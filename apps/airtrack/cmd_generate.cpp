// `airtrack generate` (filled in by the generator work).
#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"

namespace airtrack::cli {

void add_generate_command(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("generate", "write synthetic sequences in the AOT layout");
  on_run(*cmd, []() -> int { runtime_error("generate: not wired yet"); });
}

}  // namespace airtrack::cli
