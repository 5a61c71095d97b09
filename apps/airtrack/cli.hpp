#pragma once
// Shared plumbing of the `airtrack` command: every subcommand registers itself here and stays a
// few lines that parse arguments and call the library (STYLE.md, "Layers").

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/config.hpp"
#include "core/runtime.hpp"

namespace airtrack::cli {

/// `--config FILE` and repeatable `--set key.path=value` of a subcommand.
struct ConfigArgs {
  std::optional<std::string> file;
  std::vector<std::string> overrides;

  void add_to(CLI::App& cmd, const std::string& preset_hint);
  template <class C>
  C load() const {
    return config::load<C>(file ? std::optional<std::filesystem::path>(*file) : std::nullopt,
                           overrides);
  }
};

/// The runtime options (`--threads`, `--device`, `--seed`, `--log-level`), parsed on the top
/// level and accepted after any subcommand.
RuntimeOptions& runtime_options();

/// A subcommand's action: runs after parsing, with the runtime applied; returns the exit code.
using Action = std::function<int()>;
/// Sets `cmd`'s action (what runs when it is the chosen subcommand).
void on_run(CLI::App& cmd, Action action);

// One registration function per command group (cmd_<group>.cpp).
void add_generate_command(CLI::App& app);
void add_data_commands(CLI::App& app);
void add_config_commands(CLI::App& app);
void add_train_commands(CLI::App& app);
void add_mine_command(CLI::App& app);
void add_track_command(CLI::App& app);
void add_eval_commands(CLI::App& app);
void add_export_command(CLI::App& app);
void add_demo_command(CLI::App& app);

/// Parses and runs; every error becomes one line `airtrack: error: ...` on stderr and exit 2
/// (usage, config) or 1 (everything else).
int run(int argc, char** argv);

}  // namespace airtrack::cli
