#include "apps/airtrack/cli.hpp"

#include <csignal>
#include <cstdio>
#include <map>

#include <c10/util/Exception.h>

#include "core/error.hpp"

namespace airtrack::cli {
namespace {

std::map<const CLI::App*, Action>& actions() {
  static std::map<const CLI::App*, Action> a;
  return a;
}

// The deepest chosen subcommand, e.g. `train detect`.
const CLI::App* chosen(const CLI::App& app) {
  for (const CLI::App* sub : app.get_subcommands())
    if (sub->parsed()) return chosen(*sub);
  return &app;
}

void fall_through(CLI::App& app) {
  for (CLI::App* sub : app.get_subcommands({})) {
    sub->fallthrough();
    fall_through(*sub);
  }
}

std::string first_line(const std::string& s) { return s.substr(0, s.find('\n')); }

int report(const std::string& what, int code) {
  std::fprintf(stderr, "airtrack: error: %s\n", first_line(what).c_str());
  return code;
}

}  // namespace

void ConfigArgs::add_to(CLI::App& cmd, const std::string& preset_hint) {
  cmd.add_option("--config", file, "JSON config file (presets: " + preset_hint + ")")
      ->check(CLI::ExistingFile);
  cmd.add_option("--set", overrides, "override a config value: key.path=value (repeatable)")
      ->take_all();
}

RuntimeOptions& runtime_options() {
  static RuntimeOptions options;
  return options;
}

void on_run(CLI::App& cmd, Action action) { actions()[&cmd] = std::move(action); }

int run(int argc, char** argv) {
  // Past a file-size limit (ulimit -f) a write fails with EFBIG, reported as a one-line error
  // like a full disk, instead of SIGXFSZ killing the process mid-file.
  std::signal(SIGXFSZ, SIG_IGN);
  CLI::App app{
      "airtrack: data generation, training, hard-negative mining, evaluation and export for "
      "AirTrack, vision-only detect-and-avoid.",
      "airtrack"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "airtrack 0.1.0");
  RuntimeOptions& rt = runtime_options();
  app.add_option("--threads", rt.threads, "intra-op threads (0 = all hardware threads)")
      ->capture_default_str();
  app.add_option("--device", rt.device, "cpu, cuda or cuda:N")->capture_default_str();
  app.add_option("--seed", rt.seed,
                 "random seed; on `train align|detect|classify` it replaces the config's seed")
      ->each([&rt](const std::string&) { rt.seed_given = true; })
      ->capture_default_str();
  app.add_option("--log-level", rt.log_level, "trace, debug, info, warn, error or off")
      ->capture_default_str();

  add_generate_command(app);
  add_data_commands(app);
  add_train_commands(app);
  add_mine_command(app);
  add_track_command(app);
  add_eval_commands(app);
  add_export_command(app);
  add_config_commands(app);
  add_demo_command(app);
  // The runtime options may follow any subcommand: `airtrack generate ... --threads 2`.
  fall_through(app);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    return report(std::string(e.what()) + " (see --help)", 2);
  }

  try {
    apply_runtime(rt);
    const CLI::App* cmd = chosen(app);
    auto it = actions().find(cmd);
    if (it == actions().end())
      return report(cmd->get_name() + ": choose a subcommand (see --help)", 2);
    return it->second();
  } catch (const Error& e) {
    return report(e.what(), e.exit_code());
  } catch (const CLI::Error& e) {
    return report(e.what(), 2);
  } catch (const c10::Error& e) {
    return report(e.what_without_backtrace(), 1);
  } catch (const std::exception& e) {
    return report(e.what(), 1);
  }
}

}  // namespace airtrack::cli
