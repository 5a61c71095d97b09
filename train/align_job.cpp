#include "train/align_job.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <random>
#include <sstream>
#include <vector>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "data/frame_cache.hpp"
#include "data/image.hpp"
#include "data/sidecar.hpp"
#include "data/split.hpp"
#include "models/inference.hpp"
#include "train/distributed.hpp"
#include "train/loader.hpp"

namespace airtrack::train {

namespace {

using data::AlignSample;

/// Tensors of a batch of samples (same patch size): input [B, 2, H, W] in [0, 1] (I_t, I_{t-1}),
/// flow [B, 2, H/32, W/32] px, valid [B, 1, H/32, W/32].
struct AlignBatch {
  torch::Tensor input, flow, valid;
};

torch::Tensor image_tensor(const cv::Mat& m) {
  CV_Assert(m.type() == CV_8UC1 && m.isContinuous());
  return torch::from_blob(const_cast<uchar*>(m.data), {m.rows, m.cols}, torch::kUInt8)
      .to(torch::kFloat)
      .div_(255.0);
}

AlignBatch to_batch(const std::vector<AlignSample>& samples) {
  std::vector<torch::Tensor> in, fl, va;
  for (const AlignSample& s : samples) {
    if (s.cur.size() != samples.front().cur.size())
      input_error("train align: frames of different sizes in one batch (" +
                  std::to_string(s.cur.cols) + "x" + std::to_string(s.cur.rows) + " and " +
                  std::to_string(samples.front().cur.cols) + "x" +
                  std::to_string(samples.front().cur.rows) + "); set sample.patch_width/height");
    in.push_back(torch::stack({image_tensor(s.cur), image_tensor(s.prev)}));
    CV_Assert(s.flow.isContinuous() && s.valid.isContinuous());
    fl.push_back(torch::from_blob(s.flow.data, {s.flow.rows, s.flow.cols, 2}, torch::kFloat)
                     .permute({2, 0, 1})
                     .clone());
    va.push_back(
        torch::from_blob(s.valid.data, {1, s.valid.rows, s.valid.cols}, torch::kFloat).clone());
  }
  return {torch::stack(in), torch::stack(fl), torch::stack(va)};
}

/// Frames and pairs of a set of flights, and the sampler drawing from them.
class AlignSource {
 public:
  AlignSource(const data::Dataset& dataset, const recipe::AlignConfig& config)
      : config_(config),
        sampler_(config.sample),
        frames_(dataset, config.reader, config.data.cache_mb) {
    for (int f = 0; f < int(dataset.flights.size()); ++f)
      for (int i = 0; i < int(dataset.flights[f].frames.size()); ++i) all_.push_back({f, i});
    data::SequenceParams seq;
    seq.max_frame_gap = config.data.max_frame_gap;
    pairs_ = data::index_pairs(dataset, {}, seq);
  }

  bool empty() const { return all_.empty(); }

  /// One sample: real with probability real_fraction (a rejected LK pair is counted and
  /// replaced by another draw, never by an identity target), else synthetic.
  AlignSample draw(std::mt19937_64& rng, data::FramePair* pair_out = nullptr) {
    std::uniform_real_distribution<double> u(0.0, 1.0);
    if (!pairs_.empty() && u(rng) < config_.sample.real_fraction) {
      for (int attempt = 0; attempt < 4; ++attempt) {
        const data::FramePair p =
            pairs_[std::uniform_int_distribution<std::size_t>(0, pairs_.size() - 1)(rng)];
        const cv::Mat prev = frames_.load(p.flight, p.prev), cur = frames_.load(p.flight, p.cur);
        if (prev.empty() || cur.empty()) continue;
        std::optional<AlignSample> s = sampler_.real(prev, cur, rng);
        if (s) {
          if (pair_out) *pair_out = p;
          return std::move(*s);
        }
      }
    }
    for (int attempt = 0; attempt < 8; ++attempt) {
      const auto [f, i] = all_[std::uniform_int_distribution<std::size_t>(0, all_.size() - 1)(rng)];
      const cv::Mat frame = frames_.load(f, i);
      if (frame.empty()) continue;
      if (pair_out) *pair_out = {f, -1, i};
      return sampler_.synthetic(frame, rng);
    }
    input_error("train align: no readable frame image after 8 attempts (all skipped)");
  }

  /// The batch of `step`: a pure function of (seed, step).
  AlignBatch batch(std::int64_t step) {
    std::mt19937_64 rng = step_rng(config_.seed, step, 0);
    std::vector<AlignSample> samples;
    for (int i = 0; i < config_.batch_size; ++i) samples.push_back(draw(rng));
    return to_batch(samples);
  }

  const data::AlignSampler& sampler() const { return sampler_; }
  const data::Dataset& dataset() const { return frames_.dataset(); }
  /// Distinct frames the reader skipped so far (reader.missing_images "skip").
  std::int64_t skipped_frames() const { return frames_.skipped(); }

 private:
  const recipe::AlignConfig& config_;
  data::AlignSampler sampler_;
  data::FrameCache frames_;
  std::vector<std::pair<int, int>> all_;
  std::vector<data::FramePair> pairs_;
};

cv::Mat flow_mat(const torch::Tensor& flow) {  // [2, h, w] -> CV_32FC2 [h, w]
  const torch::Tensor t = flow.permute({1, 2, 0}).contiguous().to(torch::kCPU, torch::kFloat);
  cv::Mat m(int(t.size(0)), int(t.size(1)), CV_32FC2);
  std::memcpy(m.data, t.data_ptr<float>(), t.numel() * sizeof(float));
  return m;
}

cv::Mat confidence_mat(const torch::Tensor& logits) {  // [1, h, w] -> CV_32FC1 [h, w]
  const torch::Tensor t = torch::sigmoid(logits[0]).contiguous().to(torch::kCPU, torch::kFloat);
  cv::Mat m(int(t.size(0)), int(t.size(1)), CV_32FC1);
  std::memcpy(m.data, t.data_ptr<float>(), t.numel() * sizeof(float));
  return m;
}

double median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/// A validation pair with its truth: the exact affine (synthetic) and, for real pairs of
/// generated data, the sidecar's homography in patch pixels.
struct ValSample {
  AlignSample sample;
  std::optional<cv::Matx33d> truth;
};

class AlignTask : public Task {
 public:
  AlignTask(const recipe::AlignConfig& config, const data::Dataset& train, const data::Dataset& val,
            c10::Device device, const DistContext& dist)
      : config_(config),
        train_(train, config),
        val_(val, config),
        device_(device),
        shard_(batch_shard(config.batch_size, dist, "batch_size")) {
    torch::manual_seed(std::uint64_t(config.seed));
    model_ = models::FlowNet(config.model);
    model_->to(device_);
    if (train_.empty()) input_error("train align: the train split has no frames");
    if (!val_.empty()) build_val();
  }

  std::shared_ptr<torch::nn::Module> model() override { return model_.ptr(); }
  std::int64_t batch_size() const override { return config_.batch_size; }
  double data_wait_seconds() const override {
    return prefetch_ ? prefetch_->last_wait_seconds() : 0.0;
  }
  std::string best_metric() const override { return "loss"; }
  std::int64_t skipped_frames() const override {
    return train_.skipped_frames() + val_.skipped_frames();
  }

  std::map<std::string, torch::Tensor> losses(std::int64_t step) override {
    if (!prefetch_ || step != prefetch_->next()) {
      prefetch_.reset();
      prefetch_ = std::make_unique<Prefetcher<AlignBatch>>(
          [this](std::int64_t s) { return train_.batch(s); }, config_.data.loader_threads,
          config_.data.prefetch_batches, step, config_.trainer.steps);
    }
    // Every rank draws the step's whole batch (the samples share one generator stream) and
    // trains on its shard of it.
    const AlignBatch all = prefetch_->take(step);
    const std::int64_t first = shard_.begin, n = shard_.size();
    const AlignBatch b{all.input.narrow(0, first, n), all.flow.narrow(0, first, n),
                       all.valid.narrow(0, first, n)};
    const models::FlowNetOutput out = models::to_float(model_->forward(b.input.to(device_)));
    const losses::FlowLoss l = losses::flow_loss(out.flow, out.confidence, b.flow.to(device_),
                                                 b.valid.to(device_), config_.loss);
    return {{"loss", l.total}, {"flow", l.flow}, {"confidence", l.confidence}};
  }

  std::map<std::string, double> evaluate() override {
    if (val_samples_.empty()) return {};
    double loss = 0, flow = 0, conf = 0;
    std::vector<double> synth_err, real_err;
    std::int64_t fit_failed = 0;
    const std::size_t bs = std::size_t(config_.batch_size);
    for (std::size_t i = 0; i < val_samples_.size(); i += bs) {
      std::vector<AlignSample> chunk;
      for (std::size_t k = i; k < std::min(val_samples_.size(), i + bs); ++k)
        chunk.push_back(val_samples_[k].sample);
      const AlignBatch b = to_batch(chunk);
      const models::FlowNetOutput out = models::to_float(model_->forward(b.input.to(device_)));
      const losses::FlowLoss l = losses::flow_loss(out.flow, out.confidence, b.flow.to(device_),
                                                   b.valid.to(device_), config_.loss);
      const double w = double(chunk.size());
      loss += l.total.item<double>() * w;
      flow += l.flow.item<double>() * w;
      conf += l.confidence.item<double>() * w;
      for (std::size_t k = 0; k < chunk.size(); ++k) {
        const ValSample& v = val_samples_[i + k];
        const std::optional<cv::Matx23d> a = data::fit_affine_to_cell_flow(
            flow_mat(out.flow[long(k)]), confidence_mat(out.confidence[long(k)]),
            config_.confidence_threshold, 2.0, std::min(6, int(b.flow.size(2) * b.flow.size(3))));
        if (!a) ++fit_failed;
        const cv::Matx23d est = a ? *a : cv::Matx23d(1, 0, 0, 0, 1, 0);
        const cv::Size size = v.sample.cur.size();
        if (v.sample.kind == AlignSample::Kind::kSynthetic)
          synth_err.push_back(data::corner_error(est, data::to_homography(v.sample.affine), size));
        else if (v.truth)
          real_err.push_back(data::corner_error(est, *v.truth, size));
      }
    }
    const double n = double(val_samples_.size());
    std::map<std::string, double> m{{"loss", loss / n},
                                    {"flow", flow / n},
                                    {"confidence", conf / n},
                                    {"fit_failed", double(fit_failed)}};
    if (!synth_err.empty()) m["synthetic_corner_error_px"] = median(synth_err);
    if (!real_err.empty()) m["corner_error_px"] = median(real_err);
    return m;
  }

  const AlignSource& train_source() const { return train_; }
  const AlignSource& val_source() const { return val_; }

 private:
  void build_val() {
    std::map<int, std::optional<data::FlightTruth>> truths;
    std::mt19937_64 rng = step_rng(config_.seed, -1, 1);
    for (int i = 0; i < config_.data.val_samples; ++i) {
      data::FramePair p;
      ValSample v{val_.draw(rng, &p), std::nullopt};
      if (v.sample.kind == AlignSample::Kind::kReal) {
        const data::Flight& fl = val_.dataset().flights[p.flight];
        if (!truths.count(p.flight)) truths[p.flight] = data::read_flight_truth(fl);
        const auto& truth = truths[p.flight];
        const int prev_index = fl.frames[p.prev].index, cur_index = fl.frames[p.cur].index;
        if (truth && cur_index - prev_index == 1)
          for (const data::FrameTruth& ft : truth->frames)
            if (ft.frame == cur_index)
              v.truth = data::homography_in_region(ft.homography, v.sample.origin);
      }
      val_samples_.push_back(std::move(v));
    }
  }

  const recipe::AlignConfig& config_;
  AlignSource train_, val_;
  c10::Device device_;
  Shard shard_;  ///< this rank's samples of each batch
  models::FlowNet model_{nullptr};
  std::unique_ptr<Prefetcher<AlignBatch>> prefetch_;
  std::vector<ValSample> val_samples_;
};

}  // namespace

AlignTrainSummary train_align(const recipe::AlignConfig& config,
                              const std::filesystem::path& data_root,
                              const std::filesystem::path& out, bool resume, c10::Device device,
                              const std::optional<std::filesystem::path>& init) {
  validate(config);
  const auto t0 = std::chrono::steady_clock::now();
  const std::shared_ptr<DistContext> dist =
      DistContext::from_environment(config.trainer.distributed);
  const RunData d =
      open_run(out, resume, bool(init), data_root, config.reader, config.split(), dist.get());
  const data::Dataset &train = d.train, &val = d.val;
  spdlog::info("train align: {} train flights ({} frames), {} val flights; device {}",
               train.flights.size(), train.num_frames(), val.flights.size(), device.str());

  AlignTask task(config, train, val, device, *dist);
  const TrainOutcome o = run_training(config, task, out, dist, resume, init);
  AlignTrainSummary s;
  s.steps = o.steps;
  s.final_loss = o.final_loss;
  s.best_val = o.best_val;
  for (const AlignSource* src : {&task.train_source(), &task.val_source()}) {
    s.synthetic += src->sampler().synthetic_count();
    s.real += src->sampler().real_count();
    s.rejected += src->sampler().rejected();
  }
  s.skipped_frames = task.skipped_frames();
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return s;
}

std::string format_summary(const AlignTrainSummary& s) {
  std::ostringstream o;
  o << "train align: " << s.steps << " steps in " << s.seconds << " s, final loss " << s.final_loss
    << ", best val loss " << s.best_val << "; pairs: " << s.synthetic << " synthetic, " << s.real
    << " real, " << s.rejected << " LK rejected";
  if (s.skipped_frames) o << ", " << s.skipped_frames << " unreadable frame(s) skipped";
  return o.str();
}

}  // namespace airtrack::train
