#pragma once
// The `trainer` section every training run's config shares: steps, precision, the optimizer,
// the learning-rate schedule and the distributed settings (train/trainer.hpp runs it).

#include <cstdint>
#include <string>

#include "core/config.hpp"

namespace airtrack::recipe {

/// The `trainer.distributed` config section. Without launcher variables it is not used.
struct DistributedConfig {
  std::string backend = "gloo";  ///< "gloo" (CPU) or "nccl" (CUDA builds of LibTorch)
  double timeout_s = 300;        ///< longest wait of a collective or of the rendezvous
  double bucket_mb = 25;         ///< gradients are all-reduced in flat buckets of this size
  /// Launch a bucket's all-reduce from the backward hooks as soon as its gradients are ready
  /// (overlapping communication with the rest of backward), instead of after backward.
  bool overlap = true;

  template <class V>
  void fields(V& v) {
    v("backend", backend, config::one_of({"gloo", "nccl"}));
    v("timeout_s", timeout_s, config::in_range(1.0, 86400.0));
    v("bucket_mb", bucket_mb, config::in_range(0.001, 4096.0));
    v("overlap", overlap);
  }
};

/// SGD with momentum (paper: all networks), or Adam (betas 0.9, 0.999) where SGD is slow to
/// start (the alignment regression; it got off the ground where SGD stayed flat).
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
}  // namespace airtrack::recipe
