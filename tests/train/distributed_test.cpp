// Data-parallel training over c10d (train/distributed.hpp): launch variables, shards, and real
// 2-rank Gloo runs on 127.0.0.1. The ranks are this test binary started again as workers
// (AIRTRACK_DIST_TEST_WORKER names the worker's folder; see `worker_main`), so a rank can be
// killed or stopped mid-run.

#include <csignal>
#include <cstdlib>
#include <fstream>
#include <random>
#include <thread>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "train/detect_job.hpp"
#include "train/distributed.hpp"
#include "train/loader.hpp"
#include "train/trainer.hpp"

namespace airtrack::train {
namespace {

namespace fs = std::filesystem;
constexpr std::int64_t kGlobalBatch = 8;

/// A small BN-free regression (4 -> 8 -> tanh -> 1, MSE) whose batch of step s is drawn from
/// step_rng(3, s, 0); this rank trains on its shard of it.
class ToyTask : public Task {
 public:
  ToyTask(Shard shard, fs::path marker = {}, int slow_ms = 0)
      : shard_(shard), marker_(std::move(marker)), slow_ms_(slow_ms) {
    torch::manual_seed(7);
    net_ = torch::nn::Sequential(
        torch::nn::Linear(4, 8),
        torch::nn::Functional([](const torch::Tensor& x) { return torch::tanh(x); }),
        torch::nn::Linear(8, 1));
  }
  std::shared_ptr<torch::nn::Module> model() override { return net_.ptr(); }
  std::int64_t batch_size() const override { return kGlobalBatch; }

  std::map<std::string, torch::Tensor> losses(std::int64_t step) override {
    if (!marker_.empty()) write_file_atomic(marker_, std::to_string(step));
    if (slow_ms_) std::this_thread::sleep_for(std::chrono::milliseconds(slow_ms_));
    auto [x, y] = data(step_rng(3, step, 0), kGlobalBatch);
    x = x.narrow(0, shard_.begin, shard_.size());
    y = y.narrow(0, shard_.begin, shard_.size());
    return {{"loss", torch::mse_loss(net_->forward(x), y)}};
  }
  std::map<std::string, double> evaluate() override {
    auto [x, y] = data(step_rng(3, -1, 1), 16);
    return {{"loss", torch::mse_loss(net_->forward(x), y).item<double>()}};
  }

 private:
  static std::pair<torch::Tensor, torch::Tensor> data(std::mt19937_64 rng, std::int64_t n) {
    std::normal_distribution<float> normal;
    torch::Tensor x = torch::empty({n, 4});
    for (std::int64_t i = 0; i < x.numel(); ++i) x.data_ptr<float>()[i] = normal(rng);
    return {x, torch::sin(x).sum(1, true)};
  }
  Shard shard_;
  fs::path marker_;
  int slow_ms_;
  torch::nn::Sequential net_{nullptr};
};

recipe::TrainerConfig toy_config(std::int64_t steps, const recipe::DistributedConfig& d = {}) {
  recipe::TrainerConfig c;
  c.steps = steps;
  c.steps_per_epoch = 2;
  c.log_every = 1;
  c.progress = false;
  c.optimizer.lr = 0.1;
  c.optimizer.grad_clip_norm = 0.5;  // clipping acts on the averaged gradient
  c.schedule.cycle_steps = 4;  // the LR of a step does not depend on the run's length (resume)
  c.precision = "fp32";        // 2e-5 equivalence: bf16 rounds the two summation orders apart
  c.distributed = d;
  return c;
}

std::vector<float> flat_weights(torch::nn::Module& m) {
  std::vector<float> w;
  for (const torch::Tensor& p : m.parameters()) {
    const torch::Tensor c = p.detach().contiguous();
    w.insert(w.end(), c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
  }
  return w;
}

std::string join(const std::vector<float>& w) {
  std::ostringstream s;
  s.precision(9);
  for (float x : w) s << x << "\n";
  return s.str();
}

std::vector<float> read_weights(const fs::path& f) {
  std::ifstream in(f);
  std::vector<float> w;
  for (float x; in >> x;) w.push_back(x);
  return w;
}

// ---- The worker: this binary started with AIRTRACK_DIST_TEST_WORKER=<folder> ------------------

int worker_main(const fs::path& dir) {
  try {
    torch::set_num_threads(1);
    const Json j = Json::parse(read_file(dir / "worker.json"));
    recipe::DistributedConfig d;
    d.timeout_s = j.at("timeout_s").get<double>();
    d.overlap = j.at("overlap").get<bool>();
    d.bucket_mb = j.at("bucket_mb").get<double>();
    const auto dist = DistContext::from_environment(d);
    const fs::path run = j.at("run").get<std::string>();
    const fs::path marker = dist->rank() == 1 ? dir / "rank1.step" : fs::path();
    ToyTask task(batch_shard(kGlobalBatch, *dist, "batch"), marker, j.at("slow_ms").get<int>());
    Trainer trainer(toy_config(j.at("steps").get<std::int64_t>(), d), task, run, "toy", 1,
                    Json{{"toy", 1}}, dist);
    if (j.at("resume").get<bool>()) trainer.resume();
    trainer.train();
    write_file_atomic(dir / ("weights" + std::to_string(dist->rank()) + ".txt"),
                      join(flat_weights(*task.model())));
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "airtrack: error: %s\n", e.what());
    return 1;
  }
}

const bool kIsWorker = [] {
  const char* dir = std::getenv("AIRTRACK_DIST_TEST_WORKER");
  if (dir && *dir) {
    const int rc = worker_main(dir);
    std::fflush(stdout);
    std::fflush(stderr);
    std::_Exit(rc);
  }
  return false;
}();

// ---- The parent's side ----------------------------------------------------------------------

int free_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(s);
  return ntohs(a.sin_port);
}

struct Worker {
  pid_t pid = -1;
  int status = -1;
  double seconds = 0;  ///< from start until it exited
};

/// Starts rank `rank` of 2 on `port`, its output in dir/rank<r>.log.
pid_t spawn(const fs::path& dir, int rank, int port) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::setenv("AIRTRACK_DIST_TEST_WORKER", dir.c_str(), 1);
    ::setenv("RANK", std::to_string(rank).c_str(), 1);
    ::setenv("LOCAL_RANK", std::to_string(rank).c_str(), 1);
    ::setenv("WORLD_SIZE", "2", 1);
    ::setenv("MASTER_ADDR", "127.0.0.1", 1);
    ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
    const std::string log = (dir / ("rank" + std::to_string(rank) + ".log")).string();
    std::FILE* f = std::freopen(log.c_str(), "w", stderr);
    (void)f;
    ::dup2(::fileno(stderr), ::fileno(stdout));
    char exe[] = "/proc/self/exe";
    char* argv[] = {exe, nullptr};
    ::execv(exe, argv);
    std::_Exit(127);
  }
  return pid;
}

/// Waits for `pid` at most `limit_s`; kills it (and fails the test) past that.
int wait_for(pid_t pid, double limit_s, double* seconds = nullptr) {
  const auto t0 = std::chrono::steady_clock::now();
  for (;;) {
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid) {
      if (seconds)
        *seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      return status;
    }
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > limit_s) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      ADD_FAILURE() << "worker " << pid << " still running after " << limit_s << " s";
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

std::string log_of(const fs::path& dir, int rank) {
  const fs::path f = dir / ("rank" + std::to_string(rank) + ".log");
  return fs::exists(f) ? read_file(f) : "";
}

class Distributed : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("airtrack_dist_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  void write_job(Json j) {
    Json base{{"timeout_s", 20.0},
              {"overlap", true},
              {"bucket_mb", 25.0},
              {"steps", 6},
              {"resume", false},
              {"slow_ms", 0},
              {"run", (dir_ / "run").string()}};
    base.update(j);
    write_file_atomic(dir_ / "worker.json", base.dump());
  }

  /// Runs both ranks to the end; true when both exited 0.
  bool run_two(double limit_s = 60) {
    const int port = free_port();
    const pid_t a = spawn(dir_, 0, port), b = spawn(dir_, 1, port);
    const int sa = wait_for(a, limit_s), sb = wait_for(b, limit_s);
    const bool ok = WIFEXITED(sa) && WEXITSTATUS(sa) == 0 && WIFEXITED(sb) && WEXITSTATUS(sb) == 0;
    if (!ok) ADD_FAILURE() << "rank 0:\n" << log_of(dir_, 0) << "\nrank 1:\n" << log_of(dir_, 1);
    return ok;
  }

  /// Starts both ranks and returns their pids once rank 1 has begun step `step` (both -1, the
  /// ranks killed, when it did not within 60 s).
  std::pair<pid_t, pid_t> start_and_wait_for_step(std::int64_t step) {
    const int port = free_port();
    const pid_t a = spawn(dir_, 0, port), b = spawn(dir_, 1, port);
    const auto t0 = std::chrono::steady_clock::now();
    const fs::path marker = dir_ / "rank1.step";
    while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60)) {
      if (fs::exists(marker) && std::stoll("0" + read_file(marker)) >= step) return {a, b};
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    for (const pid_t p : {a, b}) {
      ::kill(p, SIGKILL);
      ::waitpid(p, nullptr, 0);
    }
    return {-1, -1};
  }

  /// The weights of one process trained for `steps` on the whole global batches.
  std::vector<float> single_process(std::int64_t steps) {
    ToyTask task(shard_of(kGlobalBatch, 0, 1));
    Trainer trainer(toy_config(steps), task, dir_ / "single", "toy", 1, Json{{"toy", 1}});
    trainer.train();
    return flat_weights(*task.model());
  }

  void expect_equivalent(std::int64_t steps) {
    const std::vector<float> w0 = read_weights(dir_ / "weights0.txt");
    const std::vector<float> w1 = read_weights(dir_ / "weights1.txt");
    const std::vector<float> ref = single_process(steps);
    ASSERT_EQ(w0.size(), ref.size());
    EXPECT_EQ(w0, w1) << "the replicas differ";
    for (std::size_t i = 0; i < ref.size(); ++i) EXPECT_NEAR(w0[i], ref[i], 2e-5) << i;
    // The weights moved: the comparison is not between two untrained models.
    ToyTask fresh(shard_of(kGlobalBatch, 0, 1));
    EXPECT_GT(std::abs(flat_weights(*fresh.model())[0] - ref[0]) +
                  std::abs(flat_weights(*fresh.model())[5] - ref[5]),
              1e-4);
  }

  fs::path dir_;
};

// ---- Launch variables and shards ---------------------------------------------------------------

DistEnv env_of(const std::map<std::string, std::string>& vars) {
  return DistEnv::from([&](const char* name) -> const char* {
    const auto it = vars.find(name);
    return it == vars.end() ? nullptr : it->second.c_str();
  });
}

TEST(DistEnv, TorchrunVariables) {
  const DistEnv e = env_of({{"RANK", "3"},
                            {"WORLD_SIZE", "4"},
                            {"LOCAL_RANK", "1"},
                            {"MASTER_ADDR", "10.0.0.2"},
                            {"MASTER_PORT", "29411"}});
  EXPECT_EQ(e.launcher, "torchrun");
  EXPECT_EQ(e.rank, 3);
  EXPECT_EQ(e.world_size, 4);
  EXPECT_EQ(e.local_rank, 1);
  EXPECT_EQ(e.master_addr, "10.0.0.2");
  EXPECT_EQ(e.master_port, 29411);
}

TEST(DistEnv, TorchrunAgentStore) {
  const DistEnv e = env_of({{"RANK", "1"},
                            {"WORLD_SIZE", "2"},
                            {"TORCHELASTIC_USE_AGENT_STORE", "True"},
                            {"TORCHELASTIC_RESTART_COUNT", "2"}});
  EXPECT_TRUE(e.agent_store);
  EXPECT_EQ(e.restart_count, 2);
  EXPECT_FALSE(env_of({{"RANK", "1"}, {"WORLD_SIZE", "2"}}).agent_store);
}

TEST(DistEnv, SlurmFallbackAndNone) {
  const DistEnv s = env_of({{"SLURM_STEP_ID", "0"},
                            {"SLURM_PROCID", "5"},
                            {"SLURM_NTASKS", "8"},
                            {"SLURM_LOCALID", "1"},
                            {"SLURM_NODELIST", "gpu[07-10,12]"}});
  EXPECT_EQ(s.launcher, "slurm");
  EXPECT_EQ(s.rank, 5);
  EXPECT_EQ(s.world_size, 8);
  EXPECT_EQ(s.local_rank, 1);
  EXPECT_EQ(s.master_addr, "gpu07");
  EXPECT_EQ(s.master_port, 29500);
  // An sbatch script's own shell (no srun step) is one process, as is no launcher at all.
  EXPECT_EQ(env_of({{"SLURM_PROCID", "0"}, {"SLURM_NTASKS", "8"}}).world_size, 1);
  const DistEnv none = env_of({});
  EXPECT_EQ(none.launcher, "none");
  EXPECT_EQ(none.world_size, 1);
  EXPECT_EQ(env_of({{"RANK", "0"}, {"WORLD_SIZE", "1"}}).launcher, "none");
}

TEST(DistEnv, BadValuesAreUsageErrors) {
  EXPECT_THROW(env_of({{"RANK", "2"}, {"WORLD_SIZE", "2"}}), Error);
  EXPECT_THROW(env_of({{"RANK", "x"}, {"WORLD_SIZE", "2"}}), Error);
  EXPECT_THROW(env_of({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_PORT", "70000"}}), Error);
}

TEST(DistEnv, FirstSlurmHost) {
  EXPECT_EQ(first_slurm_host("node[03-05,9]"), "node03");
  EXPECT_EQ(first_slurm_host("a,b[1-2]"), "a");
  EXPECT_EQ(first_slurm_host("solo"), "solo");
  EXPECT_EQ(first_slurm_host("n[7]"), "n7");
}

TEST(Shard, ContiguousInRankOrderAndEven) {
  EXPECT_EQ(shard_of(8, 0, 2).begin, 0);
  EXPECT_EQ(shard_of(8, 0, 2).end, 4);
  EXPECT_EQ(shard_of(8, 1, 2).begin, 4);
  EXPECT_EQ(shard_of(8, 1, 2).end, 8);
  EXPECT_EQ(shard_of(7, 2, 3).size(), 3);
  const DistContext single;
  EXPECT_EQ(batch_shard(5, single, "batch_size").size(), 5);
}

TEST(DistContext, SingleProcessCollectivesAreIdentities) {
  DistContext single;
  EXPECT_FALSE(single.active());
  EXPECT_TRUE(single.is_main());
  EXPECT_EQ(single.sum({1.5, 2}), (std::vector<double>{1.5, 2}));
  EXPECT_EQ(single.mean({{"loss", 3.0}}).at("loss"), 3.0);
  EXPECT_EQ(single.all_gather("abc"), std::vector<std::string>{"abc"});
  single.barrier("nothing");
}

TEST(DistributedConfig, StrictWithDefaults) {
  // Every preset parses, with the defaults where it says nothing.
  for (const char* f : {"configs/detect/smoke.json", "configs/detect/default.json",
                        "configs/detect/paper_primary.json"}) {
    const recipe::DetectConfig c = config::load<recipe::DetectConfig>(fs::path(f));
    EXPECT_EQ(c.trainer.distributed.backend, "gloo") << f;
    EXPECT_EQ(c.trainer.distributed.bucket_mb, 25) << f;
  }
  const recipe::DetectConfig d = config::from_json<recipe::DetectConfig>(
      Json{{"trainer",
            {{"distributed", {{"backend", "nccl"}, {"timeout_s", 30}, {"overlap", false}}}}}},
      "t");
  EXPECT_EQ(d.trainer.distributed.backend, "nccl");
  EXPECT_EQ(d.trainer.distributed.timeout_s, 30);
  EXPECT_FALSE(d.trainer.distributed.overlap);
  for (const Json& bad : {Json{{"backend", "mpi"}}, Json{{"buckets", 1}}})
    EXPECT_THROW(
        config::from_json<recipe::DetectConfig>(Json{{"trainer", {{"distributed", bad}}}}, "t"),
        Error);
}

TEST(DistContext, NcclNeedsACudaBuild) {
  recipe::DistributedConfig c;
  c.backend = "nccl";
  DistEnv e;
  e.world_size = 2;
  EXPECT_THROW(DistContext(e, c), Error);
}

// ---- Two ranks over Gloo -----------------------------------------------------------------------

TEST_F(Distributed, TwoRanksEqualOneProcessOnTheCombinedBatch) {
  write_job({{"steps", 6}});
  ASSERT_TRUE(run_two());
  expect_equivalent(6);
  // Rank 0 alone wrote the run folder: one train line per step, one val line per epoch.
  const std::string metrics = read_file(dir_ / "run" / "metrics.jsonl");
  EXPECT_EQ(std::count(metrics.begin(), metrics.end(), '\n'), 6 + 3);
  EXPECT_NE(metrics.find("allreduce_ms"), std::string::npos);
  EXPECT_TRUE(fs::exists(dir_ / "run" / "checkpoints" / "last.pt"));
  EXPECT_TRUE(fs::exists(dir_ / "run" / "config.resolved.json"));
}

TEST_F(Distributed, WithoutOverlapAndWithManySmallBuckets) {
  write_job({{"steps", 4}, {"overlap", false}, {"bucket_mb", 0.0001}});
  ASSERT_TRUE(run_two());
  expect_equivalent(4);
  write_job(
      {{"steps", 4}, {"overlap", true}, {"bucket_mb", 0.0001}, {"run", (dir_ / "b").string()}});
  ASSERT_TRUE(run_two());
  expect_equivalent(4);
}

TEST_F(Distributed, ResumeContinuesTheRun) {
  write_job({{"steps", 4}});
  ASSERT_TRUE(run_two());
  write_job({{"steps", 8}, {"resume", true}});
  ASSERT_TRUE(run_two());
  expect_equivalent(8);
}

TEST_F(Distributed, AKilledRankMakesTheOtherFail) {
  write_job({{"steps", 100000}, {"slow_ms", 20}, {"timeout_s", 10.0}});
  const auto [a, b] = start_and_wait_for_step(3);
  ASSERT_GT(b, 0) << log_of(dir_, 0) << log_of(dir_, 1);
  ::kill(b, SIGKILL);
  ::waitpid(b, nullptr, 0);
  double seconds = 0;
  const int status = wait_for(a, 10 + 10, &seconds);
  ASSERT_TRUE(WIFEXITED(status)) << "rank 0 was killed by signal " << WTERMSIG(status) << "\n"
                                 << log_of(dir_, 0);
  EXPECT_EQ(WEXITSTATUS(status), 1);
  EXPECT_LE(seconds, 10 + 5);
  EXPECT_NE(log_of(dir_, 0).find("distributed: rank 0 of 2"), std::string::npos) << log_of(dir_, 0);
  // The checkpoint of the last epoch is intact.
  const fs::path last = models::last_checkpoint(dir_ / "run");
  if (fs::exists(last)) {
    EXPECT_EQ(models::read_checkpoint_info(last).kind, "toy");
  }
}

TEST_F(Distributed, AStalledRankTimesOut) {
  write_job({{"steps", 100000}, {"slow_ms", 20}, {"timeout_s", 3.0}});
  const auto [a, b] = start_and_wait_for_step(3);
  ASSERT_GT(b, 0) << log_of(dir_, 0) << log_of(dir_, 1);
  ::kill(b, SIGSTOP);  // alive, sockets open, silent
  double seconds = 0;
  const int status = wait_for(a, 3 + 15, &seconds);
  ::kill(b, SIGKILL);
  ::waitpid(b, nullptr, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 1);
  EXPECT_GE(seconds, 2.0);
  EXPECT_LE(seconds, 3 + 8);
  EXPECT_NE(log_of(dir_, 0).find("distributed: rank 0 of 2"), std::string::npos) << log_of(dir_, 0);
}

// ---- torchrun as the launcher ------------------------------------------------------------------

int shell(const std::string& cmd) {
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST_F(Distributed, TorchrunTrainsTheDetectorOnTwoRanks) {
  const char* bin = std::getenv("AIRTRACK_BIN");
  if (!bin || !fs::exists(bin)) GTEST_SKIP() << "AIRTRACK_BIN (build/airtrack) is not set";
  if (shell("/usr/bin/python3 -c 'import torch.distributed.run' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "no torch.distributed.run (Debian package python3-torch)";
  const fs::path data = dir_ / "data", run = dir_ / "run";
  ASSERT_EQ(shell(std::string(bin) + " generate --config configs/generate/smoke.json --out " +
                  data.string() + " >" + (dir_ / "generate.log").string() + " 2>&1"),
            0);
  auto torchrun = [&](int steps, const std::string& extra) {
    return "/usr/bin/python3 -m torch.distributed.run --no_python --nproc_per_node=2 "
           "--master_port=" +
           std::to_string(free_port()) + " --redirects 1 --tee 1 " + bin +
           " --threads 1 train detect --config configs/detect/smoke.json --data " + data.string() +
           " --out " + run.string() + " --set trainer.steps=" + std::to_string(steps) +
           " --set trainer.steps_per_epoch=3 --set trainer.log_every=1 "
           "--set trainer.distributed.timeout_s=60 " +
           extra + " >>" + (dir_ / "torchrun.log").string() + " 2>&1";
  };
  const int rc = shell(torchrun(6, ""));
  const std::string log = read_file(dir_ / "torchrun.log");
  ASSERT_EQ(rc, 0) << log;
  EXPECT_NE(log.find("distributed: rank 0 of 2"), std::string::npos) << log;
  EXPECT_NE(log.find("replicas agree after step 6"), std::string::npos) << log;
  // One run folder, written once: each step's train line once, a val line per epoch.
  const std::string metrics = read_file(run / "metrics.jsonl");
  for (int step = 1; step <= 6; ++step) {
    const std::string key = "\"split\":\"train\",\"step\":" + std::to_string(step) + ",";
    const std::size_t at = metrics.find(key);
    EXPECT_NE(at, std::string::npos) << key;
    EXPECT_EQ(metrics.find(key, at + 1), std::string::npos) << key << " twice";
  }
  EXPECT_EQ(std::count(metrics.begin(), metrics.end(), '\n'), 6 + 2);
  EXPECT_EQ(models::read_checkpoint_info(models::last_checkpoint(run)).step, 6);
  EXPECT_TRUE(fs::exists(run / "hard_negatives.bank"));
  EXPECT_TRUE(fs::exists(run / "config.resolved.json"));
  EXPECT_TRUE(fs::exists(run / "loss.png"));
  // --resume on both ranks continues the run.
  ASSERT_EQ(shell(torchrun(9, "--resume")), 0) << read_file(dir_ / "torchrun.log");
  EXPECT_EQ(models::read_checkpoint_info(models::last_checkpoint(run)).step, 9);
}

}  // namespace
}  // namespace airtrack::train
