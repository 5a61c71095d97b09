#pragma once
// The data-loading pieces shared by the training jobs: a decoded-frame cache and a prefetcher
// whose worker threads prepare the batches of the coming steps (decode PNGs, align, crop, render
// targets) while the network trains, so the cores are busy with the network, not with data.
//
// Batches are a pure function of the step (each job seeds its sampling by (seed, step)), so a
// resumed run sees exactly the batches an uninterrupted one would, whatever the thread timing.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <torch/types.h>
#include <opencv2/core.hpp>

#include "data/aot.hpp"
#include "data/dataset.hpp"
#include "data/image.hpp"
#include "data/split.hpp"

namespace airtrack::train {

class DistContext;

/// The data of a training run, split by flight (data/split.hpp).
struct RunData {
  data::Dataset all, train, val;
};

/// The common start of every training job: checks the run folder (`resume` needs
/// `checkpoints/last.pt`; otherwise `out` must be new or empty), reads the dataset BEFORE making
/// the folder (so a bad --data leaves nothing behind), makes it, adds `log.txt`, and splits the
/// flights. `init` and `resume` exclude each other (a usage Error). With `dist`, rank 0 alone
/// checks that a new `out` is empty and makes the folder and its log; every rank reads the data
/// and they meet at a barrier before going on. The split is data::held_out_flights (a config
/// Error, before anything is made, for a val_fraction that holds out no flight); with
/// val_fraction 0, `val` is empty and the run does not validate.
RunData open_run(const std::filesystem::path& out, bool resume, bool init,
                 const std::filesystem::path& data_root, const data::ReaderConfig& reader,
                 const data::SplitParams& split, DistContext* dist = nullptr);

/// The checks of open_run on the run folder alone, for jobs whose data is not an AOT dataset
/// (`train classify` reads a bank): `init` and `resume` exclude each other, `resume` needs
/// `checkpoints/last.pt`, otherwise `out` must be new or empty. Usage Errors.
/// With `dist`, only rank 0 checks that a new `out` is empty (the others would see its folder).
void check_run_folder(const std::filesystem::path& out, bool resume, bool init,
                      const DistContext* dist = nullptr);
/// Makes the run folder (unless resuming) and adds `log.txt`; after the data was read. With
/// `dist`: rank 0 only, then a barrier of all ranks.
void make_run_folder(const std::filesystem::path& out, bool resume, DistContext* dist = nullptr);

/// A generator seeded by (seed, step, stream): the randomness of one step's batch.
std::mt19937_64 step_rng(std::int64_t seed, std::int64_t step, std::int64_t stream);

/// Worker threads preparing the batches of steps first, first + 1, ..., end - 1 in order; thread
/// k of n prepares the steps with step % n == k, at most `ahead` steps before the consumer. An
/// exception in `make` is rethrown by `take` of that step.
template <class Batch>
class Prefetcher {
 public:
  using Make = std::function<Batch(std::int64_t step)>;

  Prefetcher(Make make, int threads, int ahead, std::int64_t first, std::int64_t end)
      : make_(std::move(make)), ahead_(ahead), next_(first), end_(end) {
    for (int k = 0; k < threads; ++k)
      threads_.emplace_back([this, k, threads, first] { work(k, threads, first); });
  }

  ~Prefetcher() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& t : threads_) t.join();
  }

  /// The batch of `step`, which must be the next one. Blocks until a worker has made it; how
  /// long is last_wait_seconds().
  Batch take(std::int64_t step) {
    const auto t0 = std::chrono::steady_clock::now();
    std::unique_lock<std::mutex> lock(mutex_);
    if (step != next_ || step >= end_)
      throw std::logic_error("Prefetcher: steps must be taken in order, before the end");
    cv_.wait(lock, [&] { return ready_.count(step) > 0; });
    last_wait_s_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    auto [batch, error] = std::move(ready_[step]);
    ready_.erase(step);
    ++next_;
    cv_.notify_all();
    if (error) std::rethrow_exception(error);
    return std::move(batch);
  }

  std::int64_t next() const { return next_; }
  /// Seconds the last take() waited for its batch: the time the training step starved.
  double last_wait_seconds() const { return last_wait_s_; }

 private:
  void work(int k, int n, std::int64_t first) {
    // The loader threads are the data parallelism; OpenCV's own worker threads inside a warp or
    // a decode would only compete with the training step for the cores (PyTorch's DataLoader
    // workers run cv2 single-threaded for the same reason).
    cv::setNumThreads(1);
    // Thread k's first step is the first s >= first with s % n == k.
    for (std::int64_t s = first + ((k - first % n) % n + n) % n; s < end_; s += n) {
      {
        std::unique_lock<std::mutex> lock(mutex_);
        cv_.wait(lock, [&] { return stop_ || s < next_ + ahead_; });
        if (stop_) return;
      }
      Batch b;
      std::exception_ptr error;
      try {
        b = make_(s);
      } catch (...) {
        error = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(mutex_);
      ready_.emplace(s, std::make_pair(std::move(b), error));
      cv_.notify_all();
      if (error) return;
    }
  }

  Make make_;
  int ahead_;
  std::int64_t next_, end_;
  double last_wait_s_ = 0;
  std::vector<std::thread> threads_;
  std::map<std::int64_t, std::pair<Batch, std::exception_ptr>> ready_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
};

}  // namespace airtrack::train
