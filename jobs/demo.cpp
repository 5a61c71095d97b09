#include "jobs/demo.hpp"

#include <iostream>

#include <spdlog/spdlog.h>

#include "core/fs.hpp"
#include "core/log.hpp"
#include "data/image.hpp"
#include "data/stats.hpp"
#include "eval/track_report.hpp"
#include "export/bundle_runtime.hpp"
#include "export/exporter.hpp"
#include "jobs/chain.hpp"
#include "jobs/eval_chain.hpp"
#include "jobs/eval_detect.hpp"
#include "models/checkpoint.hpp"
#include "train/align_job.hpp"
#include "train/classify_job.hpp"
#include "train/detect_job.hpp"

namespace airtrack::jobs {

namespace {

// The demo's networks are smoke-sized (8 to 64 channels) and gain nothing from bf16 (100 steps
// of the smoke detector: 3.21 s bf16 against 3.09 s fp32, channels-last, 2 threads), so they
// run in fp32 and the demo gives the same numbers on every CPU, with or without native bf16.
// The presets sized for real work keep `auto`.
void smoke_precision(recipe::TrainerConfig& t) { t.precision = "fp32"; }
void smoke_precision(models::InferenceConfig& i) { i.precision = "fp32"; }

}  // namespace

recipe::AlignConfig DemoConfig::demo_align() {
  recipe::AlignConfig c;
  c.batch_size = 4;
  c.data.val_fraction = 0.34;  // one of the three demo flights
  c.data.val_samples = 8;
  c.sample.patch_width = c.sample.patch_height = 128;
  c.sample.translation_sigma_px = 4;
  c.model.trunk.blocks = {1, 1, 1, 1};
  c.model.trunk.widths = {8, 16, 16, 32};
  c.model.trunk.stem_channels = 8;
  c.model.head_channels = 16;
  c.trainer.steps = 20;
  c.trainer.steps_per_epoch = 10;
  c.trainer.log_every = 5;
  smoke_precision(c.trainer);
  return c;
}

recipe::DetectConfig DemoConfig::demo_detect() {
  recipe::DetectConfig c;
  c.batch_size = 8;
  c.data.val_fraction = 0.34;  // one of the three demo flights
  c.data.val_crops = 4;
  c.data.val_frames = 4;
  c.alignment.mode = "truth";
  c.crops.width = c.crops.height = 128;
  c.targets.min_radius = 1;
  c.model.backbone.preset = "tiny";
  c.model.head.head_channels = 16;
  c.validation.metrics.score_threshold = 0.3;
  // 300 steps: with 30 the heatmap stayed flat, with 250 it found 5 train-flight objects to
  // mine for the classifier, with 300 it found 49 (recall 0.53 at 0.05).
  c.trainer.steps = 300;
  c.trainer.steps_per_epoch = 100;
  c.trainer.log_every = 10;
  c.trainer.optimizer.type = "adam";  // as configs/detect/default.json
  c.trainer.optimizer.lr = 5e-4;
  c.trainer.optimizer.grad_clip_norm = 0;
  smoke_precision(c.trainer);
  return c;
}

jobs::MineConfig DemoConfig::demo_mine() {
  jobs::MineConfig c;
  c.split = "train";
  smoke_precision(c.inference);
  return c;
}

recipe::ClassifyConfig DemoConfig::demo_classify() {
  recipe::ClassifyConfig c;
  c.batch_size = 16;
  c.data.val_fraction = 0.5;  // one of the two flights the detector trained on
  c.crops.size = 32;
  c.model.trunk.blocks = {1, 1, 1, 1};
  c.model.trunk.widths = {8, 16, 32, 64};
  c.model.trunk.stem_channels = 8;
  c.trainer.steps = 30;
  c.trainer.steps_per_epoch = 10;
  c.trainer.log_every = 5;
  c.trainer.optimizer.type = "adam";
  c.trainer.optimizer.lr = 0.003;
  smoke_precision(c.trainer);
  return c;
}

void validate(const DemoConfig& config) {
  validate(config.generate);
  validate(config.align);
  validate(config.detect);
  validate(config.mine);
  validate(config.classify);
  validate(config.track);
}

jobs::TrackConfig DemoConfig::demo_track() {
  jobs::TrackConfig c;
  // The smoke-sized detector scores its finds around 0.1 to 0.3: scored at the default 0.5 the
  // tables would be empty, so the demo decodes and scores from 0.1.
  c.decode.threshold = 0.1;
  c.metrics.score_threshold = 0.1;
  c.annotate.every = 5;
  c.annotate.max_frames = 20;
  smoke_precision(c.inference);
  return c;
}

void run_demo(DemoConfig config, const std::filesystem::path& out, bool overwrite,
              std::uint64_t seed, c10::Device device) {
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
  const data::synth::GenerateSummary g =
      data::synth::generate_dataset(config.generate, data_dir, overwrite);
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

  // Stage 3: the frame-alignment network (paper III-A), trained on the generated flights.
  const fs::path align_dir = out / "align";
  if (overwrite && fs::exists(align_dir)) fs::remove_all(align_dir);  // a fresh run, not a resume
  const train::AlignTrainSummary a =
      train::train_align(config.align, data_dir, align_dir, /*resume=*/false, device);
  std::cout << format_summary(a) << " -> " << align_dir.string() << "\n";

  // Stage 4: the detector (paper III-B, IV) with hard-negative mining, then its evaluation on
  // the held-out flight.
  const fs::path detect_dir = out / "detect";
  if (overwrite && fs::exists(detect_dir)) fs::remove_all(detect_dir);
  const train::DetectTrainSummary d =
      train::train_detect(config.detect, data_dir, detect_dir, /*resume=*/false, {}, device);
  std::cout << format_summary(d) << " -> " << detect_dir.string() << "\n";
  // Stage 5: mining reruns (paper III-D): the trained detector over its own train flights at a
  // low threshold, true and false positives into a bank.
  const fs::path bank = out / "mined.bank";
  if (overwrite) fs::remove(bank);
  jobs::MineInputs mi;
  mi.detector = models::best_checkpoint(detect_dir);
  mi.data = data_dir;
  mi.bank = bank;
  const jobs::MineSummary m = jobs::mine(config.mine, mi, device);
  write_json_atomic(out / "mine.json", to_json(m));
  std::cout << format_summary(m);
  // Stage 6: the secondary classifier on the bank.
  const fs::path classify_dir = out / "classify";
  if (overwrite && fs::exists(classify_dir)) fs::remove_all(classify_dir);
  const train::ClassifyTrainSummary c =
      train::train_classify(config.classify, bank, classify_dir, /*resume=*/false, {}, device);
  std::cout << format_summary(c) << " -> " << classify_dir.string() << "\n";
  // Stage 7: the detector on the held-out flight, secondary classifier off and on.
  jobs::DetectEvalOptions eo;
  eo.max_frames = 0;
  eo.classifier = models::best_checkpoint(classify_dir).string();
  const jobs::DetectEvalResult e =
      jobs::evaluate_detector(models::best_checkpoint(detect_dir), data_dir, eo, device);
  write_json_atomic(detect_dir / "eval.json", to_json(e));
  std::cout << "eval detect (held-out flight, smoke-sized detector and classifier), SC off:\n"
            << eval::format_metrics(e.metrics) << "SC on (classifier threshold "
            << e.classifier_threshold << "):\n"
            << eval::format_metrics(e.sc_on) << jobs::format_sweep(e.sweep, e.sc_on_sweep);
  // Stage 8: every model into a bundle for the onboard runtime (TorchScript + ONNX, each proven
  // equal to LibTorch before it is kept): `airtrack export --run`.
  const fs::path bundle_dir = out / "bundle";
  if (overwrite && fs::exists(bundle_dir)) fs::remove_all(bundle_dir);
  exporter::BundleOptions bo;
  bo.exports.overwrite = overwrite;
  const exporter::BundleSummary b = exporter::export_run_bundle(out, bundle_dir, bo);
  std::cout << exporter::format_summary(b.models) << "bundle: " << b.manifest.string() << "\n";
  // Stage 9: the whole chain from the bundle's TorchScript files on the held-out flights, SC off
  // and SC on: `airtrack eval --models runs/demo/bundle`.
  const fs::path eval_dir = out / "eval";
  if (overwrite && fs::exists(eval_dir)) fs::remove_all(eval_dir);
  jobs::TrackInputs ti;
  ti.detector = bundle_dir;
  ti.data = data_dir;
  ti.split = "val";
  const jobs::ChainModels models = jobs::load_bundle_chain(bundle_dir, config.track, device);
  const jobs::TrackRun t =
      jobs::evaluate_chain(config.track, ti, eval_dir, overwrite, device, &models);
  std::cout << "eval (the chain from the bundle, TorchScript, on the held-out flight, " << t.frames
            << " frames, " << t.frames_per_s << " frames/s, smoke-sized models scored from 0.1):\n"
            << eval::format_track_table(jobs::report_columns(t))
            << "report: " << (eval_dir / eval::kReportFile).string() << "\n";
  std::cout << "demo outputs: " << out.string()
            << " (data/, stats.json, preview.png, align/, detect/ with eval.json, mined.bank, "
               "mine.json, classify/, bundle/, eval/ with report.md and annotated/, log.txt)\n";
}

}  // namespace airtrack::jobs
