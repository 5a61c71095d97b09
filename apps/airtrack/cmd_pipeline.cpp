// `airtrack mine|export|track|eval`: the stages after training.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>

#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/aot.hpp"
#include "data/split.hpp"
#include "eval/track_report.hpp"
#include "export/bundle_runtime.hpp"
#include "pipeline/align_eval.hpp"
#include "pipeline/aligner.hpp"
#include "train/align_job.hpp"
#include "train/detect_job.hpp"
#include "train/mine_job.hpp"
#include "train/track_job.hpp"

namespace airtrack::cli {
namespace {

struct EvalAlignArgs {
  std::string checkpoint, data, json, split = "val";
  int max_pairs = 200;
  double confidence_threshold = -1;
  int passes = pipeline::AlignerParams{}.passes;
  std::string precision = "fp32";
};

/// `airtrack eval align`: corner error vs the sidecar homography for FlowNet, LK and identity.
void add_eval_align(CLI::App& eval) {
  auto args = std::make_shared<EvalAlignArgs>();
  CLI::App* cmd = eval.add_subcommand(
      "align", "alignment benchmark: corner error (px) vs the generator's true homography");
  cmd->add_option("--checkpoint", args->checkpoint, "a `train align` checkpoint")->required();
  cmd->add_option("--data", args->data, "AOT-layout dataset root with Sidecar/")->required();
  cmd->add_option("--json", args->json, "also write the results as JSON to this file");
  cmd->add_option("--split", args->split,
                  "val: the flights the align run held out (its val_fraction and seed); all: "
                  "every flight")
      ->check(CLI::IsMember({"val", "all"}))
      ->capture_default_str();
  cmd->add_option("--max-pairs", args->max_pairs, "pairs to evaluate, spread evenly (0 = all)")
      ->capture_default_str();
  cmd->add_option("--confidence-threshold", args->confidence_threshold,
                  "cell confidence threshold (default: the checkpoint config's)");
  cmd->add_option("--passes", args->passes,
                  "FlowNet passes (each later one on I_{t-1} warped by the estimate so far)")
      ->check(CLI::Range(1, 8))
      ->capture_default_str();
  cmd->add_option("--precision", args->precision,
                  "FlowNet's precision: fp32, bf16, fp16 (CUDA) or auto (bf16 where the CPU has "
                  "it; channels-last with bf16)")
      ->check(CLI::IsMember({"auto", "fp32", "bf16", "fp16"}))
      ->capture_default_str();
  on_run(*cmd, [args]() {
    const c10::Device device = parse_device(runtime_options().device);
    train::AlignConfig config;
    models::FlowNet net = train::load_flownet(args->checkpoint, device, &config);
    pipeline::AlignerParams params;
    params.confidence_threshold =
        args->confidence_threshold >= 0 ? args->confidence_threshold : config.confidence_threshold;
    params.lk = config.sample.lk;
    params.passes = args->passes;
    models::InferenceConfig ic;
    ic.precision = args->precision;
    ic.channels_last = args->precision != "fp32";
    const pipeline::Aligner aligner(params, net,
                                    models::Inference::resolve(ic, device));
    data::Dataset dataset = data::read_aot(args->data, config.reader);
    if (args->split == "val")
      dataset = data::subset(
          dataset,
          data::split_flights(dataset, {config.data.val_fraction, std::uint64_t(config.seed)}).val);
    if (dataset.flights.empty())
      input_error(args->data + ": --split " + args->split + ": no flights to evaluate");
    spdlog::info("eval align: {} flights ({} split), {} frames", dataset.flights.size(),
                 args->split, dataset.num_frames());
    const pipeline::AlignEvalResult r =
        pipeline::evaluate_alignment(dataset, aligner, args->max_pairs);
    std::cout << pipeline::format_table(r);
    if (r.pairs_without_truth)
      std::cout << r.pairs_without_truth << " pairs skipped (no sidecar truth)\n";
    if (!args->json.empty()) write_json_atomic(args->json, pipeline::to_json(r));
    return 0;
  });
}

struct EvalDetectArgs {
  std::string checkpoint, data, json;
  train::DetectEvalOptions options;
};

/// `airtrack eval detect`: P, R, FPPI and recall by range of one detector on full frames.
void add_eval_detect(CLI::App& eval) {
  auto args = std::make_shared<EvalDetectArgs>();
  CLI::App* cmd = eval.add_subcommand(
      "detect", "detector benchmark: P, R, FPPI and recall by range on held-out full frames");
  cmd->add_option("--checkpoint", args->checkpoint, "a `train detect` checkpoint")->required();
  cmd->add_option("--data", args->data, "AOT-layout dataset root")->required();
  cmd->add_option("--json", args->json, "also write the metrics as JSON to this file");
  cmd->add_option("--split", args->options.split,
                  "val: the flights the run held out; all: every flight")
      ->check(CLI::IsMember({"val", "all"}))
      ->capture_default_str();
  cmd->add_option("--max-frames", args->options.max_frames,
                  "frames to evaluate, spread evenly (0 = all)")
      ->capture_default_str();
  cmd->add_option("--threshold", args->options.score_threshold,
                  "score threshold (default: the checkpoint config's validation threshold)");
  cmd->add_option("--classifier", args->options.classifier,
                  "`train classify` checkpoint: also report SC on (paper Table II)");
  cmd->add_option("--classifier-threshold", args->options.classifier_threshold,
                  "classifier probability to keep a detection (default: the run's operating "
                  "threshold)");
  on_run(*cmd, [args]() {
    const train::DetectEvalResult r = train::evaluate_detector(
        args->checkpoint, args->data, args->options, parse_device(runtime_options().device));
    std::cout << (r.has_sc ? "SC off:\n" : "") << eval::format_metrics(r.metrics);
    if (r.has_sc)
      std::cout << "SC on (classifier threshold " << r.classifier_threshold << ", "
                << r.classifier_ms_per_frame << " ms per frame):\n"
                << eval::format_metrics(r.sc_on);
    std::cout << r.flights << " flights, " << r.ms_per_frame << " ms per frame (forward + decode)\n"
              << train::format_sweep(r.sweep, r.sc_on_sweep);
    if (!args->json.empty()) write_json_atomic(args->json, train::to_json(r));
    return 0;
  });
}

struct MineArgs {
  ConfigArgs config;
  std::string detector, secondary, aligner, data, out, json;
};

/// `airtrack mine`: the cascade over a dataset at a low threshold; TPs and FPs into a bank.
void add_mine(CLI::App& app) {
  auto args = std::make_shared<MineArgs>();
  CLI::App* cmd = app.add_subcommand(
      "mine", "mine detector outputs (true and false positives) into a bank; reruns add to it");
  args->config.add_to(*cmd, "configs/mine/default.json");
  cmd->add_option("--detector", args->detector, "`train detect` checkpoint (primary)")->required();
  cmd->add_option("--secondary", args->secondary,
                  "secondary detector checkpoint: run the cascade (paper III-B)");
  cmd->add_option("--aligner", args->aligner,
                  "`train align` checkpoint (default: the detector run's alignment)");
  cmd->add_option("--data", args->data, "AOT-layout dataset root")->required();
  cmd->add_option("--out", args->out, "bank file, created or added to")->required();
  cmd->add_option("--json", args->json, "also write the summary as JSON to this file");
  on_run(*cmd, [args]() {
    const auto config = args->config.load<train::MineConfig>();
    train::MineInputs in;
    in.detector = args->detector;
    if (!args->secondary.empty()) in.secondary = args->secondary;
    if (!args->aligner.empty()) in.aligner = args->aligner;
    in.data = args->data;
    in.bank = args->out;
    const train::MineSummary s = train::mine(config, in, parse_device(runtime_options().device));
    std::cout << train::format_summary(s);
    if (!args->json.empty()) write_json_atomic(args->json, train::to_json(s));
    return 0;
  });
}

struct ChainArgs {
  ConfigArgs config;
  std::string models, detector, secondary, classifier, aligner, data, flight, out, json;
  std::string split = "all";
  std::string backend;  ///< "" = the natural one: torchscript for a bundle, libtorch otherwise
  bool overwrite = false;

  /// The options that name the models and the data of a chain run.
  void add_to(CLI::App& cmd) {
    config.add_to(cmd, "configs/track/default.json");
    cmd.add_option("--models", models,
                   "a bundle (`airtrack export --run`) or a run folder with detect/ [secondary/] "
                   "[classify/] (the demo's layout); replaces --detector/--secondary/--classifier");
    cmd.add_option("--backend", backend,
                   "libtorch (C++ modules from checkpoints) or torchscript (a bundle's files); "
                   "default: torchscript for a bundle, libtorch otherwise")
        ->check(CLI::IsMember({"libtorch", "torchscript"}));
    cmd.add_option("--detector", detector, "`train detect` checkpoint (primary)");
    cmd.add_option("--secondary", secondary,
                   "secondary detector checkpoint: run the cascade (paper III-B)");
    cmd.add_option("--classifier", classifier,
                   "`train classify` checkpoint: the SC-on branch (paper III-D)");
    cmd.add_option("--aligner", aligner,
                   "`train align` checkpoint (default: the detector run's alignment)");
    // Not ->required(): on `eval` that would also bind its subcommands (checked in require()).
    cmd.add_option("--data", data, "AOT-layout dataset root (required)");
    cmd.add_option("--flight", flight, "only this flight id (default: every flight)");
    cmd.add_option("--split", split, "all, or the detector run's train or val flights")
        ->check(CLI::IsMember({"all", "train", "val"}))
        ->capture_default_str();
    cmd.add_option("--out", out, "output folder, empty or new (required)");
    cmd.add_option("--json", json, "also write the run summary as JSON to this file");
    cmd.add_flag("--overwrite", overwrite, "write into a non-empty output folder");
  }

  /// Usage errors for a missing --data or --out.
  void require() const {
    if (data.empty()) usage_error("--data is required");
    if (out.empty()) usage_error("--out is required");
  }

  bool bundle() const { return !models.empty() && exporter::is_bundle(models); }

  /// The bundle's networks for the torchscript backend; nothing for libtorch (the checkpoints
  /// of inputs() are loaded by the job).
  std::optional<train::ChainModels> preloaded(const train::TrackConfig& config) const {
    if (bundle() && backend == "libtorch")
      usage_error("--backend libtorch needs checkpoints: give the run folder, not the bundle " +
                  models);
    if (!bundle() && backend == "torchscript")
      usage_error(
          "--backend torchscript runs a bundle (`airtrack export --run`): give --models "
          "BUNDLE");
    if (!bundle()) return std::nullopt;
    return exporter::load_bundle_chain(models, config, parse_device(runtime_options().device));
  }

  train::TrackInputs inputs() const {
    require();
    train::TrackInputs in;
    if (!models.empty()) {
      if (!detector.empty() || !secondary.empty() || !classifier.empty())
        usage_error(
            "--models replaces --detector, --secondary and --classifier; give one or the other");
      if (bundle()) {
        in.detector = models;  // describes the run; the networks come from preloaded()
      } else {
        in = train::inputs_from_run(models);
      }
    } else {
      if (detector.empty()) usage_error("--detector or --models is required");
      in.detector = detector;
      if (!secondary.empty()) in.secondary = secondary;
      if (!classifier.empty()) in.classifier = classifier;
    }
    if (!aligner.empty()) in.aligner = aligner;
    in.data = data;
    in.split = split;
    if (!flight.empty()) in.flight = flight;
    return in;
  }
};

/// The run summary: speed with the per-stage breakdown, memory, and the Table II layout.
void print_run(const train::TrackRun& r) {
  const double k = r.frames > 0 ? 1e3 / double(r.frames) : 0;
  const pipeline::StageTimes& t = r.times;
  std::printf(
      "%lld flights, %lld frames in %.1f s (%.2f frames/s); ms/frame: decode %.1f, align %.1f, "
      "detect %.1f, classifier %.1f, tracking %.2f; peak RSS %.0f MiB\n",
      (long long)r.flights, (long long)r.frames, r.seconds, r.frames_per_s, t.decode * k,
      t.align * k, t.detect * k, t.classifier * k, t.tracking * k, r.peak_rss_mb);
  std::cout << eval::format_track_table(train::report_columns(r));
}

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
    const auto config = args->config.load<train::TrackConfig>();
    const train::TrackInputs in = args->inputs();
    const auto models = args->preloaded(config);
    const train::TrackRun r =
        train::track(config, in, args->out, args->overwrite, parse_device(runtime_options().device),
                     models ? &*models : nullptr);
    print_run(r);
    if (!args->json.empty()) write_json_atomic(args->json, train::to_json(r));
    return 0;
  });
}

struct EvalArgs {
  ChainArgs chain;
  std::string results;
};

/// Bare `airtrack eval`: the chain scored with SC off and SC on, or a results file scored.
void setup_eval(CLI::App& cmd) {
  auto args = std::make_shared<EvalArgs>();
  cmd.footer(
      "Writes into --out: metrics.json ({sc_off, sc_on}, each P, R, EDR, FPPI, IDSPI, ARE and "
      "the AOT edr_300, hfar, afdr, fppi), report.md (Table II layout, horizon split, per-range "
      "P(track) and range error), p_track_vs_range.png, range_error_vs_range.png, and the "
      "chain's results.json, results_sc_off.json, tracks.json. With --results: that file "
      "scored (metrics.json holds its metrics).");
  args->chain.add_to(cmd);
  cmd.add_option("--results", args->results,
                 "score this AOT results file instead of running the chain");
  on_run(cmd, [args]() {
    const auto config = args->chain.config.load<train::TrackConfig>();
    if (!args->results.empty()) {
      args->chain.require();
      train::validate(config);
      const eval::TrackMetrics m = train::evaluate_results(
          args->results, args->chain.data, config.metrics, args->chain.out, args->chain.overwrite);
      std::cout << eval::format_track_table({{"results", m}});
      if (!args->chain.json.empty()) write_json_atomic(args->chain.json, eval::to_json(m));
    } else {
      const train::TrackInputs in = args->chain.inputs();
      const auto models = args->chain.preloaded(config);
      const train::TrackRun r = train::evaluate_chain(
          config, in, args->chain.out, args->chain.overwrite,
          parse_device(runtime_options().device), models ? &*models : nullptr);
      print_run(r);
      if (!args->chain.json.empty()) write_json_atomic(args->chain.json, train::to_json(r));
    }
    std::cout << "report: " << (std::filesystem::path(args->chain.out) / eval::kReportFile).string()
              << "\n";
    return 0;
  });
}

struct EvalResultsArgs {
  ConfigArgs config;
  std::string results, data, json;
};

/// `airtrack eval results`: an AOT results file scored against a dataset.
void add_eval_results(CLI::App& eval) {
  auto args = std::make_shared<EvalResultsArgs>();
  CLI::App* cmd = eval.add_subcommand(
      "results", "score an AOT results file: the paper's (P, R, EDR, FPPI, IDSPI) and AOT metrics");
  args->config.add_to(*cmd, "configs/track/default.json (its `metrics` section)");
  cmd->add_option("--results", args->results, "results file (`airtrack track`'s results.json)")
      ->required();
  cmd->add_option("--data", args->data, "AOT-layout dataset root with the ground truth")
      ->required();
  cmd->add_option("--json", args->json, "also write the metrics as JSON to this file");
  on_run(*cmd, [args]() {
    const auto config = args->config.load<train::TrackConfig>();
    train::validate(config);
    const eval::TrackMetrics m = train::score_results(args->results, args->data, config.metrics);
    std::cout << eval::format_track_table({{"results", m}});
    if (!args->json.empty()) write_json_atomic(args->json, eval::to_json(m));
    return 0;
  });
}

}  // namespace

void add_pipeline_commands(CLI::App& app) {
  add_mine(app);
  add_track(app);
  CLI::App* eval = app.add_subcommand(
      "eval",
      "score the chain (SC off / SC on) or a results file: the paper's and the AOT metrics, a "
      "report and plots; subcommands evaluate one stage");
  setup_eval(*eval);
  add_eval_align(*eval);
  add_eval_detect(*eval);
  add_eval_results(*eval);
}

}  // namespace airtrack::cli
