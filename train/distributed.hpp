#pragma once
// Data-parallel training over PyTorch's own distributed engine, c10d: one process per
// rank, each with a replica of the model; rank 0's parameters and buffers are broadcast at the
// start, every step's gradients are averaged by all-reduce in flat buckets (as torch's
// DistributedDataParallel does), and the floating buffers (BatchNorm statistics) follow rank 0
// before every step (DDP's broadcast_buffers).
//
// Launch contract (DistEnv::from_environment):
//   - torchrun (torch.distributed.run): RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT;
//   - otherwise SLURM, for tasks started by `srun` (SLURM_STEP_ID set): SLURM_PROCID,
//     SLURM_NTASKS, SLURM_LOCALID; the store at MASTER_ADDR:MASTER_PORT when set, else the first
//     host of SLURM_NODELIST ("node[03-05,9]" -> node03) and port 29500;
//   - otherwise (or WORLD_SIZE 1) a single process: no c10d at all, exactly the trainer of before.
// Rank 0 hosts the c10d::TCPStore that the ranks meet at (under torchrun, its agent does); the
// process group is
// c10d::ProcessGroupGloo (CPU tensors) or ProcessGroupNCCL (`backend: nccl`, CUDA builds of
// LibTorch only; a config error otherwise).
//
// Failure: every collective and the store rendezvous wait at most `timeout_s`; a rank that died
// (its sockets close) or does not answer makes the others throw a runtime Error naming the
// operation, so the command exits 1 instead of hanging. Checkpoints are written atomically by
// rank 0 alone, so the last one stays intact.

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/types.h>

#include "core/config.hpp"
#include "recipe/trainer.hpp"

namespace airtrack::train {

/// Where this process stands in a job, as its launcher says.
struct DistEnv {
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  std::string launcher = "none";  ///< "torchrun", "slurm" or "none"
  /// torchrun's static rendezvous hosts the store itself (TORCHELASTIC_USE_AGENT_STORE=True):
  /// every rank joins it as a client, under the prefix of the restart
  /// ("/worker/attempt_<TORCHELASTIC_RESTART_COUNT>", as Python workers do).
  bool agent_store = false;
  int restart_count = 0;

  /// From the process environment (see the top of this file). A usage Error for a variable
  /// that is not a number or a rank outside [0, world_size).
  static DistEnv from_environment();
  /// The same from any lookup (tests): `get(name)` returns null for an unset variable.
  static DistEnv from(const std::function<const char*(const char*)>& get);
};

/// The first host of a SLURM node list: "n[01-04,7],m2" -> "n01", "a,b" -> "a".
std::string first_slurm_host(const std::string& nodelist);

/// The slice [begin, end) of `n` items that rank `rank` of `world_size` takes: contiguous,
/// in rank order (so rank 0 holds the first items, and the concatenation in rank order is the
/// whole), sizes differing by at most one.
struct Shard {
  std::int64_t begin = 0, end = 0;
  std::int64_t size() const { return end - begin; }
};
Shard shard_of(std::int64_t n, int rank, int world_size);

class DistContext;
/// Rank `dist`'s shard of a step's global batch of `batch` samples (the config's batch size is
/// the global batch: a run on N ranks trains on the batches of the single process, each rank
/// computing 1/N of it). A config Error naming `path` when the ranks cannot share it equally:
/// only then is the mean of the ranks' mean gradients the global batch's mean gradient.
Shard batch_shard(std::int64_t batch, const DistContext& dist, const std::string& path);

/// One process's membership of the job: rank, world size and the collectives. A default
/// context is the single process (rank 0 of 1), on which every collective returns its input.
/// Collectives must be called by every rank in the same order.
class DistContext {
 public:
  /// The single process.
  DistContext();
  /// Joins the job of `env` (world_size > 1): the store at env.master_addr:master_port (rank 0
  /// hosts it), then the process group. A runtime Error after config.timeout_s when the other
  /// ranks do not come; a config Error for `nccl` without a CUDA build of LibTorch.
  DistContext(const DistEnv& env, const recipe::DistributedConfig& config);
  ~DistContext();
  DistContext(const DistContext&) = delete;
  DistContext& operator=(const DistContext&) = delete;

  /// The context of this process: joins the job that the environment describes (DistEnv), or
  /// the single process when there is none. Logs the rank on joining.
  static std::shared_ptr<DistContext> from_environment(const recipe::DistributedConfig& config);

  int rank() const { return env_.rank; }
  int world_size() const { return env_.world_size; }
  int local_rank() const { return env_.local_rank; }
  /// Rank 0: the one process that writes the run folder.
  bool is_main() const { return env_.rank == 0; }
  /// More than one rank (c10d in use).
  bool active() const { return env_.world_size > 1; }
  const DistEnv& env() const { return env_; }
  const recipe::DistributedConfig& config() const { return config_; }

  /// Parameters and buffers of `module` take rank 0's values (in place).
  void broadcast(torch::nn::Module& module, bool parameters = true, bool buffers = true);
  /// Every tensor becomes the sum (or the mean) of its values over the ranks, in place.
  void all_reduce(std::vector<torch::Tensor>& tensors, bool mean);
  /// Element-wise sums of `values` over the ranks.
  std::vector<double> sum(const std::vector<double>& values);
  /// Means over the ranks of each value; every rank must pass the same keys.
  std::map<std::string, double> mean(const std::map<std::string, double>& values);
  /// Every rank's `bytes`, in rank order.
  std::vector<std::string> all_gather(const std::string& bytes);
  /// Waits until every rank is here; `what` names the point in the error message.
  void barrier(const std::string& what);
  /// A runtime Error when the ranks' copies of `module`'s parameters differ in any bit (CRC-32
  /// of their bytes, gathered); returns that CRC (0 in a single process).
  std::uint32_t check_replicas(torch::nn::Module& module);

  /// Starts an asynchronous all-reduce (sum) of one flat tensor; `wait` ends it.
  class Pending;
  std::unique_ptr<Pending> all_reduce_async(torch::Tensor& flat);
  void wait(Pending& pending, const std::string& what);

  /// A runtime Error "distributed: rank R of W: <what>: <detail>" with a hint at dead ranks.
  [[noreturn]] void fail(const std::string& what, const std::string& detail) const;

 private:
  struct Group;
  DistEnv env_;
  recipe::DistributedConfig config_;
  std::unique_ptr<Group> group_;
};

/// Gradient averaging for data parallelism, after DDP's Reducer: the parameters (in reverse
/// registration order, roughly the order backward produces their gradients) are grouped into
/// buckets of about `bucket_mb`; each bucket's gradients are copied into one flat tensor,
/// all-reduced, divided by the world size and copied back into `.grad()`. With `overlap`,
/// gradient hooks fill a bucket during backward and start its all-reduce as soon as it is
/// complete (buckets always start in index order, so every rank issues the same sequence);
/// otherwise all of them start after backward.
class GradientReducer {
 public:
  GradientReducer(DistContext& dist, std::vector<torch::Tensor> parameters);
  ~GradientReducer();
  GradientReducer(const GradientReducer&) = delete;
  GradientReducer& operator=(const GradientReducer&) = delete;

  /// Before backward: arms the hooks for one step.
  void prepare();
  /// After backward: starts the buckets not yet started, waits for all, writes the averaged
  /// gradients (a parameter that got no gradient on this rank counts as zero).
  void finish();

  std::size_t buckets() const { return buckets_.size(); }
  /// Milliseconds `finish` spent (waiting for the all-reduces and copying back) at the last
  /// step: the communication that backward did not hide.
  double last_finish_ms() const { return last_finish_ms_; }

 private:
  struct Bucket {
    std::vector<std::size_t> params;  ///< indices into params_
    std::vector<std::int64_t> offsets;
    torch::Tensor flat;
    std::size_t ready = 0;
    std::unique_ptr<DistContext::Pending> pending;
  };
  void on_grad(std::size_t param, const torch::Tensor& grad);
  void launch_ready();

  DistContext& dist_;
  std::vector<torch::Tensor> params_;
  std::vector<std::pair<std::size_t, std::size_t>> where_;  ///< param -> (bucket, slot)
  std::vector<std::vector<bool>> filled_;                   ///< per bucket, per slot
  std::vector<Bucket> buckets_;
  std::vector<unsigned> hooks_;
  std::size_t next_launch_ = 0;
  bool armed_ = false;
  double last_finish_ms_ = 0;
};

}  // namespace airtrack::train
