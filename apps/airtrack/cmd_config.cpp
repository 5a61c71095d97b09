// `airtrack config show <kind>`: prints a resolved config (defaults <- file <- --set).
#include <iostream>

#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"
#include "data/synth/generator.hpp"
#include "jobs/demo.hpp"
#include "jobs/mine.hpp"
#include "jobs/track.hpp"
#include "recipe/align.hpp"
#include "recipe/classify.hpp"
#include "recipe/detect.hpp"

namespace airtrack::cli {
namespace {

struct Kind {
  std::string name, about;
  std::function<Json(const ConfigArgs&)> resolve;
};

// A config kind whose resolved value also passes its cross-field `validate`.
template <class C>
Kind kind(std::string name, std::string about) {
  return {std::move(name), std::move(about), [](const ConfigArgs& a) {
            const C c = a.load<C>();
            validate(c);
            return config::to_json(c);
          }};
}

// Every config the command reads; `config show` and the tests walk this list.
std::vector<Kind> kinds() {
  return {
      kind<data::synth::GenerateConfig>("generate", "airtrack generate"),
      kind<jobs::DemoConfig>("demo", "airtrack demo"),
      kind<jobs::QuickDemoConfig>("demo_quick", "airtrack demo --quick"),
      kind<jobs::MineConfig>("mine", "airtrack mine"),
      kind<recipe::AlignConfig>("align", "airtrack train align"),
      kind<recipe::DetectConfig>("detect", "airtrack train detect"),
      kind<recipe::ClassifyConfig>("classify", "airtrack train classify"),
      kind<jobs::TrackConfig>("track", "airtrack track, eval results"),
  };
}

}  // namespace

void add_config_commands(CLI::App& app) {
  CLI::App* config = app.add_subcommand("config", "inspect configs");
  config->require_subcommand(1);
  CLI::App* show = config->add_subcommand("show", "print a resolved config as JSON");
  auto args = std::make_shared<ConfigArgs>();
  auto name = std::make_shared<std::string>();
  std::vector<std::string> names;
  std::string help = "config kind:";
  for (const Kind& k : kinds()) {
    names.push_back(k.name);
    help += " " + k.name + " (" + k.about + ")";
  }
  show->add_option("kind", *name, help)->required()->check(CLI::IsMember(names));
  args->add_to(*show, "configs/<kind>/*.json");
  on_run(*show, [args, name]() {
    for (const Kind& k : kinds())
      if (k.name == *name) std::cout << k.resolve(*args).dump(2) << "\n";
    return 0;
  });
}

}  // namespace airtrack::cli
