#include "train/detect_job.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <sstream>
#include <vector>

#include <unistd.h>

#include <spdlog/spdlog.h>
#include <torch/torch.h>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "data/hard_negative_bank.hpp"
#include "data/split.hpp"
#include "models/inference.hpp"
#include "models/input.hpp"
#include "pipeline/aligned_pairs.hpp"
#include "pipeline/alignment.hpp"
#include "train/detect_miner.hpp"
#include "train/detect_source.hpp"
#include "train/distributed.hpp"
#include "train/loader.hpp"

namespace airtrack::train {

namespace {

using data::CropKind;

constexpr const char* kBankFile = "hard_negatives.bank";

double mean_of(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? std::nan("") : s / double(v.size());
}

class DetectTask : public Task {
 public:
  DetectTask(const recipe::DetectConfig& config, const data::Dataset& train,
             const data::Dataset& val, const std::filesystem::path& out, c10::Device device,
             std::shared_ptr<DistContext> dist)
      : config_(config),
        aligner_(pipeline::make_aligner(config.alignment, device)),
        train_(train, config, aligner_.get()),
        val_(val, config, aligner_.get()),
        device_(device),
        dist_(dist),
        shard_(batch_shard(config.batch_size, *dist_, "batch_size")),
        miner_(config, train_, out / kBankFile, dist) {
    if (train_.empty()) input_error("train detect: the train split has no (t-1, t) frame pairs");
    torch::manual_seed(std::uint64_t(config.seed));
    model_ = models::Detector(config.model);
    model_->to(device_);
    if (!val_.empty()) build_val();
  }

  ~DetectTask() override {
    miner_.stop();  // a loader thread may be waiting for mining that will not come
    prefetch_.reset();
  }

  std::shared_ptr<torch::nn::Module> model() override { return model_.ptr(); }
  std::int64_t batch_size() const override { return config_.batch_size; }
  std::string best_metric() const override { return "loss"; }
  double data_wait_seconds() const override {
    return prefetch_ ? prefetch_->last_wait_seconds() : 0.0;
  }

  std::int64_t skipped_frames() const override {
    return train_.skipped_frames() + val_.skipped_frames();
  }

  Json state() const override { return miner_.state(); }
  void restore(const Json& s) override { miner_.restore(s); }

  std::map<std::string, torch::Tensor> losses(std::int64_t step) override {
    if (!prefetch_ || step != prefetch_->next()) {
      prefetch_.reset();
      miner_.mined_through(step - 1);
      prefetch_ = std::make_unique<Prefetcher<DetBatch>>(
          [this](std::int64_t s) { return train_.batch(s, miner_.eligible(s), shard_); },
          config_.data.loader_threads, config_.data.prefetch_batches, step, config_.trainer.steps);
    }
    if (step % config_.trainer.steps_per_epoch == 0 && config_.crops.hard_negative > 0 &&
        miner_.eligible_count(step) == 0)
      spdlog::info(
          "epoch at step {}: the hard-negative bank has no entries from earlier epochs; "
          "its {:.0f}% share of each batch goes to random crops",
          step, 100 * config_.crops.hard_negative);
    const DetBatch b = prefetch_->take(step);  // this rank's shard of the step's batch
    const models::DetectorOutput out = models::to_float(model_->forward(b.input.to(device_)));
    const losses::DetLoss l =
        losses::detection_loss(out.heatmap, out.size, out.offset, out.track, out.log_distance,
                               to_device(b.targets, device_), config_.loss);
    if (config_.mining.enabled) miner_.mine(out, b, step);
    miner_.mined_through(step);
    return {{"loss", l.total},    {"heatmap", l.heatmap}, {"size", l.size},
            {"offset", l.offset}, {"track", l.track},     {"distance", l.distance}};
  }

  std::map<std::string, double> evaluate() override {
    // Distributed: rank r takes the chunks and frames k with k % world == r, and the sums are
    // reduced, so the metrics are those of the single process.
    const std::size_t world = std::size_t(dist_->world_size()), rank = std::size_t(dist_->rank());
    std::map<std::string, double> m;
    if (!val_crops_.empty()) {
      std::map<std::string, std::vector<double>> terms;
      const std::size_t bs = std::size_t(config_.batch_size);
      for (std::size_t i = rank * bs; i < val_crops_.size(); i += bs * world) {
        std::vector<DetSample> chunk(
            val_crops_.begin() + long(i),
            val_crops_.begin() + long(std::min(val_crops_.size(), i + bs)));
        const DetBatch b = collate(chunk);
        const models::DetectorOutput out = models::to_float(model_->forward(b.input.to(device_)));
        const losses::DetLoss l =
            losses::detection_loss(out.heatmap, out.size, out.offset, out.track, out.log_distance,
                                   to_device(b.targets, device_), config_.loss);
        const std::vector<std::pair<const char*, const torch::Tensor*>> named = {
            {"loss", &l.total},    {"heatmap", &l.heatmap}, {"size", &l.size},
            {"offset", &l.offset}, {"track", &l.track},     {"distance", &l.distance}};
        for (const auto& [k, t] : named) terms[k].push_back(t->item<double>());
      }
      if (dist_->active()) {
        // Sums of chunk means and the number of chunks, over the ranks.
        std::vector<double> sums;
        const std::size_t chunks = (val_crops_.size() + bs - 1) / bs;
        for (const char* k : {"loss", "heatmap", "size", "offset", "track", "distance"}) {
          double x = 0;
          for (double v : terms[k]) x += v;
          sums.push_back(x);
        }
        sums = dist_->sum(sums);
        std::size_t i = 0;
        for (const char* k : {"loss", "heatmap", "size", "offset", "track", "distance"})
          m[k] = sums[i++] / double(chunks);
      } else {
        for (const auto& [k, v] : terms) m[k] = mean_of(v);
      }
    }
    if (!val_frames_.empty()) {
      eval::DetectionCounter counter(config_.validation.metrics);
      std::vector<int> mine;  // this rank's share of the validation frames
      for (std::size_t i = rank; i < val_frames_.size(); i += world) mine.push_back(val_frames_[i]);
      pipeline::detect_full_frames(
          val_.aligned(), mine,
          [&](const torch::Tensor& x) {
            return models::decode(model_->forward(x.to(device_)), config_.validation.decode)[0];
          },
          [&](const pipeline::AlignedFrame&, const std::vector<Detection>& dets,
              const std::vector<data::Object>& objects) { counter.add_frame(dets, objects); });
      eval::DetectionMetrics d = counter.metrics();
      if (dist_->active()) {  // the counts over the ranks, the ratios as eval/ computes them
        const std::vector<double> c =
            dist_->sum({double(d.true_positives), double(d.false_positives),
                        double(d.matched_truth), double(d.truth), double(d.frames)});
        auto ratio = [](double a, double b) { return b > 0 ? a / b : std::nan(""); };
        d.precision = ratio(c[0], c[0] + c[1]);
        d.recall = ratio(c[2], c[3]);
        d.fppi = ratio(c[1], c[4]);
        d.frames = std::int64_t(c[4]);
      }
      m["precision"] = d.precision;
      m["recall"] = d.recall;
      m["fppi"] = d.fppi;
      m["val_frames"] = double(d.frames);
    }
    m["bank_size"] = double(miner_.bank_size());
    return m;
  }

  HardNegativeMiner& miner() { return miner_; }

 private:
  void build_val() {
    std::mt19937_64 rng = step_rng(config_.seed, -1, 1);
    for (int i = 0; i < config_.data.val_crops; ++i)
      val_crops_.push_back(val_.draw(
          i % 2 == 0 && val_.has_positives() ? CropKind::kPositive : CropKind::kRandom, {}, rng));
    val_frames_ = pipeline::evenly_spaced(
        val_.num_pairs(),
        std::min<std::size_t>(std::size_t(config_.data.val_frames), val_.num_pairs()));
  }

  const recipe::DetectConfig& config_;
  std::unique_ptr<pipeline::Aligner> aligner_;
  DetSource train_, val_;
  c10::Device device_;
  std::shared_ptr<DistContext> dist_;
  Shard shard_;
  HardNegativeMiner miner_;  ///< before prefetch_: the loader threads wait on it
  models::Detector model_{nullptr};
  std::unique_ptr<Prefetcher<DetBatch>> prefetch_;
  std::vector<DetSample> val_crops_;
  std::vector<int> val_frames_;
};

}  // namespace

DetectTrainSummary train_detect(const recipe::DetectConfig& config,
                                const std::filesystem::path& data_root,
                                const std::filesystem::path& out, bool resume,
                                const std::optional<std::filesystem::path>& init,
                                c10::Device device,
                                const std::optional<std::filesystem::path>& mined_bank) {
  validate(config);
  const auto t0 = std::chrono::steady_clock::now();
  const std::shared_ptr<DistContext> dist =
      DistContext::from_environment(config.trainer.distributed);
  const RunData d =
      open_run(out, resume, bool(init), data_root, config.reader, config.split(), dist.get());
  const data::Dataset &train = d.train, &val = d.val;
  spdlog::info(
      "train detect: {} train flights ({} frames), {} val flights; alignment {}; device {}",
      train.flights.size(), train.num_frames(), val.flights.size(), config.alignment.mode,
      device.str());

  DetectTask task(config, train, val, out, device, dist);
  if (mined_bank) task.miner().use_mined(*mined_bank);
  const TrainOutcome o = run_training(config, task, out, dist, resume, init);
  DetectTrainSummary s;
  s.steps = o.steps;
  s.final_loss = o.final_loss;
  s.best_val = o.best_val;
  s.bank_size = task.miner().bank_size();
  s.mined_size = task.miner().mined_size();
  s.skipped_frames = task.skipped_frames();
  for (const auto& [k, v] : o.last_val) s.last_val[k] = v;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return s;
}

std::string format_summary(const DetectTrainSummary& s) {
  std::ostringstream o;
  o << "train detect: " << s.steps << " steps in " << s.seconds << " s, final loss " << s.final_loss
    << ", best val loss " << s.best_val << ", " << s.bank_size << " hard negatives banked";
  if (s.mined_size) o << " (+" << s.mined_size << " from --bank)";
  if (s.skipped_frames) o << ", " << s.skipped_frames << " unreadable frame(s) skipped";
  for (const char* k : {"precision", "recall", "fppi"})
    if (s.last_val.contains(k)) o << ", val " << k << " " << s.last_val[k].dump();
  return o.str();
}

LoaderProbe probe_detect_loader(const recipe::DetectConfig& config,
                                const std::filesystem::path& data_root, std::int64_t steps,
                                bool keep_batches, c10::Device device) {
  validate(config);
  if (steps < 1)
    usage_error("probe_detect_loader: steps must be >= 1, got " + std::to_string(steps));
  const data::Dataset train = data::select_split(data::read_aot(data_root, config.reader), "train",
                                                 config.split(), data_root.string());
  const std::unique_ptr<pipeline::Aligner> aligner =
      pipeline::make_aligner(config.alignment, device);
  DetSource source(train, config, aligner.get());
  if (source.empty())
    input_error(data_root.string() + ": the train split has no (t-1, t) frame pairs");
  const Shard all{0, config.batch_size};
  const std::vector<data::MinedDetection> no_bank;
  LoaderProbe r;
  const auto t0 = std::chrono::steady_clock::now();
  {
    Prefetcher<DetBatch> prefetch([&](std::int64_t s) { return source.batch(s, no_bank, all); },
                                  config.data.loader_threads, config.data.prefetch_batches, 0,
                                  steps);
    for (std::int64_t s = 0; s < steps; ++s) {
      const DetBatch b = prefetch.take(s);
      r.samples += b.input.size(0);
      if (keep_batches) {
        r.inputs.push_back(b.input);
        r.heatmaps.push_back(b.targets.heatmap);
      }
    }
  }
  r.steps = steps;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.samples_per_s = r.seconds > 0 ? double(r.samples) / r.seconds : 0.0;
  return r;
}

}  // namespace airtrack::train
