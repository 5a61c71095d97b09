// `airtrack data stats <root>... [--json FILE] [--preview FILE.png]`: what an AOT-layout dataset
// holds (flights, frames, classes, horizon, range and box-area histograms).
#include <iostream>

#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/aot.hpp"
#include "data/image.hpp"
#include "data/stats.hpp"

namespace airtrack::cli {
namespace {

struct StatsArgs {
  std::vector<std::string> roots;
  std::string json, preview;
  data::ReaderConfig reader;
  data::PreviewParams preview_params;
};

int run_stats(const StatsArgs& a) {
  std::vector<fs::path> roots(a.roots.begin(), a.roots.end());
  const data::Dataset dataset = data::read_aot(roots, a.reader);
  const data::DatasetStats stats = data::compute_stats(dataset);
  std::cout << data::format_stats(stats) << std::flush;
  if (!a.json.empty()) write_json_atomic(a.json, data::stats_to_json(stats));
  if (!a.preview.empty()) {
    data::ImageLoader loader(a.reader);
    data::write_preview(a.preview, dataset, loader, a.preview_params);
    if (loader.skipped() > 0)
      spdlog::warn("preview: {} image(s) missing or unreadable, drawn as placeholders",
                   loader.skipped());
  }
  return 0;
}

}  // namespace

void add_data_commands(CLI::App& app) {
  CLI::App* data = app.add_subcommand("data", "inspect AOT-layout datasets");
  data->require_subcommand(1);
  CLI::App* stats = data->add_subcommand(
      "stats", "dataset statistics: flights, frames, classes, horizon, range and box area");
  auto a = std::make_shared<StatsArgs>();
  stats->add_option("roots", a->roots, "AOT part folders (each holds ImageSets/groundtruth.json)")
      ->required();
  stats->add_option("--json", a->json, "also write the statistics as JSON to FILE");
  stats->add_option("--preview", a->preview,
                    "write a PNG contact sheet of sample frames with boxes and zoomed crops");
  stats->add_option("--preview-frames", a->preview_params.frames, "frames in the contact sheet")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  stats
      ->add_option("--missing-images", a->reader.missing_images,
                   "what a missing image in the preview does: error or skip")
      ->capture_default_str()
      ->check(CLI::IsMember({"error", "skip"}));
  on_run(*stats, [a]() { return run_stats(*a); });
}

}  // namespace airtrack::cli
