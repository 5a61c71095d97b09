#include "train/trainer.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <spdlog/spdlog.h>
#include <torch/nn/utils/clip_grad.h>
#include <torch/optim/adam.h>
#include <torch/optim/sgd.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>
#include <torch/utils.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/plot.hpp"
#include "core/precision.hpp"
#include "core/progress.hpp"
#include "models/inference.hpp"

namespace airtrack::train {

using models::best_checkpoint;
using models::CheckpointInfo;
using models::last_checkpoint;
using models::load_checkpoint_file;
using models::read_checkpoint_info;
using models::save_checkpoint_file;

namespace {

constexpr const char* kMetricsFile = "metrics.jsonl";

}  // namespace

double scheduled_lr(const recipe::OptimizerConfig& o, const recipe::ScheduleConfig& s,
                    std::int64_t step, std::int64_t total_steps) {
  if (step < s.warmup_steps) return o.lr * double(step + 1) / double(s.warmup_steps);
  std::int64_t t = step - s.warmup_steps;
  double cycle = double(
      s.cycle_steps > 0 ? s.cycle_steps : std::max<std::int64_t>(1, total_steps - s.warmup_steps));
  // Find the cycle that holds t (SGDR: T_i = T_0 * mult^i).
  double pos = double(t);
  while (pos >= cycle) {
    pos -= cycle;
    cycle *= s.cycle_mult;
  }
  const double lo = o.lr * s.min_lr_factor;
  return lo + 0.5 * (o.lr - lo) * (1.0 + std::cos(M_PI * pos / cycle));
}

// ---- Loss scaling --------------------------------------------------------------------------

bool LossScaler::unscale(const std::vector<torch::Tensor>& params) {
  torch::NoGradGuard no_grad;
  torch::Tensor bad;  // count of non-finite gradient values, summed on the device: one sync
  for (const torch::Tensor& p : params) {
    if (!p.grad().defined()) continue;
    torch::Tensor g = p.grad();
    g.mul_(1.0 / scale_);
    const torch::Tensor n = torch::logical_not(torch::isfinite(g)).sum();
    bad = bad.defined() ? bad + n : n;
  }
  const bool finite = !bad.defined() || bad.item<std::int64_t>() == 0;
  if (!finite) {
    scale_ *= 0.5;
    good_steps_ = 0;
  } else if (++good_steps_ >= growth_interval_) {
    scale_ *= 2.0;
    good_steps_ = 0;
  }
  return finite;
}

namespace {

std::string difference(const Json& a, const Json& b, const std::string& path) {
  if (a.is_object() && b.is_object()) {
    for (const auto& [k, v] : a.items()) {
      const std::string p = path.empty() ? k : path + "." + k;
      if (!b.contains(k)) return p;
      const std::string d = difference(v, b[k], p);
      if (!d.empty()) return d;
    }
    for (const auto& [k, v] : b.items())
      if (!a.contains(k)) return path.empty() ? k : path + "." + k;
    return "";
  }
  return a == b ? "" : (path.empty() ? "<root>" : path);
}

}  // namespace

std::string first_difference(const Json& a, const Json& b, const std::vector<std::string>& ignore) {
  Json x = a, y = b;
  for (const std::string& key : ignore) {
    Json* px = &x;
    Json* py = &y;
    std::string rest = key;
    // Dotted keys walk down: "trainer.steps".
    for (std::size_t dot; (dot = rest.find('.')) != std::string::npos;) {
      const std::string head = rest.substr(0, dot);
      rest = rest.substr(dot + 1);
      px = px->is_object() && px->contains(head) ? &(*px)[head] : nullptr;
      py = py->is_object() && py->contains(head) ? &(*py)[head] : nullptr;
      if (!px || !py) break;
    }
    if (px && px->is_object()) px->erase(rest);
    if (py && py->is_object()) py->erase(rest);
  }
  return difference(x, y, "");
}

namespace {

void collect_added(const Json& before, const Json& now, const std::string& path,
                   std::vector<std::string>& out) {
  if (!before.is_object() || !now.is_object()) return;
  for (const auto& [k, v] : now.items()) {
    const std::string p = path.empty() ? k : path + "." + k;
    if (!before.contains(k))
      out.push_back(p);
    else
      collect_added(before[k], v, p, out);
  }
}

}  // namespace

std::vector<std::string> keys_added(const Json& before, const Json& now) {
  std::vector<std::string> out;
  collect_added(before, now, "", out);
  return out;
}

// ---- Loss plot ---------------------------------------------------------------------------

std::string plot_loss_png(const std::vector<MetricPoint>& train,
                          const std::vector<MetricPoint>& val, const std::string& title) {
  plot::Chart chart;
  chart.title = title;
  chart.x_label = "step";
  chart.y_label = "loss";
  chart.log_y = true;
  chart.x_min = 0;
  plot::Series t{"train loss", {}, {200, 80, 0}, true, false};
  for (const MetricPoint& p : train) t.points.emplace_back(double(p.step), p.value);
  plot::Series v{"val loss", {}, {0, 0, 220}, false, true};
  for (const MetricPoint& p : val) v.points.emplace_back(double(p.step), p.value);
  chart.series = {t, v};
  return plot::render_png(chart);
}

// ---- Hooks -------------------------------------------------------------------------------

namespace {

void append_line(const std::filesystem::path& file, const Json& line) {
  std::ofstream out(file, std::ios::app);
  out << line.dump() << "\n";
  if (!out) runtime_error(file.string() + ": cannot append");
}

/// Sets the scheduled learning rate before every step.
class LrScheduleHook : public HookBase {
 public:
  void before_step(Trainer& t) override {
    t.set_lr(scheduled_lr(t.config().optimizer, t.config().schedule, t.step(), t.total_steps()));
  }
};

/// Train lines of metrics.jsonl (losses averaged over `log_every` steps) and the progress bar.
/// On resume, drops lines after the checkpoint's step and rebuilds the loss history.
class MetricsHook : public HookBase {
 public:
  void before_train(Trainer& t) override {
    const auto file = t.run_dir() / kMetricsFile;
    t.train_history.clear();
    t.val_history.clear();
    std::string kept;
    if (std::filesystem::exists(file)) {
      std::istringstream in(read_file(file));
      for (std::string line; std::getline(in, line);) {
        if (line.empty()) continue;
        Json j = Json::parse(line, nullptr, /*allow_exceptions=*/false);
        if (j.is_discarded() || !j.contains("step") || j["step"].get<std::int64_t>() > t.step())
          continue;
        kept += line + "\n";
        const bool val = j.value("split", "") == "val";
        if (j.contains("loss") && j["loss"].is_number())
          (val ? t.val_history : t.train_history)
              .push_back({j["step"].get<std::int64_t>(), j["loss"].get<double>()});
      }
    }
    // Every rank keeps the history (the logged values are the ranks' means); rank 0 writes.
    if (t.is_main()) write_file_atomic(file, kept);
    start_ = Clock::now();
    window_start_ = start_;
    if (t.config().progress && t.is_main())
      progress_ = std::make_unique<Progress>("train", t.total_steps() - t.step(), "steps");
  }

  void after_step(Trainer& t) override {
    for (const auto& [k, v] : t.last_losses()) sums_[k] += v;
    if (t.dist().active()) sums_["allreduce_ms"] += t.allreduce_ms();
    wait_s_ += t.task().data_wait_seconds();
    ++count_;
    if (progress_) {
      std::ostringstream s;
      s.precision(4);
      s << "loss " << t.last_losses().at("loss") << " lr " << t.lr();
      progress_->set_status(s.str());
      progress_->advance();
    }
    if (t.step() % t.config().log_every != 0 && t.step() != t.total_steps()) return;
    const auto now = Clock::now();
    const double window = std::chrono::duration<double>(now - window_start_).count();
    Json line = Json::object();
    line["split"] = "train";
    line["step"] = t.step();
    line["epoch"] = (t.step() - 1) / t.config().steps_per_epoch;
    line["lr"] = t.lr();
    for (const auto& [k, v] : sums_) line[k] = v / double(count_);
    line["samples_per_s"] = window > 0 ? double(count_ * t.task().batch_size()) / window : 0.0;
    // The share of the window the step spent waiting for the loader (target: under 5 %).
    line["data_wait_fraction"] = window > 0 ? wait_s_ / window : 0.0;
    line["elapsed_s"] = std::chrono::duration<double>(now - start_).count();
    line["skipped_frames"] = t.task().skipped_frames();
    if (t.is_main()) append_line(t.run_dir() / kMetricsFile, line);
    t.train_history.push_back({t.step(), line["loss"].get<double>()});
    sums_.clear();
    count_ = 0;
    wait_s_ = 0;
    window_start_ = now;
  }

  void after_train(Trainer&) override {
    if (progress_) progress_->finish();
  }

 private:
  using Clock = std::chrono::steady_clock;
  std::unique_ptr<Progress> progress_;
  std::map<std::string, double> sums_;
  std::int64_t count_ = 0;
  double wait_s_ = 0;  ///< loader waits in the window
  Clock::time_point start_, window_start_;
};

/// After every epoch: checkpoints/last.pt first (a failing evaluation still leaves a
/// checkpoint, as detectron2 orders it), then validation (a val line in metrics.jsonl), then
/// checkpoints/best.pt when the task's best metric improved.
class EvalCheckpointHook : public HookBase {
 public:
  void after_step(Trainer& t) override {
    if (!t.epoch_end()) return;
    t.save(false);
    const std::shared_ptr<torch::nn::Module> model = t.task().model();
    model->eval();
    std::map<std::string, double> metrics;
    {
      // In fp32 whatever the training precision: the metric is of the weights (and equals what
      // `airtrack eval` reports for the checkpoint).
      torch::NoGradGuard no_grad;
      metrics = t.task().evaluate();
    }
    model->train();
    // The task reduced what it sharded; the mean over the ranks makes every rank agree on the
    // values (and so on best.pt) whatever the task did.
    metrics = t.dist().mean(metrics);
    if (metrics.empty()) {  // no validation data (data.val_fraction 0): best.pt = the last weights
      t.save(true);
      return;
    }
    t.last_val_metrics = metrics;
    const auto it = metrics.find(t.task().best_metric());
    const bool best = it != metrics.end() && t.offer_best(it->second);
    if (metrics.count("loss")) t.val_history.push_back({t.step(), metrics.at("loss")});
    if (!t.is_main()) return;
    Json line = Json::object();
    line["split"] = "val";
    line["step"] = t.step();
    line["epoch"] = (t.step() - 1) / t.config().steps_per_epoch;
    for (const auto& [k, v] : metrics) line[k] = v;
    append_line(t.run_dir() / kMetricsFile, line);
    std::string summary;
    for (const auto& [k, v] : metrics) summary += " " + k + " " + std::to_string(v);
    spdlog::info("val step {}:{}", t.step(), summary);
    if (best) t.save(true);
  }
};

/// loss.png after every epoch.
class LossPlotHook : public HookBase {
 public:
  explicit LossPlotHook(std::string title) : title_(std::move(title)) {}
  void after_step(Trainer& t) override {
    if (t.epoch_end() && t.is_main())
      write_file_atomic(t.run_dir() / "loss.png",
                        plot_loss_png(t.train_history, t.val_history, title_), false);
  }

 private:
  std::string title_;
};

}  // namespace

// ---- Trainer -----------------------------------------------------------------------------

Trainer::Trainer(recipe::TrainerConfig config, Task& task, std::filesystem::path run_dir,
                 std::string kind, int config_version, Json resolved,
                 std::shared_ptr<DistContext> dist)
    : config_(std::move(config)),
      task_(task),
      run_dir_(std::move(run_dir)),
      kind_(std::move(kind)),
      config_version_(config_version),
      resolved_(std::move(resolved)),
      dist_(dist ? std::move(dist) : std::make_shared<DistContext>()) {
  const std::vector<torch::Tensor> params = task_.model()->parameters();
  if (!params.empty()) device_ = params.front().device();
  precision_ = resolve_precision(config_.precision, device_, "trainer.precision");
  if (config_.channels_last) models::to_channels_last(*task_.model());
  if (precision_ == Precision::kFp16) scaler_ = std::make_unique<LossScaler>();
  spdlog::info("trainer: {} forward{} on {}{}", precision_name(precision_),
               config_.channels_last ? ", channels-last" : "", device_.str(),
               config_.precision != "auto"      ? ""
               : precision_ == Precision::kBf16 ? " (auto: this CPU has native bf16)"
                                                : " (auto: fp32 on this device)");
  const recipe::OptimizerConfig& o = config_.optimizer;
  if (o.type == "adam")
    optimizer_ = std::make_unique<torch::optim::Adam>(
        task_.model()->parameters(), torch::optim::AdamOptions(o.lr).weight_decay(o.weight_decay));
  else
    optimizer_ = std::make_unique<torch::optim::SGD>(task_.model()->parameters(),
                                                     torch::optim::SGDOptions(o.lr)
                                                         .momentum(o.momentum)
                                                         .weight_decay(o.weight_decay)
                                                         .nesterov(o.nesterov));
  lr_ = o.lr;
  if (dist_->active())
    reducer_ = std::make_unique<GradientReducer>(*dist_, task_.model()->parameters());
  register_hook(std::make_unique<LrScheduleHook>());
  register_hook(std::make_unique<MetricsHook>());
  register_hook(std::make_unique<EvalCheckpointHook>());
  register_hook(std::make_unique<LossPlotHook>(kind_ + " training"));
}

Trainer::~Trainer() = default;

double Trainer::allreduce_ms() const { return reducer_ ? reducer_->last_finish_ms() : 0.0; }

TrainOutcome Trainer::outcome() const {
  TrainOutcome o;
  o.steps = step_;
  o.final_loss = train_history.empty() ? std::nan("") : train_history.back().value;
  o.best_val = best_metric_ < 1e299 ? best_metric_ : std::nan("");
  o.last_val = last_val_metrics;
  return o;
}

void Trainer::register_hook(std::unique_ptr<HookBase> hook) { hooks_.push_back(std::move(hook)); }

void Trainer::set_lr(double lr) {
  lr_ = lr;
  for (auto& group : optimizer_->param_groups()) group.options().set_lr(lr);
}

bool Trainer::offer_best(double value) {
  if (!(value < best_metric_)) return false;
  best_metric_ = value;
  return true;
}

void Trainer::save(bool best) {
  if (!is_main()) return;
  CheckpointInfo info{kind_,
                      config_version_,
                      resolved_,
                      step_,
                      best_metric_,
                      task_.state(),
                      scaler_ ? scaler_->scale() : 0.0};
  std::filesystem::create_directories(run_dir_ / "checkpoints");
  save_checkpoint_file(last_checkpoint(run_dir_), *task_.model(), optimizer_.get(), info);
  if (best) save_checkpoint_file(best_checkpoint(run_dir_), *task_.model(), optimizer_.get(), info);
}

void Trainer::resume() {
  const auto file = last_checkpoint(run_dir_);
  if (!std::filesystem::exists(file)) usage_error("--resume: " + file.string() + " does not exist");
  const CheckpointInfo header = read_checkpoint_info(file);
  if (header.kind != kind_ || header.config_version != config_version_)
    config_error(file.string() + ": a '" + header.kind + "' checkpoint of config version " +
                 std::to_string(header.config_version) + ", this run is '" + kind_ + "' version " +
                 std::to_string(config_version_));
  // Continuing with another config would not be the same run; only its length may change. A
  // field this airtrack has and the run's lacks was added since: it takes its default, said so.
  const std::vector<std::string> added = keys_added(header.config, resolved_);
  if (!added.empty()) {
    std::string names;
    for (const std::string& key : added) names += (names.empty() ? "" : ", ") + key;
    spdlog::warn("--resume: {} predates these config fields, which take their defaults: {}",
                 file.string(), names);
  }
  std::vector<std::string> ignore = {"trainer.steps", "trainer.progress", "trainer.distributed"};
  ignore.insert(ignore.end(), added.begin(), added.end());
  const std::string diff = first_difference(header.config, resolved_, ignore);
  if (!diff.empty())
    config_error("--resume: " + diff + " differs from the run's config.resolved.json (" +
                 file.string() + "); resume with the same config, or start a new run with --init");
  const CheckpointInfo info = load_checkpoint_file(file, *task_.model(), optimizer_.get());
  step_ = info.step;
  best_metric_ = info.best_metric;
  if (scaler_ && info.loss_scale > 0) scaler_->set_scale(info.loss_scale);
  task_.restore(info.task_state);
  spdlog::info("resumed {} at step {} (best metric {})", file.string(), step_, best_metric_);
}

void Trainer::init_from(const std::filesystem::path& checkpoint) {
  const CheckpointInfo header = read_checkpoint_info(checkpoint);
  if (header.kind != kind_)
    config_error("--init: " + checkpoint.string() + " is a '" + header.kind +
                 "' checkpoint, this run trains '" + kind_ + "'");
  load_checkpoint_file(checkpoint, *task_.model(), nullptr);
  spdlog::info("initialised from {} (its step {})", checkpoint.string(), header.step);
}

void Trainer::run_step() {
  // data -> loss -> backward -> step; everything else is a hook.
  std::map<std::string, torch::Tensor> losses;
  {
    // Forward and losses under autocast; backward outside it, as torch.autocast prescribes.
    AutocastGuard autocast(device_, precision_);
    losses = task_.losses(step_);
  }
  const auto it = losses.find("loss");
  if (it == losses.end()) runtime_error("trainer: the task returned no \"loss\"");
  const torch::Tensor loss = it->second;
  // The logged values are the means over the ranks, taken before backward: a loss that went bad
  // on one rank stops every rank at the same step.
  std::map<std::string, double> values;
  for (const auto& [k, v] : losses) values[k] = v.detach().item<double>();
  values = dist_->mean(values);
  if (!std::isfinite(values.at("loss"))) {
    // Stop before the optimizer touches the weights: the last checkpoint stays the last good
    // state, and the message names the term that went bad.
    std::string terms;
    for (const auto& [k, v] : values)
      if (k != "loss") terms += " " + k + " " + std::to_string(v);
    const auto last = last_checkpoint(run_dir_);
    runtime_error("loss is " + std::to_string(values.at("loss")) + " at step " +
                  std::to_string(step_) + " (" + terms.substr(terms.empty() ? 0 : 1) + "); " +
                  (std::filesystem::exists(last)
                       ? "the last good checkpoint is " + last.string() + " (step " +
                             std::to_string(read_checkpoint_info(last).step) + ")"
                       : "no checkpoint was written yet") +
                  "; lower optimizer.lr or set optimizer.grad_clip_norm");
  }
  optimizer_->zero_grad();
  if (reducer_) reducer_->prepare();
  (scaler_ ? loss * scaler_->scale() : loss).backward();
  if (reducer_) reducer_->finish();
  // After the all-reduce every rank holds the same gradients, so every rank skips alike.
  if (scaler_ && !scaler_->unscale(task_.model()->parameters())) {
    spdlog::warn("step {}: fp16 gradients overflowed; step skipped, loss scale now {}", step_,
                 scaler_->scale());
    last_losses_ = std::move(values);
    ++step_;
    return;
  }
  if (config_.optimizer.grad_clip_norm > 0)
    torch::nn::utils::clip_grad_norm_(task_.model()->parameters(),
                                      config_.optimizer.grad_clip_norm);
  optimizer_->step();
  last_losses_ = std::move(values);
  ++step_;
}

void Trainer::train() {
  if (is_main()) {
    std::filesystem::create_directories(run_dir_);
    write_resolved_config(run_dir_, resolved_);
  }
  // Every replica starts from rank 0's weights (after --resume / --init, which every rank
  // loaded: the broadcast also covers a rank that was initialised differently).
  dist_->broadcast(*task_.model());
  task_.model()->train();
  for (auto& h : hooks_) h->before_train(*this);
  while (step_ < config_.steps) {
    for (auto& h : hooks_) h->before_step(*this);
    // BatchNorm statistics follow rank 0 (DDP's broadcast_buffers): the ranks' buffers would
    // drift apart with their different shards.
    if (dist_->active()) dist_->broadcast(*task_.model(), /*parameters=*/false, /*buffers=*/true);
    run_step();
    for (auto& h : hooks_) h->after_step(*this);
  }
  for (auto& h : hooks_) h->after_train(*this);
  // No rank leaves before rank 0 has written the last checkpoints, and the replicas agree.
  if (dist_->active()) {
    const std::uint32_t crc = dist_->check_replicas(*task_.model());
    spdlog::info("distributed: the {} replicas agree after step {} (parameter CRC-32 {:08x})",
                 dist_->world_size(), step_, crc);
  }
}

}  // namespace airtrack::train
