// `airtrack track`.
#include <filesystem>
#include <iostream>

#include "apps/airtrack/chain_args.hpp"
#include "apps/airtrack/cli.hpp"
#include "core/fs.hpp"
#include "jobs/chain.hpp"
#include "jobs/track.hpp"

namespace airtrack::cli {
namespace {

/// `airtrack track`: the chain over a dataset; results, tracks and metrics into a folder.
void add_track(CLI::App& app) {
  auto args = std::make_shared<ChainArgs>();
  CLI::App* cmd = app.add_subcommand(
      "track",
      "run the onboard chain offline (alignment, detector or cascade, tracker, SC, intruder "
      "state) and write results.json, tracks.json, metrics.json and annotated frames");
  cmd->footer(
      "Annotated frames and video: --set annotate.every=N (configs/track/default.json). "
      "--models takes a bundle of `airtrack export --run` (TorchScript backend) or a run folder.");
  args->add_to(*cmd);
  on_run(*cmd, [args]() {
    const jobs::TrackConfig config = args->load_config();
    const c10::Device device = parse_device(runtime_options().device);
    const jobs::ResolvedChain chain = args->resolve(config, device);
    const jobs::TrackRun r = jobs::track(config, chain.inputs, args->out, args->overwrite, device,
                                         chain.models ? &*chain.models : nullptr);
    std::cout << jobs::format_run(r);
    if (!args->json.empty()) write_json_atomic(args->json, to_json(r));
    return 0;
  });
}

}  // namespace

void add_track_command(CLI::App& app) { add_track(app); }

}  // namespace airtrack::cli
