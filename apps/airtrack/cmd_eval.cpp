// `airtrack eval` and its subcommands `align`, `detect`, `classify`, `results`, `retrack`,
// `thresholds`.
#include <filesystem>
#include <iostream>
#include <optional>

#include "apps/airtrack/chain_args.hpp"
#include "apps/airtrack/cli.hpp"
#include "core/fs.hpp"
#include "eval/track_report.hpp"
#include "jobs/chain.hpp"
#include "jobs/eval_align.hpp"
#include "jobs/eval_chain.hpp"
#include "jobs/eval_classify.hpp"
#include "jobs/eval_detect.hpp"
#include "jobs/retrack.hpp"
#include "pipeline/align_eval.hpp"

namespace airtrack::cli {
namespace {

struct EvalAlignArgs {
  std::string checkpoint, data, json;
  jobs::AlignEvalOptions options;
};

/// `airtrack eval align`: corner error vs the sidecar homography for FlowNet, LK and identity.
void add_eval_align(CLI::App& eval) {
  auto args = std::make_shared<EvalAlignArgs>();
  CLI::App* cmd = eval.add_subcommand(
      "align", "alignment benchmark: corner error (px) vs the generator's true homography");
  cmd->add_option("--checkpoint", args->checkpoint, "a `train align` checkpoint")->required();
  cmd->add_option("--data", args->data, "AOT-layout dataset root with Sidecar/")->required();
  cmd->add_option("--json", args->json, "also write the results as JSON to this file");
  cmd->add_option("--split", args->options.split,
                  "val: the flights the align run held out (its val_fraction and seed); all: "
                  "every flight")
      ->check(CLI::IsMember({"val", "all"}))
      ->capture_default_str();
  cmd->add_option("--max-pairs", args->options.max_pairs,
                  "pairs to evaluate, spread evenly (0 = all)")
      ->capture_default_str();
  cmd->add_option("--confidence-threshold", args->options.confidence_threshold,
                  "cell confidence threshold (default: the checkpoint config's)");
  cmd->add_option("--passes", args->options.passes,
                  "FlowNet passes (each later one on I_{t-1} warped by the estimate so far)")
      ->check(CLI::Range(1, 8))
      ->capture_default_str();
  cmd->add_option("--refine", args->options.refine,
                  "what a later pass compares: image (the warped I_{t-1}'s features) or features "
                  "(I_{t-1}'s features warped; with --first-pass-scale 1)")
      ->check(CLI::IsMember({"image", "features"}))
      ->capture_default_str();
  cmd->add_option("--first-pass-scale", args->options.first_pass_scale,
                  "the first pass on the crops resized by this factor (coarse to fine; 1 = full "
                  "size)")
      ->check(CLI::Range(0.125, 1.0))
      ->capture_default_str();
  cmd->add_option("--precision", args->options.precision,
                  "FlowNet's precision: fp32, bf16, fp16 (CUDA) or auto (bf16 where the CPU has "
                  "it; channels-last with bf16)")
      ->check(CLI::IsMember({"auto", "fp32", "bf16", "fp16"}))
      ->capture_default_str();
  on_run(*cmd, [args]() {
    const pipeline::AlignEvalResult r = jobs::evaluate_aligner(
        args->checkpoint, args->data, args->options, parse_device(runtime_options().device));
    std::cout << pipeline::format_table(r);
    if (r.pairs_without_truth)
      std::cout << r.pairs_without_truth << " pairs skipped (no sidecar truth)\n";
    if (!args->json.empty()) write_json_atomic(args->json, pipeline::to_json(r));
    return 0;
  });
}

struct EvalDetectArgs {
  std::string checkpoint, data, json;
  jobs::DetectEvalOptions options;
};

/// `airtrack eval detect`: P, R, FPPI and recall by range of one detector (or the cascade) on
/// full frames.
void add_eval_detect(CLI::App& eval) {
  auto args = std::make_shared<EvalDetectArgs>();
  CLI::App* cmd = eval.add_subcommand(
      "detect",
      "detector (or cascade) benchmark: P, R, FPPI and recall by range on held-out full frames");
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
  cmd->add_option("--alignment", args->options.alignment,
                  "onboard: the detector run's FlowNet, else LK; detector: as it was trained "
                  "(maybe the generator's truth); or truth, lk, flownet, none")
      ->check(CLI::IsMember({"onboard", "detector", "truth", "lk", "flownet", "none"}))
      ->capture_default_str();
  cmd->add_option("--aligner", args->options.aligner, "`train align` checkpoint: FlowNet");
  CLI::Option* secondary =
      cmd->add_option("--secondary", args->options.secondary,
                      "`train detect` checkpoint: score the cascade (crops around the primary's "
                      "peaks, scored by this secondary detector) instead of the primary alone");
  cmd->add_option("--cascade-crop", args->options.cascade.crop_size,
                  "with --secondary: the crops' side, px")
      ->needs(secondary)
      ->check(CLI::Range(8, 16384))
      ->capture_default_str();
  cmd->add_option("--cascade-top-k", args->options.cascade.top_k,
                  "with --secondary: the primary peaks that get a crop")
      ->needs(secondary)
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  on_run(*cmd, [args]() {
    const jobs::DetectEvalResult r = jobs::evaluate_detector(
        args->checkpoint, args->data, args->options, parse_device(runtime_options().device));
    std::cout << (r.has_sc ? "SC off:\n" : "") << eval::format_metrics(r.metrics);
    if (r.has_sc)
      std::cout << "SC on (classifier threshold " << r.classifier_threshold << ", "
                << r.classifier_ms_per_frame << " ms per frame):\n"
                << eval::format_metrics(r.sc_on);
    if (!r.secondary.empty())
      std::cout << "cascade: " << r.cascade.top_k << " crops of " << r.cascade.crop_size
                << " px scored by " << r.secondary << "\n";
    std::cout << r.flights << " flights, alignment " << r.alignment << ", " << r.ms_per_frame
              << " ms per frame (forward + decode)\n"
              << jobs::format_sweep(r.sweep, r.sc_on_sweep);
    if (!args->json.empty()) write_json_atomic(args->json, to_json(r));
    return 0;
  });
}

struct EvalClassifyArgs {
  std::string checkpoint, bank, json, split = "val";
};

/// `airtrack eval classify`: the secondary classifier on the entries of a detection bank.
void add_eval_classify(CLI::App& eval) {
  auto args = std::make_shared<EvalClassifyArgs>();
  CLI::App* cmd = eval.add_subcommand(
      "classify", "secondary classifier benchmark: P and R on a bank's true and false positives");
  cmd->add_option("--checkpoint", args->checkpoint, "a `train classify` checkpoint")->required();
  cmd->add_option("--bank", args->bank, "detection bank of `airtrack mine`")->required();
  cmd->add_option("--json", args->json, "also write the metrics as JSON to this file");
  cmd->add_option("--split", args->split,
                  "val: the flights the run held out; all: every entry of the bank")
      ->check(CLI::IsMember({"val", "all"}))
      ->capture_default_str();
  on_run(*cmd, [args]() {
    const train::ClassifyEvalResult r = jobs::evaluate_classifier(
        args->checkpoint, args->bank, args->split, parse_device(runtime_options().device));
    std::cout << jobs::format_result(r);
    if (!args->json.empty()) write_json_atomic(args->json, to_json(r));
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
    const jobs::TrackConfig config = args->chain.load_config();
    if (!args->results.empty()) {
      args->chain.require();
      validate(config);
      const eval::TrackMetrics m = jobs::evaluate_results(
          args->results, args->chain.data, config.metrics, args->chain.out, args->chain.overwrite);
      std::cout << eval::format_track_table({{"results", m}});
      if (!args->chain.json.empty()) write_json_atomic(args->chain.json, eval::to_json(m));
    } else {
      const c10::Device device = parse_device(runtime_options().device);
      const jobs::ResolvedChain chain = args->chain.resolve(config, device);
      const jobs::TrackRun r =
          jobs::evaluate_chain(config, chain.inputs, args->chain.out, args->chain.overwrite, device,
                               chain.models ? &*chain.models : nullptr);
      std::cout << jobs::format_run(r);
      if (!args->chain.json.empty()) write_json_atomic(args->chain.json, to_json(r));
    }
    std::cout << "report: " << (std::filesystem::path(args->chain.out) / eval::kReportFile).string()
              << "\n";
    return 0;
  });
}

/// `airtrack eval thresholds`: the chain on the detector run's val flights, its score
/// thresholds chosen by the config's rule.
void add_eval_thresholds(CLI::App& eval) {
  auto args = std::make_shared<ChainArgs>();
  auto replay = std::make_shared<std::string>();
  args->split = "val";
  CLI::App* cmd = eval.add_subcommand(
      "thresholds",
      "choose the chain's score thresholds (SC off, SC on) by a rule on the detector run's val "
      "flights, never a test set");
  cmd->footer(
      "Runs the chain as `airtrack eval` does on --split (default val: the flights the detector "
      "run held out) into --out, scores its results at every threshold from decode.threshold "
      "to thresholds.max_threshold by thresholds.step and applies thresholds.rule (min_precision: "
      "the highest recall with P >= thresholds.min_precision, else the highest F1; max_f1). "
      "With thresholds.size_edges_px it also chooses one threshold per size band (the box's "
      "longer side), each by the rule on that band's detections. Writes thresholds.json and "
      "threshold_sweep.png; `airtrack eval --thresholds OUT/thresholds.json` (and `track`) then "
      "score at the chosen thresholds. --inputs replays an earlier run's tracker inputs instead "
      "of running the networks (another rule or size bands in seconds).");
  args->add_to(*cmd, false);
  cmd->add_option("--inputs", *replay,
                  "tracker_inputs.json of an earlier `eval thresholds` (or `eval`) run on the same "
                  "--data: replay it instead of running the networks");
  on_run(*cmd, [args, replay]() {
    const jobs::TrackConfig config = args->load_config();
    auto choose = [&]() {
      if (replay->empty()) {
        const c10::Device device = parse_device(runtime_options().device);
        const jobs::ResolvedChain chain = args->resolve(config, device);
        return jobs::tune_thresholds(config, chain.inputs, args->out, args->overwrite, device,
                                     chain.models ? &*chain.models : nullptr);
      }
      const jobs::ChainSource& s = args->source;
      if (!(s.models + s.detector + s.secondary + s.classifier + s.aligner).empty())
        usage_error(
            "--inputs replays a run: --models, --detector, --secondary, --classifier "
            "and --aligner do not apply");
      if (!args->flight.empty() || args->split != "val")
        usage_error("--inputs replays a run on its own flights: --split and --flight do not apply");
      args->require();
      return jobs::retune_thresholds(config, *replay, args->data, args->out, args->overwrite);
    };
    const jobs::ThresholdTuning t = choose();
    std::cout << jobs::format_tuning(t) << "thresholds: "
              << (std::filesystem::path(args->out) / jobs::kThresholdsFile).string() << "\n";
    if (!args->json.empty()) write_json_atomic(args->json, to_json(t));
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
    const auto config = args->config.load<jobs::TrackConfig>();
    validate(config);
    const eval::TrackMetrics m = jobs::score_results(args->results, args->data, config.metrics);
    std::cout << eval::format_track_table({{"results", m}});
    if (!args->json.empty()) write_json_atomic(args->json, eval::to_json(m));
    return 0;
  });
}

struct EvalRetrackArgs {
  ConfigArgs config;
  std::string inputs, data, out, thresholds, classifier, json;
  bool overwrite = false;
};

/// `airtrack eval retrack`: the tracking branches replayed from an eval's tracker inputs.
void add_eval_retrack(CLI::App& eval) {
  auto args = std::make_shared<EvalRetrackArgs>();
  CLI::App* cmd = eval.add_subcommand(
      "retrack",
      "replay the chain's trackers and intruder states from an eval's tracker_inputs.json with "
      "other tracker / intruder settings (seconds, no network): for tuning them on val; "
      "--classifier: with another classifier (minutes: no detector)");
  cmd->footer(
      "Detection and the classifier do not depend on the tracker, so the replay gives what "
      "`airtrack eval` would give with the same --config / --set. Writes into --out: "
      "results.json, results_sc_off.json, metrics.json, report.md and its plots, "
      "config.resolved.json (with --classifier also tracker_inputs.json).");
  args->config.add_to(*cmd, "configs/track/default.json");
  cmd->add_option("--inputs", args->inputs,
                  "tracker_inputs.json of an `airtrack eval` / `track` / `eval thresholds` run")
      ->required();
  cmd->add_option("--data", args->data, "the AOT-layout dataset that run read")->required();
  cmd->add_option("--out", args->out, "output folder (new or empty)")->required();
  cmd->add_flag("--overwrite", args->overwrite, "replace the outputs of an earlier run in --out");
  cmd->add_option("--thresholds", args->thresholds,
                  "a thresholds.json of `airtrack eval thresholds` (its SC-off and SC-on score "
                  "thresholds, per size band or not, replace metrics.score_threshold, "
                  "metrics.size_thresholds and sc_on_*)");
  cmd->add_option("--classifier", args->classifier,
                  "a `train classify` checkpoint run again on the stored detections (their frames "
                  "read from --data, the stored warps): SC on with another classifier, at "
                  "classifier_threshold (-1: its run's); writes the new tracker_inputs.json "
                  "into --out");
  cmd->add_option("--json", args->json, "also write the metrics as JSON to this file");
  on_run(*cmd, [args]() {
    jobs::TrackConfig config = args->config.load<jobs::TrackConfig>();
    if (!args->thresholds.empty()) jobs::apply_thresholds(args->thresholds, config);
    std::optional<std::filesystem::path> classifier;
    if (!args->classifier.empty()) classifier = args->classifier;
    const jobs::RetrackRun r =
        jobs::retrack(config, args->inputs, args->data, args->out, args->overwrite, classifier,
                      parse_device(runtime_options().device));
    std::vector<eval::ReportColumn> columns = {{"SC off", r.sc_off}};
    if (r.has_sc) columns.push_back({"SC on", r.sc_on});
    std::cout << eval::format_track_table(columns);
    if (!args->json.empty())
      write_json_atomic(args->json, {{"flights", r.flights},
                                     {"frames", r.frames},
                                     {"sc_off", eval::to_json(r.sc_off)},
                                     {"sc_on", r.has_sc ? eval::to_json(r.sc_on) : Json()}});
    return 0;
  });
}

}  // namespace

void add_eval_commands(CLI::App& app) {
  CLI::App* eval = app.add_subcommand(
      "eval",
      "score the chain (SC off / SC on) or a results file: the paper's and the AOT metrics, a "
      "report and plots; subcommands evaluate one stage");
  setup_eval(*eval);
  add_eval_align(*eval);
  add_eval_detect(*eval);
  add_eval_classify(*eval);
  add_eval_results(*eval);
  add_eval_retrack(*eval);
  add_eval_thresholds(*eval);
}

}  // namespace airtrack::cli
