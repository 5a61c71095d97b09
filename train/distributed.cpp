#include "train/distributed.hpp"

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <cstring>

#include <spdlog/spdlog.h>
#include <torch/torch.h>
// LibTorch's CMake package defines USE_C10D_GLOO (and USE_C10D_NCCL in CUDA builds with NCCL)
// for every target that links it.
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef USE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include "core/error.hpp"
#include "data/hard_negative_bank.hpp"

namespace airtrack::train {

// ---- Launch environment ----------------------------------------------------------------

namespace {

int env_int(const std::function<const char*(const char*)>& get, const char* name, int fallback) {
  const char* v = get(name);
  if (!v || !*v) return fallback;
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  if (*end != '\0' || x < 0 || x > (1 << 30))
    usage_error(std::string("environment: ") + name + "=" + v + ": expected a whole number >= 0");
  return int(x);
}

}  // namespace

std::string first_slurm_host(const std::string& nodelist) {
  // The first entry before a top-level comma; a bracket range contributes its first number.
  const std::size_t bracket = nodelist.find('[');
  const std::size_t comma = nodelist.find(',');
  if (bracket == std::string::npos || (comma != std::string::npos && comma < bracket))
    return nodelist.substr(0, comma);
  const std::string prefix = nodelist.substr(0, bracket);
  const std::size_t stop = nodelist.find_first_of("-,]", bracket + 1);
  return prefix + nodelist.substr(bracket + 1, stop == std::string::npos ? std::string::npos
                                                                         : stop - bracket - 1);
}

DistEnv DistEnv::from(const std::function<const char*(const char*)>& get) {
  DistEnv e;
  auto set = [&](const char* name) { return get(name) && *get(name); };
  if (set("WORLD_SIZE") && set("RANK")) {
    e.launcher = "torchrun";
    e.world_size = env_int(get, "WORLD_SIZE", 1);
    e.rank = env_int(get, "RANK", 0);
    e.local_rank = env_int(get, "LOCAL_RANK", 0);
    const char* agent = get("TORCHELASTIC_USE_AGENT_STORE");
    e.agent_store = agent && std::string(agent) == "True";
    e.restart_count = env_int(get, "TORCHELASTIC_RESTART_COUNT", 0);
  } else if (set("SLURM_STEP_ID") && set("SLURM_NTASKS") && set("SLURM_PROCID")) {
    e.launcher = "slurm";
    e.world_size = env_int(get, "SLURM_NTASKS", 1);
    e.rank = env_int(get, "SLURM_PROCID", 0);
    e.local_rank = env_int(get, "SLURM_LOCALID", 0);
    if (!set("MASTER_ADDR") && set("SLURM_NODELIST"))
      e.master_addr = first_slurm_host(get("SLURM_NODELIST"));
  }
  if (set("MASTER_ADDR")) e.master_addr = get("MASTER_ADDR");
  e.master_port = env_int(get, "MASTER_PORT", e.master_port);
  if (e.world_size < 1) usage_error("environment: the world size must be at least 1, got 0");
  if (e.rank >= e.world_size)
    usage_error("environment: rank " + std::to_string(e.rank) + " is outside a world of " +
                std::to_string(e.world_size) + " (" + e.launcher + ")");
  if (e.master_port < 1 || e.master_port > 65535)
    usage_error("environment: MASTER_PORT=" + std::to_string(e.master_port) + " is not a port");
  if (e.world_size == 1) e.launcher = "none";
  return e;
}

DistEnv DistEnv::from_environment() {
  return from([](const char* name) { return std::getenv(name); });
}

Shard shard_of(std::int64_t n, int rank, int world_size) {
  const std::int64_t w = world_size, r = rank;
  return {n * r / w, n * (r + 1) / w};
}

Shard batch_shard(std::int64_t batch, const DistContext& dist, const std::string& path) {
  if (batch % dist.world_size() != 0)
    config_error(path + ": the global batch of " + std::to_string(batch) +
                 " samples does not split evenly over " + std::to_string(dist.world_size()) +
                 " ranks; choose a multiple of the world size");
  return shard_of(batch, dist.rank(), dist.world_size());
}

// ---- Context -----------------------------------------------------------------------------

struct DistContext::Group {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroup> pg;
};

class DistContext::Pending {
 public:
  std::vector<torch::Tensor> tensors;
  c10::intrusive_ptr<c10d::Work> work;
};

DistContext::DistContext() = default;
DistContext::~DistContext() = default;

[[noreturn]] void DistContext::fail(const std::string& what, const std::string& detail) const {
  runtime_error("distributed: rank " + std::to_string(rank()) + " of " +
                std::to_string(world_size()) + ": " + what + " failed: " + detail +
                " (another rank died or did not answer within trainer.distributed.timeout_s = " +
                std::to_string(int(config_.timeout_s)) + " s; see its log)");
}

namespace {

std::string first_line(const std::exception& e) {
  std::string s = e.what();
  const std::size_t nl = s.find('\n');
  return nl == std::string::npos ? s : s.substr(0, nl);
}

bool loopback(const std::string& host) {
  return host == "localhost" || host.rfind("127.", 0) == 0 || host == "::1";
}

}  // namespace

DistContext::DistContext(const DistEnv& env, const recipe::DistributedConfig& config)
    : env_(env), config_(config), group_(std::make_unique<Group>()) {
  const auto timeout = std::chrono::milliseconds(std::int64_t(config.timeout_s * 1000.0 + 0.5));
#ifndef USE_C10D_NCCL
  if (config.backend == "nccl")
    config_error(
        "trainer.distributed.backend: \"nccl\" needs a CUDA build of LibTorch with NCCL; this "
        "one is CPU-only (use \"gloo\")");
#endif
  if (!active()) return;
  try {
    c10d::TCPStoreOptions opts;
    opts.port = std::uint16_t(env.master_port);
    opts.isServer = env.rank == 0 && !env.agent_store;
    opts.numWorkers = std::size_t(env.world_size);
    opts.waitWorkers = true;
    opts.timeout = timeout;
    group_->store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, opts);
    if (env.agent_store)
      group_->store = c10::make_intrusive<c10d::PrefixStore>(
          "/worker/attempt_" + std::to_string(env.restart_count), group_->store);
  } catch (const std::exception& e) {
    fail("meeting at the store " + env.master_addr + ":" + std::to_string(env.master_port),
         first_line(e));
  }
  try {
    if (config.backend == "gloo") {
      auto options = c10d::ProcessGroupGloo::Options::create(timeout);
      // GLOO_SOCKET_IFNAME picks the interface as it does for Python jobs; a loopback master
      // means one machine; otherwise the address this host's name resolves to.
      const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
      if (ifname && *ifname)
        options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
      else if (loopback(env.master_addr))
        options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
      else
        options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
      options->threads = 2;
      group_->pg = c10::make_intrusive<c10d::ProcessGroupGloo>(group_->store, env.rank,
                                                               env.world_size, options);
    } else {
#ifdef USE_C10D_NCCL
      auto options = c10d::ProcessGroupNCCL::Options::create();
      options->timeout = timeout;
      group_->pg = c10::make_intrusive<c10d::ProcessGroupNCCL>(group_->store, env.rank,
                                                               env.world_size, options);
#endif
    }
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    fail("making the " + config.backend + " process group", first_line(e));
  }
}

std::shared_ptr<DistContext> DistContext::from_environment(
    const recipe::DistributedConfig& config) {
  const DistEnv env = DistEnv::from_environment();
  if (env.world_size == 1) return std::make_shared<DistContext>();
  // A peer that dies mid-collective leaves its sockets closed; a write to one raises SIGPIPE,
  // whose default action kills this rank without a word. Ignored (as Python does at start-up),
  // the write fails with EPIPE, Gloo throws, and the rank exits with its one-line error.
  std::signal(SIGPIPE, SIG_IGN);
  auto d = std::make_shared<DistContext>(env, config);
  // One console, one run folder: the other ranks report warnings and errors only.
  if (env.rank != 0 && spdlog::get_level() < spdlog::level::warn)
    spdlog::set_level(spdlog::level::warn);
  spdlog::info("distributed: rank {} of {} (local rank {}, {}), {} backend, store {}:{}", env.rank,
               env.world_size, env.local_rank, env.launcher, config.backend, env.master_addr,
               env.master_port);
  return d;
}

std::unique_ptr<DistContext::Pending> DistContext::all_reduce_async(torch::Tensor& flat) {
  auto p = std::make_unique<Pending>();
  p->tensors = {flat};
  try {
    p->work = group_->pg->allreduce(p->tensors);
  } catch (const std::exception& e) {
    fail("all-reduce", first_line(e));
  }
  return p;
}

void DistContext::wait(Pending& pending, const std::string& what) {
  try {
    pending.work->wait();
  } catch (const std::exception& e) {
    fail(what, first_line(e));
  }
}

void DistContext::all_reduce(std::vector<torch::Tensor>& tensors, bool mean) {
  if (!active()) return;
  torch::NoGradGuard no_grad;
  for (torch::Tensor& t : tensors) {
    auto p = all_reduce_async(t);
    wait(*p, "all-reduce");
    if (mean) t.div_(world_size());
  }
}

std::vector<double> DistContext::sum(const std::vector<double>& values) {
  if (!active() || values.empty()) return values;
  torch::Tensor t = torch::from_blob(const_cast<double*>(values.data()),
                                     {std::int64_t(values.size())}, torch::kDouble)
                        .clone();
  std::vector<torch::Tensor> v{t};
  all_reduce(v, false);
  return std::vector<double>(t.data_ptr<double>(), t.data_ptr<double>() + t.numel());
}

std::map<std::string, double> DistContext::mean(const std::map<std::string, double>& values) {
  if (!active()) return values;
  std::vector<double> v;
  for (const auto& [k, x] : values) v.push_back(x);
  v.push_back(double(values.size()));  // every rank must bring the same keys
  const std::vector<double> s = sum(v);
  if (s.back() != double(values.size()) * world_size())
    fail("averaging metrics", "the ranks hold different metrics");
  std::map<std::string, double> out;
  std::size_t i = 0;
  for (const auto& [k, x] : values) out[k] = s[i++] / world_size();
  return out;
}

std::vector<std::string> DistContext::all_gather(const std::string& bytes) {
  if (!active()) return {bytes};
  torch::NoGradGuard no_grad;
  const int w = world_size();
  auto gather = [&](torch::Tensor input) {
    std::vector<std::vector<torch::Tensor>> out(1);
    for (int r = 0; r < w; ++r) out[0].push_back(torch::empty_like(input));
    std::vector<torch::Tensor> in{input};
    try {
      group_->pg->allgather(out, in)->wait();
    } catch (const std::exception& e) {
      fail("all-gather", first_line(e));
    }
    return out[0];
  };
  const std::vector<torch::Tensor> sizes =
      gather(torch::full({1}, std::int64_t(bytes.size()), torch::kInt64));
  std::int64_t longest = 1;
  for (const torch::Tensor& s : sizes) longest = std::max(longest, s.item<std::int64_t>());
  torch::Tensor padded = torch::zeros({longest}, torch::kUInt8);
  std::memcpy(padded.data_ptr<std::uint8_t>(), bytes.data(), bytes.size());
  const std::vector<torch::Tensor> all = gather(padded);
  std::vector<std::string> result;
  for (int r = 0; r < w; ++r)
    result.emplace_back(reinterpret_cast<const char*>(all[std::size_t(r)].data_ptr<std::uint8_t>()),
                        std::size_t(sizes[std::size_t(r)].item<std::int64_t>()));
  return result;
}

void DistContext::barrier(const std::string& what) {
  if (!active()) return;
  try {
    group_->pg->barrier()->wait();
  } catch (const std::exception& e) {
    fail("barrier (" + what + ")", first_line(e));
  }
}

std::uint32_t DistContext::check_replicas(torch::nn::Module& module) {
  if (!active()) return 0;
  std::uint32_t crc = 0;
  for (const torch::Tensor& p : module.parameters()) {
    const torch::Tensor c = p.detach().to(torch::kCPU).contiguous();
    crc = data::crc32(c.data_ptr(), std::size_t(c.numel()) * c.element_size(), crc);
  }
  const std::vector<std::string> all =
      all_gather(std::string(reinterpret_cast<const char*>(&crc), sizeof crc));
  for (int r = 0; r < world_size(); ++r)
    if (all[std::size_t(r)] != all[0])
      fail("checking the replicas", "rank " + std::to_string(r) +
                                        "'s parameters differ from rank 0's (a bug: the "
                                        "replicas must stay identical)");
  return crc;
}

void DistContext::broadcast(torch::nn::Module& module, bool parameters, bool buffers) {
  if (!active()) return;
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> tensors;
  if (parameters)
    for (const torch::Tensor& p : module.parameters()) tensors.push_back(p);
  if (buffers)
    for (const torch::Tensor& b : module.buffers()) tensors.push_back(b);
  // One flat tensor per dtype: a few large messages instead of hundreds of small ones.
  std::map<c10::ScalarType, std::vector<torch::Tensor>> by_type;
  for (const torch::Tensor& t : tensors)
    if (t.defined() && t.numel() > 0) by_type[t.scalar_type()].push_back(t);
  for (auto& [type, group] : by_type) {
    std::vector<torch::Tensor> flat_parts;
    for (const torch::Tensor& t : group) flat_parts.push_back(t.reshape(-1));
    std::vector<torch::Tensor> flat{torch::cat(flat_parts)};
    try {
      group_->pg->broadcast(flat)->wait();
    } catch (const std::exception& e) {
      fail("broadcast from rank 0", first_line(e));
    }
    std::int64_t offset = 0;
    for (torch::Tensor& t : group) {
      t.copy_(flat[0].narrow(0, offset, t.numel()).view_as(t));
      offset += t.numel();
    }
  }
}

// ---- Gradient reducer --------------------------------------------------------------------

GradientReducer::GradientReducer(DistContext& dist, std::vector<torch::Tensor> parameters)
    : dist_(dist) {
  for (const torch::Tensor& p : parameters)
    if (p.requires_grad()) params_.push_back(p);
  // Backward produces the last layers' gradients first: bucket in reverse order (DDP).
  std::reverse(params_.begin(), params_.end());
  const double limit = dist.config().bucket_mb * 1024.0 * 1024.0;
  where_.resize(params_.size());
  double bytes = 0;
  for (std::size_t i = 0; i < params_.size(); ++i) {
    const torch::Tensor& p = params_[i];
    const bool fresh = buckets_.empty() || bytes >= limit ||
                       buckets_.back().flat.scalar_type() != p.scalar_type() ||
                       buckets_.back().flat.device() != p.device();
    if (fresh) {
      buckets_.emplace_back();
      buckets_.back().flat = torch::empty({0}, p.options());
      bytes = 0;
    }
    Bucket& b = buckets_.back();
    const std::int64_t offset =
        b.offsets.empty() ? 0 : b.offsets.back() + params_[b.params.back()].numel();
    where_[i] = {buckets_.size() - 1, b.params.size()};
    b.params.push_back(i);
    b.offsets.push_back(offset);
    bytes += double(p.numel() * std::int64_t(p.element_size()));
  }
  for (Bucket& b : buckets_) {
    const std::int64_t n = b.offsets.back() + params_[b.params.back()].numel();
    b.flat = torch::zeros({n}, params_[b.params.front()].options().requires_grad(false));
    filled_.emplace_back(b.params.size(), false);
  }
  if (dist.config().overlap)
    for (std::size_t i = 0; i < params_.size(); ++i)
      hooks_.push_back(
          params_[i].register_hook([this, i](const torch::Tensor& grad) { on_grad(i, grad); }));
}

GradientReducer::~GradientReducer() {
  for (std::size_t i = 0; i < hooks_.size(); ++i) params_[i].remove_hook(hooks_[i]);
}

void GradientReducer::prepare() {
  for (std::size_t b = 0; b < buckets_.size(); ++b) {
    std::fill(filled_[b].begin(), filled_[b].end(), false);
    buckets_[b].ready = 0;
    buckets_[b].pending.reset();
  }
  next_launch_ = 0;
  armed_ = true;
}

void GradientReducer::on_grad(std::size_t param, const torch::Tensor& grad) {
  if (!armed_) return;
  torch::NoGradGuard no_grad;
  const auto [b, slot] = where_[param];
  Bucket& bucket = buckets_[b];
  torch::Tensor dst = bucket.flat.narrow(0, bucket.offsets[slot], grad.numel());
  if (filled_[b][slot]) {
    dst.add_(grad.reshape(-1));
    return;
  }
  dst.copy_(grad.reshape(-1));
  filled_[b][slot] = true;
  if (++bucket.ready == bucket.params.size()) launch_ready();
}

void GradientReducer::launch_ready() {
  while (next_launch_ < buckets_.size() &&
         buckets_[next_launch_].ready == buckets_[next_launch_].params.size()) {
    Bucket& b = buckets_[next_launch_++];
    b.pending = dist_.all_reduce_async(b.flat);
  }
}

void GradientReducer::finish() {
  const auto t0 = std::chrono::steady_clock::now();
  armed_ = false;
  torch::NoGradGuard no_grad;
  for (std::size_t bi = next_launch_; bi < buckets_.size(); ++bi) {
    Bucket& b = buckets_[bi];
    for (std::size_t s = 0; s < b.params.size(); ++s) {
      if (filled_[bi][s]) continue;
      const torch::Tensor& p = params_[b.params[s]];
      torch::Tensor dst = b.flat.narrow(0, b.offsets[s], p.numel());
      if (p.grad().defined())
        dst.copy_(p.grad().reshape(-1));
      else
        dst.zero_();
      filled_[bi][s] = true;
    }
    b.ready = b.params.size();
  }
  launch_ready();
  for (Bucket& b : buckets_) {
    dist_.wait(*b.pending, "gradient all-reduce");
    b.pending.reset();
    b.flat.div_(dist_.world_size());
    for (std::size_t s = 0; s < b.params.size(); ++s) {
      torch::Tensor& p = params_[b.params[s]];
      const torch::Tensor avg = b.flat.narrow(0, b.offsets[s], p.numel()).view_as(p);
      if (p.grad().defined())
        p.mutable_grad().copy_(avg);
      else
        p.mutable_grad() = avg.clone();
    }
  }
  last_finish_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace airtrack::train
