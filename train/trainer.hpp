#pragma once
// The common trainer shared by the alignment, detector and classifier jobs, after detectron2's
// TrainerBase / SimpleTrainer: `run_step` is only data -> loss -> backward -> step; the LR
// schedule, metrics log, checkpoints, evaluation, loss plot and progress bar are hooks.
//
// A run folder holds: `config.resolved.json`, `metrics.jsonl` (one JSON object per line: train
// lines every `log_every` steps, val lines after every epoch), `loss.png`, `checkpoints/last.pt`
// and `checkpoints/best.pt` (lowest validation metric), `log.txt` (written by the command). The
// same layout for the alignment, detector and classifier runs.
//
// A checkpoint is one file (a torch::serialize archive): format tag, the job's kind and config
// version, its resolved config JSON, the step, the best metric so far, the task's own state (e.g.
// the hard-negative bank position), torch's CPU RNG state, the model's parameters and buffers
// (keys = registered names) and the optimizer state. Written atomically, so a crash never leaves
// a torn checkpoint; `resume` restores all of it and continues at the next step with the same
// data stream (jobs draw each step's batch from a generator seeded by the step).

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>
#include <torch/types.h>

#include "core/config.hpp"
#include "core/error.hpp"
#include "core/precision.hpp"
#include "train/distributed.hpp"

namespace airtrack::train {

/// SGD with momentum (paper: all networks), or Adam (betas 0.9, 0.999) where SGD is slow to
/// start (the alignment regression; see issue 4's notes).
struct OptimizerConfig {
  std::string type = "sgd";  ///< "sgd" or "adam"
  double lr = 0.01;          ///< peak learning rate
  double momentum = 0.9;     ///< SGD only
  double weight_decay = 1e-4;
  bool nesterov = false;
  double grad_clip_norm = 0;  ///< clip the global gradient norm to this; 0 = off

  template <class V>
  void fields(V& v) {
    v("type", type, config::one_of({"sgd", "adam"}));
    v("lr", lr, config::in_range(0.0, 100.0));
    v("momentum", momentum, config::in_range(0.0, 0.9999));
    v("weight_decay", weight_decay, config::in_range(0.0, 1.0));
    v("nesterov", nesterov);
    v("grad_clip_norm", grad_clip_norm, config::in_range(0.0, 1e9));
  }
};

/// Cosine annealing with warm restarts (SGDR, Loshchilov & Hutter 2017), after a linear warmup.
/// Cycle k lasts cycle_steps * cycle_mult^k steps and anneals lr -> min_lr_factor * lr.
struct ScheduleConfig {
  std::int64_t warmup_steps = 0;
  std::int64_t cycle_steps = 0;  ///< first cycle; 0 = one cycle over the whole run
  double cycle_mult = 2.0;
  double min_lr_factor = 0.01;

  template <class V>
  void fields(V& v) {
    v("warmup_steps", warmup_steps, config::at_least<std::int64_t>(0));
    v("cycle_steps", cycle_steps, config::at_least<std::int64_t>(0));
    v("cycle_mult", cycle_mult, config::in_range(1.0, 100.0));
    v("min_lr_factor", min_lr_factor, config::in_range(0.0, 1.0));
  }
};

/// The learning rate of step `step` (0-based) of a `total_steps` run.
double scheduled_lr(const OptimizerConfig& optimizer, const ScheduleConfig& schedule,
                    std::int64_t step, std::int64_t total_steps);

struct TrainerConfig {
  std::int64_t steps = 1000;           ///< total optimizer steps
  std::int64_t steps_per_epoch = 100;  ///< validation, checkpoint and plot after every epoch
  std::int64_t log_every = 10;         ///< a metrics.jsonl train line every this many steps
  bool progress = true;                ///< progress bar
  /// Forward precision (core/precision.hpp): auto (bf16 on a CPU with native bf16, else fp32),
  /// fp32, bf16, fp16 (CUDA). Mixed precision is autocast over the forward and the losses (the
  /// jobs compute them in fp32); weights, gradients and the optimizer stay fp32.
  std::string precision = "auto";
  /// The model's 4-D weights in channels-last memory (the convolutions then produce and take
  /// NHWC activations, the layout oneDNN's bf16 kernels want).
  bool channels_last = true;
  OptimizerConfig optimizer;
  ScheduleConfig schedule;
  /// Used only when a launcher (torchrun, srun) starts several ranks (train/distributed.hpp).
  DistributedConfig distributed;

  template <class V>
  void fields(V& v) {
    v("steps", steps, config::at_least<std::int64_t>(1));
    v("steps_per_epoch", steps_per_epoch, config::at_least<std::int64_t>(1));
    v("log_every", log_every, config::at_least<std::int64_t>(1));
    v("progress", progress);
    v("precision", precision, config::one_of({"auto", "fp32", "bf16", "fp16"}));
    v("channels_last", channels_last);
    v("optimizer", optimizer);
    v("schedule", schedule);
    v("distributed", distributed);
  }
};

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
  /// The job's own state that a checkpoint must carry for an exact resume (e.g. how many
  /// hard negatives the bank held); `restore` gets it back before training continues.
  virtual Json state() const { return Json::object(); }
  virtual void restore(const Json& state) {}
};

/// What a checkpoint says about itself.
struct CheckpointInfo {
  std::string kind;  ///< "align", "detect", "classify"
  int config_version = 0;
  Json config;                       ///< the resolved config of the run that wrote it
  std::int64_t step = 0;             ///< optimizer steps completed
  double best_metric = 1e300;        ///< best validation metric so far
  Json task_state = Json::object();  ///< Task::state() at the step
  double loss_scale = 0;             ///< fp16 training's loss scale (0: no loss scaling)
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

/// Writes a checkpoint to `out` (binary). `optimizer` may be null (weights only).
void save_checkpoint(std::ostream& out, torch::nn::Module& model,
                     torch::optim::Optimizer* optimizer, const CheckpointInfo& info);
/// Reads one into `model` (and `optimizer` when not null). A runtime Error naming `where` when
/// it is not an airtrack checkpoint or a key is missing.
CheckpointInfo load_checkpoint(std::istream& in, torch::nn::Module& model,
                               torch::optim::Optimizer* optimizer, const std::string& where);
/// The atomic file variants (core/fs.hpp write_file_atomic).
void save_checkpoint_file(const std::filesystem::path& file, torch::nn::Module& model,
                          torch::optim::Optimizer* optimizer, const CheckpointInfo& info);
CheckpointInfo load_checkpoint_file(const std::filesystem::path& file, torch::nn::Module& model,
                                    torch::optim::Optimizer* optimizer = nullptr);
/// Only the header (kind, version, config, step), without a model: to build the model first.
CheckpointInfo read_checkpoint_info(const std::filesystem::path& file);

/// The network of a `kind` checkpoint: built from its resolved config's `model` (Config is the
/// job's config type), its weights loaded, in eval mode, on `device`; the config is returned
/// through `config_out` when not null. A usage Error for a checkpoint of another kind.
template <class Net, class Config>
Net load_network(const std::filesystem::path& checkpoint, const std::string& kind,
                 c10::Device device, Config* config_out) {
  const CheckpointInfo info = read_checkpoint_info(checkpoint);
  if (info.kind != kind)
    usage_error(checkpoint.string() + ": a '" + info.kind + "' checkpoint, expected '" + kind +
                "'");
  const Config config = config::from_json<Config>(info.config, checkpoint.string());
  Net net(config.model);
  net->to(device);
  load_checkpoint_file(checkpoint, *net, nullptr);
  net->eval();
  if (config_out) *config_out = config;
  return net;
}

/// The checkpoint files of a run folder.
std::filesystem::path last_checkpoint(const std::filesystem::path& run_dir);
std::filesystem::path best_checkpoint(const std::filesystem::path& run_dir);

/// The first key path where two resolved configs differ ("model.trunk.blocks"), ignoring the
/// top-level keys in `ignore`; empty when they agree.
std::string first_difference(const Json& a, const Json& b, const std::vector<std::string>& ignore);

class Trainer;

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
  Trainer(TrainerConfig config, Task& task, std::filesystem::path run_dir, std::string kind,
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
  const TrainerConfig& config() const { return config_; }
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

 private:
  TrainerConfig config_;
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

/// Draws the loss curves (train line, val points; log y axis) as a PNG, via OpenCV.
std::string plot_loss_png(const std::vector<MetricPoint>& train,
                          const std::vector<MetricPoint>& val, const std::string& title);

}  // namespace airtrack::train
