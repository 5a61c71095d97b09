#include "workflow/demo.hpp"

#include <iostream>

#include <spdlog/spdlog.h>

#include "core/fs.hpp"
#include "core/log.hpp"
#include "data/image.hpp"
#include "data/stats.hpp"

namespace airtrack::workflow {

void validate(const DemoConfig& config) { data::validate(config.generate); }

void run_demo(DemoConfig config, const std::filesystem::path& out, bool overwrite,
              std::uint64_t seed) {
  if (config.generate.seed == -1) config.generate.seed = std::int64_t(seed);
  validate(config);
  prepare_output_dir(out, overwrite);
  write_resolved_config(out, config::to_json(config));
  add_log_file(out / "log.txt");

  // Stage 1: the dataset, in the AOT layout.
  const fs::path data_dir = out / "data";
  spdlog::info("demo: generating {} flights x {} frames at {}x{} into {}", config.generate.flights,
               config.generate.frames_per_flight, config.generate.camera.width,
               config.generate.camera.height, data_dir.string());
  const data::GenerateSummary g = data::generate_dataset(config.generate, data_dir, overwrite);
  spdlog::info("demo: generated {} frames, {} labelled objects ({} aircraft) in {:.1f} s", g.frames,
               g.objects, g.aircraft, g.seconds);

  // Stage 2: read it back through the AOT reader, as every later stage does.
  const data::Dataset dataset = data::read_aot(data_dir, config.reader);
  const data::DatasetStats stats = data::compute_stats(dataset);
  write_json_atomic(out / "stats.json", data::stats_to_json(stats));
  data::ImageLoader loader(config.reader);
  data::write_preview(out / "preview.png", dataset, loader);
  if (stats.frames != g.frames)
    runtime_error("demo: the reader found " + std::to_string(stats.frames) +
                  " frames, the generator wrote " + std::to_string(g.frames));

  std::cout << data::format_stats(stats) << "\n";
  std::cout << "demo outputs: " << out.string() << " (data/, stats.json, preview.png, log.txt)\n";
}

}  // namespace airtrack::workflow
