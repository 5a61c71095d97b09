// `airtrack train align|detect|classify`.
#include <cstdio>
#include <iostream>

#include <spdlog/spdlog.h>

#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"
#include "core/runtime.hpp"
#include "recipe/align.hpp"
#include "recipe/classify.hpp"
#include "recipe/detect.hpp"
#include "train/align_job.hpp"
#include "train/classify_job.hpp"
#include "train/detect_job.hpp"

namespace airtrack::cli {
namespace {

/// Training gives freed pages back after they idle this long (core/runtime.hpp: kept for ever,
/// a resumed detector run grew 7 MB a step).
constexpr int kTrainingMallocDecayMs = 5000;

/// The config of `cmd`, its seed replaced by a global --seed (logged).
template <class Config>
Config load_config(const ConfigArgs& args) {
  auto config = args.load<Config>();
  const RuntimeOptions& rt = runtime_options();
  if (rt.seed_given) {
    spdlog::info("--seed {} replaces the config's seed {}", rt.seed, config.seed);
    config.seed = std::int64_t(rt.seed & INT64_MAX);
  }
  return config;
}

struct TrainArgs {
  ConfigArgs config;
  std::string data, bank, out;
  bool resume = false;
  std::string init;

  std::optional<std::filesystem::path> init_path() const {
    return init.empty() ? std::nullopt : std::optional<std::filesystem::path>(init);
  }
};

/// The arguments of every trainer: `--data` (an AOT dataset), or with `bank` `--bank` (a
/// detection bank, for classify).
CLI::App* add_train_args(CLI::App& train, const std::string& name, const std::string& about,
                         const std::string& presets, TrainArgs& args, bool bank = false) {
  CLI::App* cmd = train.add_subcommand(name, about);
  args.config.add_to(*cmd, presets);
  if (bank)
    cmd->add_option("--bank", args.bank,
                    "detection bank of mined true and false positives (airtrack mine)")
        ->required();
  else
    cmd->add_option("--data", args.data, "AOT-layout dataset root")->required();
  cmd->add_option("--out", args.out, "run folder for checkpoints, logs and plots")->required();
  cmd->add_flag("--resume", args.resume, "continue from the last checkpoint in --out");
  cmd->add_option("--init", args.init,
                  "start a new run from this checkpoint's weights (fine-tuning, retraining)")
      ->excludes("--resume");
  return cmd;
}

void add_align_trainer(CLI::App& train) {
  auto args = std::make_shared<TrainArgs>();
  CLI::App* cmd =
      add_train_args(train, "align", "train the ResNet-34 frame-alignment network (paper III-A)",
                     "configs/align/{smoke,default,paper}.json", *args);
  on_run(*cmd, [args]() {
    return_idle_malloc_pages(kTrainingMallocDecayMs);
    const auto config = load_config<recipe::AlignConfig>(args->config);
    const auto s = train::train_align(config, args->data, args->out, args->resume,
                                      parse_device(runtime_options().device), args->init_path());
    std::cout << format_summary(s) << " -> " << args->out << "\n";
    return 0;
  });
}

void add_detect_trainer(CLI::App& train) {
  auto args = std::make_shared<TrainArgs>();
  CLI::App* cmd = add_train_args(
      train, "detect", "train a primary or secondary HRNet detector (paper III-B, IV)",
      "configs/detect/{smoke,default,paper_primary,paper_secondary}.json", *args);
  cmd->add_option("--bank", args->bank,
                  "a bank of `airtrack mine`: its false positives join the hard negatives");
  auto loader_steps = std::make_shared<std::int64_t>(0);
  cmd->add_option("--loader-only", *loader_steps,
                  "time the training loader alone for this many batches (decode, alignment, "
                  "crops, targets; no network, nothing written) and print its samples/s")
      ->check(CLI::PositiveNumber)
      ->excludes("--resume");
  cmd->get_option("--out")->required(false);
  on_run(*cmd, [args, loader_steps]() {
    return_idle_malloc_pages(kTrainingMallocDecayMs);
    const auto config = load_config<recipe::DetectConfig>(args->config);
    if (*loader_steps > 0) {
      const train::LoaderProbe p = train::probe_detect_loader(
          config, args->data, *loader_steps, false, parse_device(runtime_options().device));
      std::printf(
          "train detect --loader-only: %lld batches of %d in %.2f s: %.2f samples/s "
          "(%d loader threads, %d batches ahead)\n",
          static_cast<long long>(p.steps), config.batch_size, p.seconds, p.samples_per_s,
          config.data.loader_threads, config.data.prefetch_batches);
      return 0;
    }
    if (args->out.empty()) usage_error("--out is required");
    const auto s = train::train_detect(
        config, args->data, args->out, args->resume, args->init_path(),
        parse_device(runtime_options().device),
        args->bank.empty() ? std::nullopt : std::optional<std::filesystem::path>(args->bank));
    std::cout << format_summary(s) << " -> " << args->out << "\n";
    return 0;
  });
}

void add_classify_trainer(CLI::App& train) {
  auto args = std::make_shared<TrainArgs>();
  CLI::App* cmd = add_train_args(
      train, "classify", "train the ResNet-18 secondary classifier on a mined bank (paper III-D)",
      "configs/classify/{smoke,default,paper}.json", *args, /*bank=*/true);
  on_run(*cmd, [args]() {
    return_idle_malloc_pages(kTrainingMallocDecayMs);
    const auto config = load_config<recipe::ClassifyConfig>(args->config);
    const auto s = train::train_classify(config, args->bank, args->out, args->resume,
                                         args->init_path(), parse_device(runtime_options().device));
    std::cout << format_summary(s) << " -> " << args->out << "\n";
    return 0;
  });
}

}  // namespace

void add_train_commands(CLI::App& app) {
  CLI::App* train = app.add_subcommand("train", "train one of the three networks");
  train->require_subcommand(1);
  add_align_trainer(*train);
  add_detect_trainer(*train);
  add_classify_trainer(*train);
}

}  // namespace airtrack::cli
