#include "jobs/demo.hpp"

#include <iostream>

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "core/fs.hpp"
#include "core/log.hpp"
#include "data/image.hpp"
#include "data/stats.hpp"
#include "eval/track_report.hpp"
#include "export/bundle_runtime.hpp"
#include "export/exporter.hpp"
#include "jobs/chain.hpp"
#include "jobs/eval_align.hpp"
#include "jobs/eval_chain.hpp"
#include "jobs/eval_detect.hpp"
#include "models/checkpoint.hpp"
#include "train/align_job.hpp"
#include "train/classify_job.hpp"
#include "train/detect_job.hpp"

namespace airtrack::jobs {

namespace {

// The demo's networks are small (8 to 128 channels) and gain nothing from bf16 (100 steps
// of the smoke detector: 3.21 s bf16 against 3.09 s fp32, channels-last, 2 threads), so they
// run in fp32 and the demo gives the same numbers on every CPU, with or without native bf16.
// The presets sized for real work keep `auto`.
void fp32(recipe::TrainerConfig& t) { t.precision = "fp32"; }
void fp32(models::InferenceConfig& i) { i.precision = "fp32"; }

// The demo's last line: how the chain did, in words.
std::string verdict(const TrackRun& t, bool quick) {
  const eval::TrackMetrics& m = t.has_sc ? t.sc_on : t.sc_off;
  std::string s = fmt::format(
      "demo: on its {} held-out flight{} the chain{} found {} of the {} labelled objects "
      "(R {:.2f}) with {} false positives (P {:.2f}, {:.3f} per frame)",
      t.flights, t.flights == 1 ? "" : "s", t.has_sc ? " with its classifier (SC on)" : "",
      m.true_positives, m.truth, m.recall, m.false_positives, m.precision, m.fppi);
  if (t.has_sc)
    s += fmt::format("; the classifier removed {} of the primary's {} false positives",
                     t.sc_off.false_positives - t.sc_on.false_positives, t.sc_off.false_positives);
  if (quick) return s + ". Quick mode: smoke-sized models, this shows the plumbing, not quality.";
  const bool works = m.precision >= 0.9 && m.recall >= 0.6;
  return s + (works ? ". That is a working system (P >= 0.9 and R >= 0.6)."
                    : ". Below P 0.9 / R 0.6: not yet a working system (see eval/report.md).");
}

// ---- The quick demo: smoke-sized models on 3 flights x 40 frames -------------------------

recipe::AlignConfig quick_align() {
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
  fp32(c.trainer);
  return c;
}

recipe::DetectConfig quick_detect() {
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
  fp32(c.trainer);
  return c;
}

jobs::MineConfig quick_mine() {
  jobs::MineConfig c;
  c.split = "train";
  fp32(c.inference);
  return c;
}

recipe::ClassifyConfig quick_classify() {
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
  fp32(c.trainer);
  return c;
}

jobs::TrackConfig quick_track() {
  jobs::TrackConfig c;
  // The smoke-sized detector scores its finds around 0.1 to 0.3: scored at the default 0.5 the
  // tables would be empty, so the quick demo decodes and scores from 0.1.
  c.decode.threshold = 0.1;
  c.metrics.score_threshold = 0.1;
  c.annotate.every = 5;
  c.annotate.max_frames = 20;
  fp32(c.inference);
  return c;
}

// ---- The demo: a small but real run -------------------------------------------------------

// The demo's own dataset: 50 flights x 60 frames at 640x512 (about 20 s to generate), two or
// three aircraft per flight that first appear at 250 m to 1 km and close at 10 to 60 m/s, no
// drones (unplanned drones 30-200 m away are a few pixels: not learnable in this budget). 6
// flights are held out (detect.data.val_fraction).
data::synth::GenerateConfig full_generate() {
  data::synth::GenerateConfig c;
  c.flights = 50;
  c.frames_per_flight = 60;
  c.intruders.min_per_flight = 2;
  c.intruders.max_per_flight = 3;
  c.intruders.min_range_m = 250;
  c.intruders.max_range_m = 1000;
  c.intruders.min_closing_mps = 10;
  c.intruders.max_closing_mps = 60;
  c.intruders.drone_weight = 0;
  return c;
}

// FlowNet at the quick demo's size, 200 steps (7 s). In this budget it does not learn to beat LK
// (val corner error, median: FlowNet 2.4 px, LK 0.58 px, identity 2.1 px; a 4x wider
// correlation FlowNet trained for 600 steps, 36 s, was no better), so the demo reports it (stage 3)
// and exports it, and the chain aligns with LK, FlowNet's fallback onboard.
recipe::AlignConfig full_align() {
  recipe::AlignConfig c = quick_align();
  c.data.val_fraction = 0.12;
  c.trainer.steps = 200;
  c.trainer.steps_per_epoch = 100;
  c.trainer.log_every = 20;
  return c;
}

// The tiny HRNet on 128 px crops, 5000 steps (about 4.5 min). On the held-out flights at 0.5
// (SC off), seed 1 at 3000 steps: P 0.856, R 0.849; seed 2: P 0.847, R 0.690 at 3000 steps,
// P 0.849, R 0.722 at 5000. Data, not capacity, was what it lacked: on 6 train flights (instead
// of 44) it reached R 0.17; a 4x wider custom HRNet, 1500 steps (205 s), gave P 0.69, R 0.73.
recipe::DetectConfig full_detect() {
  recipe::DetectConfig c;
  c.batch_size = 16;
  c.data.val_fraction = 0.12;
  c.data.val_crops = 16;
  c.data.val_frames = 8;
  c.alignment.mode = "truth";
  c.crops.width = c.crops.height = 128;
  c.crops.random = 0.3;
  c.crops.positive = 0.45;
  c.targets.min_radius = 1;
  c.model.backbone.preset = "tiny";
  c.model.head.head_channels = 16;
  c.trainer.steps = 5000;
  c.trainer.steps_per_epoch = 500;
  c.trainer.log_every = 50;
  c.trainer.optimizer.type = "adam";
  c.trainer.optimizer.lr = 1e-3;
  c.trainer.optimizer.grad_clip_norm = 0;
  c.trainer.schedule.warmup_steps = 50;
  c.trainer.schedule.cycle_steps = 5000;
  c.trainer.schedule.cycle_mult = 1;
  fp32(c.trainer);
  return c;
}

// Mining at 0.2 keeps the false positives that matter at the operating threshold (0.5); 1200 of
// the 2640 train frames give about 9,000 false positives to learn from in 50 s.
jobs::MineConfig full_mine() {
  jobs::MineConfig c = quick_mine();
  c.threshold = 0.2;
  c.max_frames = 1200;
  c.alignment = "lk";
  return c;
}

// 48 px crops and a 0.95 recall target: on the same bank, 32 px crops with a 0.98 target removed
// 13 % of the primary's false positives at 0.5 on the held-out flights, these remove 69 %.
recipe::ClassifyConfig full_classify() {
  recipe::ClassifyConfig c;
  c.batch_size = 64;
  c.data.val_fraction = 0.2;
  c.crops.size = 48;
  c.validation.target_recall = 0.95;
  c.model.trunk.blocks = {1, 1, 1, 1};
  c.model.trunk.widths = {16, 32, 64, 128};
  c.model.trunk.stem_channels = 16;
  c.trainer.steps = 1500;
  c.trainer.steps_per_epoch = 300;
  c.trainer.log_every = 20;
  c.trainer.optimizer.type = "adam";
  c.trainer.optimizer.lr = 0.002;
  c.trainer.schedule.warmup_steps = 20;
  fp32(c.trainer);
  return c;
}

jobs::TrackConfig full_track() {
  jobs::TrackConfig c;
  c.alignment = "lk";
  c.annotate.every = 3;
  c.annotate.max_frames = 120;
  c.annotate.scale = 1;  // the frames are 640x512: full size
  fp32(c.inference);
  return c;
}

}  // namespace

DemoConfig::DemoConfig()
    : generate(full_generate()),
      align(full_align()),
      detect(full_detect()),
      mine(full_mine()),
      classify(full_classify()),
      track(full_track()) {}

QuickDemoConfig::QuickDemoConfig() {
  generate = data::synth::GenerateConfig{};
  align = quick_align();
  detect = quick_detect();
  mine = quick_mine();
  classify = quick_classify();
  track = quick_track();
}

void validate(const DemoConfig& config) {
  validate(config.generate);
  validate(config.align);
  validate(config.detect);
  validate(config.mine);
  validate(config.classify);
  validate(config.track);
}

void run_demo(DemoConfig config, const std::filesystem::path& out, bool overwrite,
              std::uint64_t seed, c10::Device device, bool quick) {
  if (config.generate.seed == -1) config.generate.seed = std::int64_t(seed);
  // The tracker's angular rates and the ARE's fallback truth take their degrees per pixel from
  // the frames' width and the generated camera's field of view.
  config.track.intruder.hfov_deg = config.track.metrics.hfov_deg = config.generate.camera.hfov_deg;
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
  jobs::AlignEvalOptions ao;
  ao.max_pairs = 100;
  const pipeline::AlignEvalResult ae =
      jobs::evaluate_aligner(models::best_checkpoint(align_dir), data_dir, ao, device);
  write_json_atomic(align_dir / "eval.json", pipeline::to_json(ae));
  std::cout << "eval align (held-out flights, corner error vs the generator's homography):\n"
            << pipeline::format_table(ae);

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
  if (config.mine.alignment == "flownet") mi.aligner = models::best_checkpoint(align_dir);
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
  std::cout << "eval detect (the held-out flights, full frames), SC off:\n"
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
  if (config.track.alignment == "flownet") ti.aligner = models::best_checkpoint(align_dir);
  const jobs::ChainModels models = jobs::load_bundle_chain(bundle_dir, config.track, device);
  const jobs::TrackRun t =
      jobs::evaluate_chain(config.track, ti, eval_dir, overwrite, device, &models);
  std::cout << "eval (the chain from the bundle, TorchScript, alignment " << config.track.alignment
            << ", on " << t.flights << " held-out flights, " << t.frames << " frames, "
            << fmt::format("{:.1f}", t.frames_per_s) << " frames/s):\n"
            << eval::format_track_table(jobs::report_columns(t))
            << "report: " << (eval_dir / eval::kReportFile).string() << "\n";
  std::cout << "demo outputs: " << out.string()
            << " (data/, stats.json, preview.png, align/, detect/ with eval.json and loss.png, "
               "mined.bank, mine.json, classify/, bundle/, eval/ with metrics.json, report.md, "
               "plots and annotated/ frames and video, log.txt)\n";
  std::cout << verdict(t, quick) << "\n";
}

}  // namespace airtrack::jobs
