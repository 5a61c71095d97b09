// `airtrack data stats <root>... [--json FILE] [--preview FILE.png]`: what an AOT-layout dataset
// holds (flights, frames, classes, horizon, range and box-area histograms).
// `airtrack data check <root>... [--json FILE] [--headers-only]`: what in it would stop or weaken
// a run (data/check.hpp); exit 1 when anything is wrong.
#include <iostream>

#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/aot.hpp"
#include "data/check.hpp"
#include "data/image.hpp"
#include "data/stats.hpp"
#include "eval/track_metrics.hpp"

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
  // The encounters an evaluation of this data would have (the metrics' own rules, no detections).
  eval::TrackMetricsCounter counter{eval::TrackMetricsParams{}};
  for (const data::Flight& f : dataset.flights)
    counter.add_flight(f, std::vector<std::vector<Detection>>(f.frames.size()));
  const eval::TrackMetrics m = counter.metrics();
  std::cout << data::format_stats(stats) << "encounters: " << m.encounters
            << " (paper: a planned aircraft under 609.6 m; " << m.observable_encounters
            << " labelled for 3 s before it, which EDR counts), " << m.aot.encounters
            << " (AOT: >= 30 frames within 700 m, coming within 330 m)\n"
            << std::flush;
  if (!a.json.empty()) {
    Json j = data::stats_to_json(stats);
    j["encounters"] = {{"paper", m.encounters},
                       {"paper_observable", m.observable_encounters},
                       {"aot", m.aot.encounters}};
    write_json_atomic(a.json, j);
  }
  if (!a.preview.empty()) {
    data::ImageLoader loader(a.reader);
    data::write_preview(a.preview, dataset, loader, a.preview_params);
    if (loader.skipped() > 0)
      spdlog::warn("preview: {} image(s) missing or unreadable, drawn as placeholders",
                   loader.skipped());
  }
  return 0;
}

struct CheckArgs {
  std::vector<std::string> roots;
  std::string json;
  bool headers_only = false;
};

int run_check(const CheckArgs& a) {
  std::vector<fs::path> roots(a.roots.begin(), a.roots.end());
  const data::Dataset dataset = data::read_aot(roots, data::ReaderConfig{});
  data::CheckOptions o;
  o.decode = !a.headers_only;
  o.threads = runtime_options().threads;
  const data::CheckReport r = data::check_dataset(dataset, o);
  std::cout << data::format_report(r) << std::flush;
  if (!a.json.empty()) write_json_atomic(a.json, data::to_json(r));
  return r.ok() ? 0 : 1;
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

  CLI::App* check = data->add_subcommand(
      "check",
      "check every frame (exists, PNG header and size, complete, decodes), box and sidecar; exit "
      "1 if anything is wrong");
  auto c = std::make_shared<CheckArgs>();
  check->add_option("roots", c->roots, "AOT part folders (each holds ImageSets/groundtruth.json)")
      ->required();
  check->add_option("--json", c->json, "also write the report as JSON to FILE");
  check->add_flag("--headers-only", c->headers_only,
                  "skip decoding: the cheap check that train, mine, track and eval run first");
  on_run(*check, [c]() { return run_check(*c); });
}

}  // namespace airtrack::cli
