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
#include "pipeline/secondary_filter.hpp"
#include "train/classify_job.hpp"
#include "train/distributed.hpp"
#include "train/frame_detector.hpp"
#include "train/loader.hpp"

namespace airtrack::train {

namespace {

using data::CropKind;

constexpr const char* kBankFile = "hard_negatives.bank";

/// One crop of a batch: where it came from (for mining) and its truth in crop pixels.
struct CropInfo {
  int flight = 0, frame = 0;  ///< frame t, indices into the dataset
  cv::Rect rect;              ///< frame pixels; may extend past the frame (zero padding)
  CropKind kind = CropKind::kRandom;
  std::vector<Box> truth;                        ///< objects of frame t, crop pixels
  cv::Matx33d prev_to_cur = cv::Matx33d::eye();  ///< the alignment the crop was cut with
};

struct DetSample {
  cv::Mat cur, prev;  ///< CV_8UC1 crop of I_t and of I_{t-1} warped onto I_t
  data::DetTargets targets;
  CropInfo info;
};

struct DetBatch {
  torch::Tensor input;  ///< [B, 2, H, W] in [0, 1]
  losses::DetLossTargets targets;
  std::vector<CropInfo> crops;
};

/// Copies `n` values per sample into row `i` of `t` (contiguous, on the CPU), converting type.
template <class T, class S>
void put(torch::Tensor& t, std::size_t i, const S* src, std::size_t n) {
  T* dst = t.data_ptr<T>() + i * n;
  for (std::size_t k = 0; k < n; ++k) dst[k] = T(src[k]);
}

/// Stacks samples into a batch: images to [B, 2, H, W], heatmaps to [B, 1, h, w], target slots
/// to [B, M, C]. Plain copies into fresh tensors (see pair_tensor for why no ATen operator).
DetBatch collate(std::vector<DetSample>& samples) {
  const std::int64_t n = std::int64_t(samples.size());
  const data::DetTargets& t0 = samples.front().targets;
  const std::int64_t m = std::int64_t(t0.index.size()), hh = t0.heatmap.rows, hw = t0.heatmap.cols;
  const auto f = torch::kFloat;
  losses::DetLossTargets t{torch::empty({n, 1, hh, hw}, f), torch::empty({n, m}, torch::kInt64),
                           torch::empty({n, m, 2}, f),      torch::empty({n, m, 2}, f),
                           torch::empty({n, m, 2}, f),      torch::empty({n, m, 1}, f),
                           torch::empty({n, m}, f),         torch::empty({n, m}, f),
                           torch::empty({n, m}, f)};
  std::vector<std::pair<cv::Mat, cv::Mat>> images;
  DetBatch b;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    DetSample& s = samples[i];
    const data::DetTargets& d = s.targets;
    CV_Assert(d.heatmap.isContinuous() && d.heatmap.rows == hh && d.heatmap.cols == hw &&
              std::int64_t(d.index.size()) == m);
    images.emplace_back(s.cur, s.prev);
    put<float>(t.heatmap, i, d.heatmap.ptr<float>(), std::size_t(hh * hw));
    put<std::int64_t>(t.index, i, d.index.data(), std::size_t(m));
    put<float>(t.size, i, d.size.data(), std::size_t(2 * m));
    put<float>(t.offset, i, d.offset.data(), std::size_t(2 * m));
    put<float>(t.track, i, d.track.data(), std::size_t(2 * m));
    put<float>(t.log_range, i, d.log_range.data(), std::size_t(m));
    put<float>(t.reg_mask, i, d.reg_mask.data(), std::size_t(m));
    put<float>(t.track_mask, i, d.track_mask.data(), std::size_t(m));
    put<float>(t.range_mask, i, d.range_mask.data(), std::size_t(m));
    b.crops.push_back(std::move(s.info));
  }
  b.input = pair_tensor(images);
  b.targets = std::move(t);
  return b;
}

losses::DetLossTargets to_device(const losses::DetLossTargets& t, c10::Device d) {
  return {t.heatmap.to(d),   t.index.to(d),    t.size.to(d),       t.offset.to(d),    t.track.to(d),
          t.log_range.to(d), t.reg_mask.to(d), t.track_mask.to(d), t.range_mask.to(d)};
}

cv::Matx33d translation(double x, double y) { return {1, 0, x, 0, 1, y, 0, 0, 1}; }

cv::Point2d apply(const cv::Matx33d& h, cv::Point2d p) {
  const cv::Vec3d q = h * cv::Vec3d(p.x, p.y, 1);
  return {q[0] / q[2], q[1] / q[2]};
}

/// The aligned pairs and positives of one split; draws the crops of a batch.
class DetSource {
 public:
  DetSource(const data::Dataset& dataset, const DetectConfig& config,
            const pipeline::Aligner* aligner)
      : config_(config),
        pairs_(dataset, config.reader, config.data.cache_mb, config.data.max_frame_gap,
               config.alignment, aligner) {
    for (std::size_t p = 0; p < pairs_.size(); ++p) {
      const data::FramePair& fp = pairs_.pairs()[p];
      const auto& objects = pairs_.frame(fp.flight, fp.cur).objects;
      for (std::size_t o = 0; o < objects.size(); ++o)
        if (objects[o].box.area() > 0) positives_.push_back({int(p), int(o)});
    }
    for (std::size_t f = 0; f < dataset.flights.size(); ++f)
      flight_index_[dataset.flights[f].id] = int(f);
  }

  const data::Dataset& dataset() const { return pairs_.dataset(); }
  AlignedPairs& aligned() { return pairs_; }
  bool empty() const { return pairs_.size() == 0; }
  std::size_t num_pairs() const { return pairs_.size(); }
  bool has_positives() const { return !positives_.empty(); }
  const std::vector<data::FramePair>& pairs() const { return pairs_.pairs(); }
  /// The pair whose frame t is `frame` of flight `flight` (it exists for every crop drawn).
  const data::FramePair& pair_of(int flight, int frame) const {
    return pairs_.pairs()[std::size_t(pairs_.pair_of(flight, frame))];
  }

  /// Samples [shard.begin, shard.end) of the batch of `step`, a pure function of (seed, step,
  /// eligible bank entries): every rank plans the whole batch (cheap: which pair, where), and
  /// cuts and renders only its shard.
  DetBatch batch(std::int64_t step, const std::vector<data::MinedDetection>& bank, Shard shard) {
    std::mt19937_64 rng = step_rng(config_.seed, step, 0);
    const std::vector<CropKind> kinds =
        data::batch_composition(config_.batch_size, config_.crops, bank.empty(), has_positives());
    std::vector<DetSample> samples;
    for (std::int64_t i = 0; i < std::int64_t(kinds.size()); ++i) {
      const CropPlan plan = this->plan(kinds[std::size_t(i)], bank, rng);
      if (i >= shard.begin && i < shard.end) samples.push_back(sample(plan.pair, plan.rect, plan.kind));
    }
    return collate(samples);
  }

  /// One crop of the given kind.
  DetSample draw(CropKind kind, const std::vector<data::MinedDetection>& bank,
                 std::mt19937_64& rng) {
    const CropPlan p = plan(kind, bank, rng);
    return sample(p.pair, p.rect, p.kind);
  }

  /// Where a crop of the given kind comes from: all the randomness of a crop, none of the work.
  struct CropPlan {
    int pair = 0;
    cv::Rect rect;
    CropKind kind = CropKind::kRandom;
  };
  CropPlan plan(CropKind kind, const std::vector<data::MinedDetection>& bank,
                std::mt19937_64& rng) {
    const cv::Size crop(config_.crops.width, config_.crops.height);
    auto pick = [&rng](std::size_t n) {
      return std::uniform_int_distribution<std::size_t>(0, n - 1)(rng);
    };
    if (kind == CropKind::kPositive && !positives_.empty()) {
      const auto [p, o] = positives_[pick(positives_.size())];
      const data::FramePair& fp = pairs()[std::size_t(p)];
      const Box& box = frame(fp.flight, fp.cur).objects[std::size_t(o)].box;
      return {p,
              data::crop_around({box.cx(), box.cy()}, pairs_.frame_size(fp.flight), crop,
                                config_.crops.jitter, rng),
              kind};
    }
    if (kind == CropKind::kHardNegative && !bank.empty()) {
      const data::MinedDetection& e = bank[pick(bank.size())];
      const auto f = flight_index_.find(e.flight_id);
      const int p = f == flight_index_.end() ? -1 : pairs_.pair_of(f->second, e.frame);
      if (p >= 0)
        return {p,
                data::crop_around({e.box.cx(), e.box.cy()}, pairs_.frame_size(f->second), crop,
                                  config_.crops.jitter, rng),
                kind};
      // An entry of another dataset or split (a bank shared with `mine`): a random crop.
    }
    const int p = int(pick(pairs_.size()));
    return {p, data::random_crop(pairs_.frame_size(pairs()[std::size_t(p)].flight), crop, rng),
            CropKind::kRandom};
  }

  /// The crop `rect` of pair `p`: I_t, I_{t-1} warped by the alignment, targets, truth.
  DetSample sample(int p, cv::Rect rect, CropKind kind) {
    const data::FramePair& fp = pairs()[std::size_t(p)];
    const auto [cur, prev] = pairs_.images(p);
    const cv::Matx33d h = pairs_.homography(p, prev, cur);
    DetSample s;
    s.cur = data::extract_crop(cur, rect);
    // dst(q) = prev(H^-1 (q + origin)): the crop of the warped previous frame, in one pass.
    const cv::Matx33d to_prev = h.inv() * translation(rect.x, rect.y);
    cv::warpPerspective(prev, s.prev, to_prev, rect.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                        cv::BORDER_CONSTANT, 0);
    std::vector<data::TargetObject> objects;
    const data::Frame& cf = frame(fp.flight, fp.cur);
    const data::Frame& pf = frame(fp.flight, fp.prev);
    for (const data::Object& o : cf.objects) {
      if (!(o.box.area() > 0)) continue;
      data::TargetObject t;
      t.box = {o.box.x - rect.x, o.box.y - rect.y, o.box.w, o.box.h};
      t.range_m = o.range_m;
      for (const data::Object& q : pf.objects)
        if (q.id == o.id && q.box.area() > 0) {
          const cv::Point2d c = apply(h, {q.box.cx(), q.box.cy()});
          t.prev_centre = cv::Point2d(c.x - rect.x, c.y - rect.y);
        }
      s.info.truth.push_back(t.box);
      objects.push_back(t);
    }
    s.targets = data::render_targets(objects, rect.size(), config_.targets);
    s.info.flight = fp.flight;
    s.info.frame = fp.cur;
    s.info.rect = rect;
    s.info.kind = kind;
    s.info.prev_to_cur = h;
    return s;
  }

  /// The full frames of pair `p` (I_t, warped I_{t-1}) for validation.
  std::pair<cv::Mat, cv::Mat> full(int p) {
    AlignedFrame f = pairs_.full(p);
    return {f.cur, f.warped};
  }

  const data::Frame& frame(int flight, int index) const { return pairs_.frame(flight, index); }

 private:
  const DetectConfig& config_;
  AlignedPairs pairs_;
  std::vector<std::pair<int, int>> positives_;  ///< (pair, object)
  std::map<std::string, int> flight_index_;
};

double mean_of(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? std::nan("") : s / double(v.size());
}

class DetectTask : public Task {
 public:
  DetectTask(const DetectConfig& config, const data::Dataset& train, const data::Dataset& val,
             const std::filesystem::path& out, c10::Device device,
             std::shared_ptr<DistContext> dist)
      : config_(config),
        aligner_(make_aligner(config.alignment, device)),
        train_(train, config, aligner_.get()),
        val_(val, config, aligner_.get()),
        device_(device),
        dist_(std::move(dist)),
        shard_(batch_shard(config.batch_size, *dist_, "batch_size")) {
    if (train_.empty()) input_error("train detect: the train split has no (t-1, t) frame pairs");
    open_bank(out / kBankFile);
    torch::manual_seed(std::uint64_t(config.seed));
    model_ = models::Detector(config.model);
    model_->to(device_);
    if (!val_.empty()) build_val();
    mined_through_ = std::int64_t(-1);
  }

  ~DetectTask() override {
    {  // a loader thread may be waiting for mining that will not come
      std::lock_guard<std::mutex> lock(mined_mutex_);
      stopping_ = true;
    }
    mined_cv_.notify_all();
    prefetch_.reset();
    bank_.reset();
    std::error_code ec;
    if (!mirror_.empty()) std::filesystem::remove(mirror_, ec);
  }

  std::shared_ptr<torch::nn::Module> model() override { return model_.ptr(); }
  std::int64_t batch_size() const override { return config_.batch_size; }
  std::string best_metric() const override { return "loss"; }
  double data_wait_seconds() const override {
    return prefetch_ ? prefetch_->last_wait_seconds() : 0.0;
  }

  /// Adds the false positives of a mined bank (`airtrack mine`) on this run's train flights to
  /// the hard-negative share, eligible from the first step. Only the bank's first `count`
  /// entries when given (a resume replays what the checkpoint saw); the bank is read and closed.
  void use_mined(const std::filesystem::path& file, std::optional<std::size_t> count = {}) {
    if (!std::filesystem::is_regular_file(file))
      input_error(file.string() + ": no such detection bank (--bank)");
    std::vector<data::MinedDetection> all;
    {
      const data::HardNegativeBank bank(file);
      all = bank.snapshot();
    }
    if (count) {
      if (all.size() < *count)
        input_error(file.string() + ": holds " + std::to_string(all.size()) +
                    " entries, the checkpoint used " + std::to_string(*count));
      all.resize(*count);
    }
    std::set<std::string> flights;
    for (const data::Flight& f : train_.dataset().flights) flights.insert(f.id);
    mined_.clear();
    for (data::MinedDetection& e : all)
      if (e.label == data::MinedLabel::kFalsePositive && flights.count(e.flight_id)) {
        e.step = -1;  // eligible from the first epoch
        mined_.push_back(std::move(e));
      }
    mined_file_ = std::filesystem::absolute(file);
    mined_entries_ = all.size();
    spdlog::info("train detect: {} false positives on the train flights from {} ({} entries)",
                 mined_.size(), file.string(), all.size());
  }

  std::size_t mined_size() const { return mined_.size(); }

  Json state() const override {
    Json j{{"bank_size", bank_->size()}};
    if (!mined_file_.empty()) {
      j["mined_bank"] = mined_file_.string();
      j["mined_entries"] = mined_entries_;
    }
    return j;
  }
  void restore(const Json& s) override {
    if (s.contains("mined_bank")) {
      const std::filesystem::path file = s["mined_bank"].get<std::string>();
      if (!mined_file_.empty() && mined_file_ != file)
        usage_error("--bank " + mined_file_.string() + ": the run was trained with " +
                    file.string());
      use_mined(file, s.value("mined_entries", std::size_t(0)));
    } else if (!mined_file_.empty()) {
      usage_error("--bank: the run was trained without a mined bank; resume it without --bank");
    }
    const std::size_t n = s.value("bank_size", std::size_t(0));
    if (bank_->size() < n)
      input_error(bank_->file().string() + ": holds " + std::to_string(bank_->size()) +
                  " hard negatives, the checkpoint expects at least " + std::to_string(n));
    if (bank_->size() > n)
      spdlog::info(
          "resume: rewinding {} from {} to the checkpoint's {} entries (the resumed "
          "steps mine them again)",
          bank_->file().string(), bank_->size(), n);
    bank_->truncate(n);
  }

  std::map<std::string, torch::Tensor> losses(std::int64_t step) override {
    if (!prefetch_ || step != prefetch_->next()) {
      prefetch_.reset();
      set_mined_through(step - 1);
      prefetch_ = std::make_unique<Prefetcher<DetBatch>>(
          [this](std::int64_t s) { return train_.batch(s, eligible_bank(s), shard_); },
          config_.data.loader_threads, config_.data.prefetch_batches, step, config_.trainer.steps);
    }
    if (step % config_.trainer.steps_per_epoch == 0 && config_.crops.hard_negative > 0 &&
        eligible_count(step) == 0)
      spdlog::info(
          "epoch at step {}: the hard-negative bank has no entries from earlier epochs; "
          "its {:.0f}% share of each batch goes to random crops",
          step, 100 * config_.crops.hard_negative);
    const DetBatch b = prefetch_->take(step);  // this rank's shard of the step's batch
    const models::DetectorOutput out = models::to_float(model_->forward(b.input.to(device_)));
    const losses::DetLoss l =
        losses::detection_loss(out.heatmap, out.size, out.offset, out.track, out.log_distance,
                               to_device(b.targets, device_), config_.loss);
    if (config_.mining.enabled) mine(out, b, step);
    set_mined_through(step);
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
      for (std::size_t i = rank; i < val_frames_.size(); i += world) {
        const int p = val_frames_[i];
        const auto [cur, warped] = val_.full(p);
        const torch::Tensor x = pair_tensor({{cur, warped}});
        const auto dets = models::decode(model_->forward(x.to(device_)), config_.validation.decode);
        const data::FramePair& fp = val_.pairs()[std::size_t(p)];
        counter.add_frame(dets[0], val_.frame(fp.flight, fp.cur).objects);
      }
      eval::DetectionMetrics d = counter.metrics();
      if (dist_->active()) {  // the counts over the ranks, the ratios as eval/ computes them
        const std::vector<double> c = dist_->sum(
            {double(d.true_positives), double(d.false_positives), double(d.matched_truth),
             double(d.truth), double(d.frames)});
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
    m["bank_size"] = double(bank_->size());
    return m;
  }

  std::size_t bank_size() const { return bank_->size(); }

 private:
  /// A false positive found before `cutoff` (a bank shared with `mine` holds true positives
  /// too, and entries of `mine` runs, step -1, are always eligible).
  static bool hard_negative(const data::MinedDetection& e, std::int64_t cutoff) {
    return e.label == data::MinedLabel::kFalsePositive && e.step < cutoff;
  }

  /// Epoch e's batches sample only the entries found before epoch e began.
  std::int64_t epoch_start(std::int64_t step) const {
    return step / config_.trainer.steps_per_epoch * config_.trainer.steps_per_epoch;
  }

  std::size_t eligible_count(std::int64_t step) const {
    const std::int64_t cutoff = epoch_start(step);
    const std::vector<data::MinedDetection> all = bank_->snapshot();
    return mined_.size() +
           std::size_t(std::count_if(all.begin(), all.end(), [&](const data::MinedDetection& e) {
             return hard_negative(e, cutoff);
           }));
  }

  /// The entries a batch of `step` may sample, once the steps before its epoch are mined.
  std::vector<data::MinedDetection> eligible_bank(std::int64_t step) {
    const std::int64_t cutoff = epoch_start(step);
    {
      std::unique_lock<std::mutex> lock(mined_mutex_);
      mined_cv_.wait(lock, [&] { return stopping_ || mined_through_ >= cutoff - 1; });
      if (stopping_) throw std::runtime_error("train detect: stopping");
    }
    std::vector<data::MinedDetection> all = bank_->snapshot();
    all.erase(
        std::remove_if(all.begin(), all.end(),
                       [&](const data::MinedDetection& e) { return !hard_negative(e, cutoff); }),
        all.end());
    return all;
  }

  void set_mined_through(std::int64_t step) {
    {
      std::lock_guard<std::mutex> lock(mined_mutex_);
      mined_through_ = step;
    }
    mined_cv_.notify_all();
  }

  /// Detections over the mining threshold that match no object of their crop, inside the
  /// frame, go into the bank in frame pixels (paper IV).
  void mine(const models::DetectorOutput& out, const DetBatch& b, std::int64_t step) {
    models::DecodeOptions d;
    d.top_k = config_.mining.top_k;
    d.threshold = config_.mining.threshold;
    models::DetectorOutput detached{out.heatmap.detach(), out.size.detach(), out.offset.detach(),
                                    out.track.detach(), out.log_distance.detach()};
    const auto dets = models::decode(detached, d);
    std::vector<data::MinedDetection> found;
    for (std::size_t i = 0; i < dets.size(); ++i) {
      const CropInfo& c = b.crops[i];
      const data::Flight& fl = train_.dataset().flights[std::size_t(c.flight)];
      const eval::FrameMatch match = eval::match_frame(dets[i], c.truth, config_.mining.match);
      for (std::size_t k = 0; k < dets[i].size(); ++k) {
        if (match.detection[k] != eval::MatchStatus::kFalsePositive) continue;
        const Box& box = dets[i][k].box;
        const double cx = box.cx() + c.rect.x, cy = box.cy() + c.rect.y;
        if (cx < 0 || cy < 0 || cx >= fl.width || cy >= fl.height) continue;  // padding
        data::MinedDetection e;
        e.flight_id = fl.id;
        e.frame = c.frame;
        e.box = {box.x + c.rect.x, box.y + c.rect.y, box.w, box.h};
        e.score = dets[i][k].score;
        e.step = step;
        e.source = "train detect";
        const data::FramePair& fp = train_.pair_of(c.flight, c.frame);
        e.image = std::filesystem::absolute(fl.image_path(fl.frames[std::size_t(fp.cur)])).string();
        e.prev_image =
            std::filesystem::absolute(fl.image_path(fl.frames[std::size_t(fp.prev)])).string();
        for (int r = 0; r < 9; ++r) e.prev_to_cur[std::size_t(r)] = c.prev_to_cur.val[r];
        found.push_back(std::move(e));
      }
    }
    // Each rank mined its shard; every rank adds all of them, in rank order (= the order of the
    // global batch, as the single process mines it), so the banks, and the batches drawn from
    // them, stay identical; only rank 0's is the run's file.
    if (dist_->active()) found = gather_mined(found);
    if (!found.empty()) bank_->add(found);
  }

  /// Every rank's `found`, concatenated in rank order (CBOR through an all-gather of bytes).
  std::vector<data::MinedDetection> gather_mined(const std::vector<data::MinedDetection>& found) {
    Json local = Json::array();
    for (const data::MinedDetection& e : found)
      local.push_back({e.flight_id, e.frame, e.box.x, e.box.y, e.box.w, e.box.h, e.score, e.step,
                       int(e.label), int(e.object_class), e.range_m, e.source, e.image,
                       e.prev_image, e.prev_to_cur});
    const std::vector<std::uint8_t> cbor = Json::to_cbor(local);
    std::vector<data::MinedDetection> all;
    for (const std::string& bytes : dist_->all_gather(std::string(cbor.begin(), cbor.end())))
      for (const Json& j : Json::from_cbor(bytes)) {
        data::MinedDetection e;
        e.flight_id = j[0].get<std::string>();
        e.frame = j[1].get<int>();
        e.box = {j[2].get<double>(), j[3].get<double>(), j[4].get<double>(), j[5].get<double>()};
        e.score = j[6].get<float>();
        e.step = j[7].get<std::int64_t>();
        e.label = data::MinedLabel(j[8].get<int>());
        e.object_class = std::uint8_t(j[9].get<int>());
        e.range_m = j[10].get<float>();
        e.source = j[11].get<std::string>();
        e.image = j[12].get<std::string>();
        e.prev_image = j[13].get<std::string>();
        e.prev_to_cur = j[14].get<std::array<double, 9>>();
        all.push_back(std::move(e));
      }
    return all;
  }

  /// Rank 0 (or the single process) opens the run's bank; the other ranks work on a private
  /// copy of it (the file takes one process at a time), which the same adds keep identical.
  void open_bank(const std::filesystem::path& file) {
    if (dist_->is_main()) bank_ = std::make_unique<data::HardNegativeBank>(file);
    dist_->barrier("hard-negative bank");
    if (dist_->is_main()) return;
    mirror_ = std::filesystem::temp_directory_path() /
              ("airtrack-bank-" + std::to_string(::getpid()) + "-rank" +
               std::to_string(dist_->rank()) + ".bank");
    std::filesystem::copy_file(file, mirror_, std::filesystem::copy_options::overwrite_existing);
    bank_ = std::make_unique<data::HardNegativeBank>(mirror_);
  }

  void build_val() {
    std::mt19937_64 rng = step_rng(config_.seed, -1, 1);
    for (int i = 0; i < config_.data.val_crops; ++i)
      val_crops_.push_back(val_.draw(
          i % 2 == 0 && val_.has_positives() ? CropKind::kPositive : CropKind::kRandom, {}, rng));
    const int n = std::min<int>(config_.data.val_frames, int(val_.num_pairs()));
    for (int i = 0; i < n; ++i)
      val_frames_.push_back(int(std::int64_t(i) * std::int64_t(val_.num_pairs()) / n));
  }

  const DetectConfig& config_;
  std::unique_ptr<pipeline::Aligner> aligner_;
  DetSource train_, val_;
  std::unique_ptr<data::HardNegativeBank> bank_;
  std::filesystem::path mirror_;  ///< ranks other than 0: the private copy of the bank
  std::vector<data::MinedDetection> mined_;  ///< false positives of a `mine` bank (--bank)
  std::filesystem::path mined_file_;
  std::size_t mined_entries_ = 0;
  c10::Device device_;
  std::shared_ptr<DistContext> dist_;
  Shard shard_;
  models::Detector model_{nullptr};
  std::unique_ptr<Prefetcher<DetBatch>> prefetch_;
  std::vector<DetSample> val_crops_;
  std::vector<int> val_frames_;
  std::mutex mined_mutex_;
  std::condition_variable mined_cv_;
  std::int64_t mined_through_ = -1;
  bool stopping_ = false;
};

}  // namespace

void validate(const DetectConfig& c) {
  data::validate(c.crops);
  eval::validate(c.mining.match);
  eval::validate(c.validation.metrics.match);
  models::hrnet_stages(c.model.backbone, "model.backbone");
  if (c.model.backbone.in_channels != 2)
    config_error(
        "model.backbone.in_channels: the detector takes 2 channels (I_t, warped "
        "I_{t-1}), got " +
        std::to_string(c.model.backbone.in_channels));
  if (c.targets.stride != models::DetectorImpl::kStride)
    config_error("targets.stride: must equal the detector's output stride " +
                 std::to_string(models::DetectorImpl::kStride) + ", got " +
                 std::to_string(c.targets.stride));
  if (c.alignment.mode == "flownet" && c.alignment.checkpoint.empty())
    config_error("alignment.checkpoint: mode \"flownet\" needs a `train align` checkpoint");
}

DetectTrainSummary train_detect(const DetectConfig& config, const std::filesystem::path& data_root,
                                const std::filesystem::path& out, bool resume,
                                const std::optional<std::filesystem::path>& init,
                                c10::Device device,
                                const std::optional<std::filesystem::path>& mined_bank) {
  validate(config);
  const auto t0 = std::chrono::steady_clock::now();
  const std::shared_ptr<DistContext> dist =
      DistContext::from_environment(config.trainer.distributed);
  const RunData d = open_run(out, resume, bool(init), data_root, config.reader,
                             config.data.val_fraction,
                             config.data.split_seed_for(config.seed), dist.get());
  const data::Dataset &train = d.train, &val = d.val;
  spdlog::info(
      "train detect: {} train flights ({} frames), {} val flights; alignment {}; device {}",
      train.flights.size(), train.num_frames(), val.flights.size(), config.alignment.mode,
      device.str());

  DetectTask task(config, train, val, out, device, dist);
  if (mined_bank) task.use_mined(*mined_bank);
  Trainer trainer(config.trainer, task, out, "detect", DetectConfig::kVersion,
                  config::to_json(config), dist);
  if (resume) trainer.resume();
  if (init) trainer.init_from(*init);
  trainer.train();

  DetectTrainSummary s;
  s.steps = trainer.step();
  s.final_loss = trainer.train_history.empty() ? std::nan("") : trainer.train_history.back().value;
  s.best_val = trainer.best_metric() < 1e299 ? trainer.best_metric() : std::nan("");
  s.bank_size = task.bank_size();
  s.mined_size = task.mined_size();
  for (const auto& [k, v] : trainer.last_val_metrics) s.last_val[k] = v;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return s;
}

LoaderProbe probe_detect_loader(const DetectConfig& config, const std::filesystem::path& data_root,
                                std::int64_t steps, bool keep_batches, c10::Device device) {
  validate(config);
  if (steps < 1) usage_error("probe_detect_loader: steps must be >= 1, got " + std::to_string(steps));
  const data::Dataset train =
      select_split(data::read_aot(data_root, config.reader), "train", config);
  const std::unique_ptr<pipeline::Aligner> aligner = make_aligner(config.alignment, device);
  DetSource source(train, config, aligner.get());
  if (source.empty()) input_error(data_root.string() + ": the train split has no (t-1, t) frame pairs");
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

DetectEvalResult evaluate_detector(const std::filesystem::path& checkpoint,
                                   const std::filesystem::path& data_root,
                                   const DetectEvalOptions& options, c10::Device device) {
  if (options.split != "val" && options.split != "all")
    usage_error("--split: expected val or all, got " + options.split);
  DetectConfig config;
  models::Detector net = load_detector(checkpoint, device, &config);
  const data::Dataset all = data::read_aot(data_root, config.reader);
  data::SplitParams sp;
  sp.val_fraction = config.data.val_fraction;
  sp.seed = std::uint64_t(config.data.split_seed_for(config.seed));
  const data::Dataset dataset =
      options.split == "all" ? all : data::subset(all, data::split_flights(all, sp).val);
  if (dataset.flights.empty())
    usage_error(data_root.string() + ": the run held out no flights (data.val_fraction " +
                std::to_string(config.data.val_fraction) + "); use --split all");
  const std::unique_ptr<pipeline::Aligner> aligner = make_aligner(config.alignment, device);
  DetSource source(dataset, config, aligner.get());
  eval::DetectionMetricsParams params = config.validation.metrics;
  const double threshold =
      options.score_threshold >= 0 ? options.score_threshold : params.score_threshold;
  models::DecodeOptions decode = config.validation.decode;
  decode.threshold = std::min({decode.threshold, threshold, 0.1});
  params.score_threshold = decode.threshold;  // count low scores too, for the sweep
  eval::DetectionCounter counter(params), sc_counter(params);
  std::unique_ptr<pipeline::SecondaryFilter> classifier;
  if (!options.classifier.empty())
    classifier = std::make_unique<pipeline::SecondaryFilter>(
        load_secondary_filter(options.classifier, device, options.classifier_threshold));
  const std::size_t pairs = source.num_pairs();
  const std::size_t n =
      options.max_frames > 0 ? std::min(pairs, std::size_t(options.max_frames)) : pairs;
  Progress progress("eval detect", std::int64_t(n), "frames");
  double seconds = 0, sc_seconds = 0;
  torch::NoGradGuard no_grad;
  for (std::size_t i = 0; i < n; ++i) {
    const int p = int(i * pairs / n);
    const auto [cur, warped] = source.full(p);
    auto t0 = std::chrono::steady_clock::now();
    const auto dets = models::decode(net->forward(pair_tensor({{cur, warped}}).to(device)), decode);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const data::FramePair& fp = source.pairs()[std::size_t(p)];
    const auto& objects = source.frame(fp.flight, fp.cur).objects;
    counter.add_frame(dets[0], objects);
    if (classifier) {
      t0 = std::chrono::steady_clock::now();
      const std::vector<Detection> kept = classifier->filter(cur, warped, dets[0]);
      sc_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      sc_counter.add_frame(kept, objects);
    }
    progress.advance();
  }
  progress.finish();
  DetectEvalResult r;
  r.metrics = counter.metrics(threshold);
  for (int k = 1; k <= 9; ++k)
    if (0.1 * k >= decode.threshold - 1e-12) r.sweep.push_back(counter.metrics(0.1 * k));
  r.flights = int(dataset.flights.size());
  r.ms_per_frame = n ? 1000 * seconds / double(n) : 0;
  if (classifier) {
    r.has_sc = true;
    r.sc_on = sc_counter.metrics(threshold);
    for (const eval::DetectionMetrics& m : r.sweep)
      r.sc_on_sweep.push_back(sc_counter.metrics(m.score_threshold));
    r.classifier_threshold = classifier->threshold();
    r.classifier_ms_per_frame = n ? 1000 * sc_seconds / double(n) : 0;
  }
  return r;
}

Json to_json(const DetectEvalResult& r) {
  Json j = eval::to_json(r.metrics);
  j["flights"] = r.flights;
  j["ms_per_frame"] = r.ms_per_frame;
  j["sweep"] = Json::array();
  for (const eval::DetectionMetrics& m : r.sweep) j["sweep"].push_back(eval::to_json(m));
  if (r.has_sc) {
    Json sc = eval::to_json(r.sc_on);
    sc["classifier_threshold"] = r.classifier_threshold;
    sc["classifier_ms_per_frame"] = r.classifier_ms_per_frame;
    sc["sweep"] = Json::array();
    for (const eval::DetectionMetrics& m : r.sc_on_sweep) sc["sweep"].push_back(eval::to_json(m));
    j["sc_on"] = sc;
  }
  return j;
}

std::string format_sweep(const std::vector<eval::DetectionMetrics>& sweep,
                         const std::vector<eval::DetectionMetrics>& sc_on) {
  auto cell = [](double v) {
    char b[16];
    if (std::isnan(v))
      std::snprintf(b, sizeof b, "%9s", "-");
    else
      std::snprintf(b, sizeof b, "%9.4f", v);
    return std::string(b);
  };
  std::string out = sc_on.empty()
                        ? "threshold        P        R     FPPI\n"
                        : "          |         SC off           |          SC on\n"
                          "threshold        P        R     FPPI        P        R     FPPI\n";
  for (std::size_t i = 0; i < sweep.size(); ++i) {
    const eval::DetectionMetrics& m = sweep[i];
    char t[16];
    std::snprintf(t, sizeof t, "%9.2f", m.score_threshold);
    out += std::string(t) + cell(m.precision) + cell(m.recall) + cell(m.fppi);
    if (i < sc_on.size())
      out += cell(sc_on[i].precision) + cell(sc_on[i].recall) + cell(sc_on[i].fppi);
    out += "\n";
  }
  return out;
}

models::Detector load_detector(const std::filesystem::path& checkpoint, c10::Device device,
                               DetectConfig* config_out) {
  return load_network<models::Detector>(checkpoint, "detect", device, config_out);
}

}  // namespace airtrack::train
