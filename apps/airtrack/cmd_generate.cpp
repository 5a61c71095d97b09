// `airtrack generate --config F --out DIR [--set k=v]... [--overwrite]`: synthetic sequences in
// the AOT layout (data/generator.hpp holds everything; this only parses and reports).
#include <iostream>

#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"
#include "data/synth/generator.hpp"

namespace airtrack::cli {

void add_generate_command(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("generate", "write synthetic sequences in the AOT layout");
  auto args = std::make_shared<ConfigArgs>();
  auto out = std::make_shared<std::string>();
  auto overwrite = std::make_shared<bool>(false);
  args->add_to(*cmd, "configs/generate/{smoke,default,paper}.json");
  cmd->add_option("--out", *out, "output folder (the AOT part root)")->required();
  cmd->add_flag("--overwrite", *overwrite, "write into an existing non-empty folder");
  on_run(*cmd, [args, out, overwrite]() {
    auto config = args->load<data::synth::GenerateConfig>();
    // A config seed of -1 defers to the global --seed; the resolved config records the value.
    if (config.seed < 0) config.seed = std::int64_t(runtime_options().seed & INT64_MAX);
    const data::synth::GenerateSummary s = data::synth::generate_dataset(config, *out, *overwrite);
    std::cout << "generate: " << s.flights << " flights, " << s.frames << " frames ("
              << s.empty_frames << " without objects), " << s.objects << " boxes (" << s.aircraft
              << " aircraft) in " << s.seconds << " s -> " << s.groundtruth.string() << "\n";
    return 0;
  });
}

}  // namespace airtrack::cli
