#pragma once
// The common trainer shared by the alignment, detector and classifier jobs, after detectron2's
// TrainerBase / SimpleTrainer: `run_step` is only data -> loss -> backward -> step; the LR
// schedule, metrics log, checkpoints, evaluation, loss plot and progress bar are hooks.
//
// A run folder holds: `config.resolved.json`, `metrics.jsonl` (one JSON object per line: train
// lines every `log_every` steps, val lines after every epoch), `loss.png`, `checkpoints/last.pt`
// and `checkpoints/best.pt` (lowest validation metric; without validation data, e.g.
// `data.val_fraction` 0, the last checkpoint), `log.txt` (written by the command). The
// same layout for the alignment, detector and classifier runs.
//
// Checkpoints are models/checkpoint.hpp's format; `resume` restores all of one and continues at
// the next step with the same data stream (jobs draw each step's batch from a generator seeded
// by the step).

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>
#include <torch/types.h>

#include "core/config.hpp"
#include "core/error.hpp"
#include "core/precision.hpp"
#include "models/checkpoint.hpp"
#include "recipe/trainer.hpp"
#include "train/distributed.hpp"

namespace airtrack::train {

/// The learning rate of step `step` (0-based) of a `total_steps` run.
double scheduled_lr(const recipe::OptimizerConfig& optimizer,
                    const recipe::ScheduleConfig& schedule, std::int64_t step,
                    std::int64_t total_steps);

/// What a job gives the trainer: the model, each step's losses, and validation.
class Task {
 public:
  virtual ~Task() = default;
  /// The model being trained (already on its device).
  virtual std::shared_ptr<torch::nn::Module> model() = 0;
  /// The losses of step `step`'s batch (0-based, so a resumed run sees the same data): "loss"
  /// is the scalar that is backpropagated; every other entry is logged.
  virtual std::map<std::string, torch::Tensor> losses(std::int64_t step) = 0;
  /// Validation metrics (the trainer puts the model in eval mode and under NoGradGuard first);
  /// empty when there is no validation data.
  virtual std::map<std::string, double> evaluate() { return {}; }
  /// The metric of `evaluate` that picks checkpoints/best.pt (lower is better).
  virtual std::string best_metric() const { return "loss"; }
  /// Samples per step (all ranks together), for the rate in the log.
  virtual std::int64_t batch_size() const { return 1; }
  /// Seconds the last losses() call waited for its batch (the loader's prefetcher), logged as
  /// the step time's `data_wait_fraction`; 0 for a task without a loader.
  virtual double data_wait_seconds() const { return 0; }
  /// Distinct frames the loader has skipped so far (reader.missing_images "skip"), logged in
  /// every metrics.jsonl train line; 0 for a task that reads no frames.
  virtual std::int64_t skipped_frames() const { return 0; }
  /// The job's own state that a checkpoint must carry for an exact resume (e.g. how many
  /// hard negatives the bank held); `restore` gets it back before training continues.
  virtual Json state() const { return Json::object(); }
  virtual void restore(const Json& state) {}
};

/// Dynamic loss scaling for fp16 training, the scheme of torch.cuda.amp.GradScaler: the loss is
/// multiplied by scale() before backward so that small fp16 gradients do not flush to zero;
/// unscale() divides the gradients back and checks them. An inf or NaN gradient means the scale
/// overflowed: the step is skipped and the scale halves. After `growth_interval` good steps in
/// a row it doubles.
class LossScaler {
 public:
  explicit LossScaler(double init = 65536.0, std::int64_t growth_interval = 2000)
      : scale_(init), growth_interval_(growth_interval) {}

  double scale() const { return scale_; }
  void set_scale(double s) { scale_ = s; }
  /// Divides every defined gradient of `params` by the scale; true when all are finite (take
  /// the step), false when one is not (skip it). Updates the scale either way.
  bool unscale(const std::vector<torch::Tensor>& params);

 private:
  double scale_;
  std::int64_t growth_interval_, good_steps_ = 0;
};

/// The first key path where two resolved configs differ ("model.trunk.blocks"), ignoring the
/// top-level keys in `ignore`; empty when they agree.
std::string first_difference(const Json& a, const Json& b, const std::vector<std::string>& ignore);

/// The key paths of `now` that `before` lacks ("alignment.aligner.lk.median_retry"): fields a
/// later airtrack added to a config, whose objects are compared key by key.
std::vector<std::string> keys_added(const Json& before, const Json& now);

class Trainer;
struct TrainOutcome;

/// A hook runs around the loop (detectron2's HookBase). The trainer's state is read through the
/// Trainer reference.
class HookBase {
 public:
  virtual ~HookBase() = default;
  virtual void before_train(Trainer&) {}
  virtual void before_step(Trainer&) {}
  virtual void after_step(Trainer&) {}
  virtual void after_train(Trainer&) {}
};

/// One point of the loss history (train lines and val lines of metrics.jsonl).
struct MetricPoint {
  std::int64_t step = 0;
  double value = 0;
};

class Trainer {
 public:
  /// `kind` and `config_version` are stored in checkpoints; `resolved` is the job's resolved
  /// config (written to `run_dir/config.resolved.json` and into every checkpoint). Registers the
  /// default hooks: LR schedule, metrics log + progress, checkpoint, evaluation, loss plot.
  ///
  /// `dist` (null: the single process) makes it data-parallel: rank 0's weights are broadcast
  /// when training starts, the gradients are averaged over the ranks (GradientReducer), the
  /// floating buffers follow rank 0 before every step, the logged losses are the means over the
  /// ranks, and only rank 0 writes the run folder (resolved config, metrics.jsonl, loss.png,
  /// checkpoints). The task draws its rank's shard of each step's batch and reduces its own
  /// validation metrics; every rank runs every hook, so collectives stay in step.
  Trainer(recipe::TrainerConfig config, Task& task, std::filesystem::path run_dir, std::string kind,
          int config_version, Json resolved, std::shared_ptr<DistContext> dist = nullptr);
  ~Trainer();

  /// Loads `checkpoints/last.pt` (model, optimizer, step, best metric, task state, RNG); a usage
  /// Error when there is none, a config Error when it is of another kind or version or its
  /// resolved config differs from this run's in anything but `trainer.steps` / `progress`.
  void resume();
  /// Starts from another run's weights (fine-tuning, retraining after mining): model only, step
  /// 0, fresh optimizer. A config Error when the checkpoint is of another kind.
  void init_from(const std::filesystem::path& checkpoint);

  /// Runs steps `step()` .. config.steps - 1 with the hooks.
  void train();
  /// data -> loss -> backward -> (all-reduce) -> (clip) -> step.
  void run_step();

  void register_hook(std::unique_ptr<HookBase> hook);

  // State for hooks.
  std::int64_t step() const { return step_; }  ///< steps completed
  std::int64_t total_steps() const { return config_.steps; }
  const recipe::TrainerConfig& config() const { return config_; }
  Precision precision() const { return precision_; }
  c10::Device device() const { return device_; }
  Task& task() { return task_; }
  torch::optim::Optimizer& optimizer() { return *optimizer_; }
  const std::filesystem::path& run_dir() const { return run_dir_; }
  const std::map<std::string, double>& last_losses() const { return last_losses_; }
  double lr() const { return lr_; }
  void set_lr(double lr);
  double best_metric() const { return best_metric_; }
  DistContext& dist() { return *dist_; }
  /// Rank 0 (always, in a single process): the rank that writes files.
  bool is_main() const { return dist_->is_main(); }
  /// Milliseconds of gradient all-reduce that backward did not hide, at the last step (0 in a
  /// single process).
  double allreduce_ms() const;
  /// Saves checkpoints/last.pt; with `best`, also checkpoints/best.pt (rank 0 only).
  void save(bool best);
  /// Record a new validation value; true when it is the best so far.
  bool offer_best(double value);
  bool epoch_end() const { return step_ % config_.steps_per_epoch == 0 || step_ == config_.steps; }

  /// The loss history of this run (train = averaged logged loss, val = best_metric values).
  std::vector<MetricPoint> train_history, val_history;
  /// The metrics of the last validation (empty before the first).
  std::map<std::string, double> last_val_metrics;
  /// Steps, last logged loss, best and last validation so far.
  TrainOutcome outcome() const;

 private:
  recipe::TrainerConfig config_;
  Task& task_;
  std::filesystem::path run_dir_;
  std::string kind_;
  int config_version_;
  Json resolved_;
  std::unique_ptr<torch::optim::Optimizer> optimizer_;
  c10::Device device_ = c10::Device(c10::kCPU);  ///< the model's
  Precision precision_ = Precision::kFp32;       ///< config_.precision resolved on device_
  std::unique_ptr<LossScaler> scaler_;           ///< fp16 only
  std::vector<std::unique_ptr<HookBase>> hooks_;
  std::int64_t step_ = 0;
  double lr_ = 0;
  double best_metric_ = 1e300;
  std::map<std::string, double> last_losses_;
  std::shared_ptr<DistContext> dist_;
  std::unique_ptr<GradientReducer> reducer_;
};

/// What a training run ends with, for the jobs' summaries.
struct TrainOutcome {
  std::int64_t steps = 0;
  double final_loss = 0;  ///< last logged training loss (NaN before the first log line)
  double best_val = 0;    ///< best validation metric (NaN without validation)
  std::map<std::string, double> last_val;  ///< the last validation's metrics
};

/// The common body of `train align|detect|classify`: a Trainer over `task` into `out` (the
/// checkpoints carry `Config::kKind`, `Config::kVersion` and `config` resolved), `hooks` added
/// to the default ones, `--resume` or `--init`, then every step.
template <class Config>
TrainOutcome run_training(const Config& config, Task& task, const std::filesystem::path& out,
                          std::shared_ptr<DistContext> dist, bool resume,
                          const std::optional<std::filesystem::path>& init,
                          std::vector<std::unique_ptr<HookBase>> hooks = {}) {
  Trainer trainer(config.trainer, task, out, Config::kKind, Config::kVersion,
                  config::to_json(config), std::move(dist));
  for (auto& h : hooks) trainer.register_hook(std::move(h));
  if (resume) trainer.resume();
  if (init) trainer.init_from(*init);
  trainer.train();
  return trainer.outcome();
}

/// Draws the loss curves (train line, val points; log y axis) as a PNG, via OpenCV.
std::string plot_loss_png(const std::vector<MetricPoint>& train,
                          const std::vector<MetricPoint>& val, const std::string& title);

}  // namespace airtrack::train
