#include "train/classify_job.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <sstream>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "data/check.hpp"
#include "data/split.hpp"
#include "models/inference.hpp"
#include "pipeline/secondary_filter.hpp"

namespace airtrack::train {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

cv::Matx33d homography(const std::array<double, 9>& h) {
  cv::Matx33d m;
  for (int i = 0; i < 9; ++i) m.val[i] = h[std::size_t(i)];
  return m;
}

std::string entry_name(const data::MinedDetection& e) {
  return "entry of flight " + e.flight_id + " frame " + std::to_string(e.frame);
}

/// P(aircraft) and the mean focal loss of every entry of `source`, in order, in batches of
/// config.batch_size, without augmentation and gradient (the caller puts `net` in eval mode).

/// The operating point of one validation, as stored in a checkpoint's task state.
Json operating_json(std::int64_t step, const ClassifyEvalResult& r) {
  return Json{{"step", step},
              {"threshold", number_or_null(r.operating.threshold)},
              {"precision", number_or_null(r.operating.precision())},
              {"recall", number_or_null(r.operating.recall())},
              {"target_recall", r.target_recall}};
}

class ClassifyTask : public Task {
 public:
  ClassifyTask(const recipe::ClassifyConfig& config, const BankSplit& split,
               std::shared_ptr<data::ImageFileCache> images, const std::filesystem::path& bank,
               std::size_t bank_entries, c10::Device device, const DistContext& dist)
      : config_(config),
        train_(split.train, config, images, bank.string()),
        val_(split.val, config, images, bank.string()),
        bank_(std::filesystem::absolute(bank)),
        bank_entries_(bank_entries),
        val_flights_(split.val_flights),
        device_(device),
        shard_(batch_shard(config.batch_size, dist, "batch_size")) {
    torch::manual_seed(std::uint64_t(config.seed));
    model_ = models::SecondaryClassifier(config.model);
    model_->to(device_);
  }

  ~ClassifyTask() override { prefetch_.reset(); }

  std::shared_ptr<torch::nn::Module> model() override { return model_.ptr(); }
  std::int64_t batch_size() const override { return config_.batch_size; }
  double data_wait_seconds() const override {
    return prefetch_ ? prefetch_->last_wait_seconds() : 0.0;
  }
  std::string best_metric() const override { return "loss"; }

  Json state() const override {
    return Json{{"bank", bank_.string()},
                {"bank_entries", bank_entries_},
                {"val_flights", val_flights_},
                {"operating", operating_}};
  }
  void restore(const Json& s) override {
    if (s.contains("operating")) operating_ = s["operating"];
  }

  std::map<std::string, torch::Tensor> losses(std::int64_t step) override {
    if (!prefetch_ || step != prefetch_->next()) {
      prefetch_.reset();
      prefetch_ = std::make_unique<Prefetcher<ClsBatch>>(
          [this](std::int64_t s) { return train_.train_batch(s); }, config_.data.loader_threads,
          config_.data.prefetch_batches, step, config_.trainer.steps);
    }
    // Every rank draws the step's whole batch (one generator stream picks and augments all of
    // it) and trains on its shard.
    const ClsBatch b = prefetch_->take(step);
    const torch::Tensor input = b.input.narrow(0, shard_.begin, shard_.size());
    const torch::Tensor target = b.target.narrow(0, shard_.begin, shard_.size());
    const torch::Tensor logits = models::to_float(model_->forward(input.to(device_)));
    return {{"loss", losses::binary_focal_loss(logits, target.to(device_), config_.loss)}};
  }

  std::map<std::string, double> evaluate() override {
    if (val_.size() == 0) return {};
    const ClassifyEvalResult r = evaluate_entries(model_, val_, config_, device_);
    operating_ = operating_json(current_step_, r);
    return {{"loss", r.loss},
            {"threshold", r.at.threshold},
            {"precision", r.at.precision()},
            {"recall", r.at.recall()},
            {"op_threshold", r.operating.threshold},
            {"op_precision", r.operating.precision()},
            {"op_recall", r.operating.recall()},
            {"entries", double(r.entries)},
            {"positives", double(r.positives)}};
  }

  /// The step of the last validation's operating point (-1 before any).
  std::int64_t operating_step() const {
    return operating_.is_object() ? operating_.value("step", std::int64_t(-1)) : -1;
  }
  void set_step(std::int64_t step) { current_step_ = step; }

  ClsSampleSource& val() { return val_; }

 private:
  const recipe::ClassifyConfig& config_;
  ClsSampleSource train_, val_;
  std::filesystem::path bank_;
  std::size_t bank_entries_;
  std::vector<std::string> val_flights_;
  c10::Device device_;
  Shard shard_;  ///< this rank's samples of each batch
  models::SecondaryClassifier model_{nullptr};
  std::unique_ptr<Prefetcher<ClsBatch>> prefetch_;
  Json operating_ = nullptr;
  std::int64_t current_step_ = 0;  ///< the step being trained (OperatingPointHook)
};

/// Tells the task which step it validates, and after each validation writes
/// checkpoints/last.pt again: the trainer writes it before validating (so a failing validation
/// still leaves one), and the operating threshold of that validation belongs in it. Registered
/// after the trainer's own hooks, so its after_step runs after validation and best.pt.
class OperatingPointHook : public HookBase {
 public:
  explicit OperatingPointHook(ClassifyTask& task) : task_(task) {}
  // The trainer counts a step as completed before its after_step hooks, which validate.
  void before_step(Trainer& t) override { task_.set_step(t.step() + 1); }
  void after_step(Trainer& t) override {
    if (t.epoch_end() && task_.operating_step() == t.step()) t.save(false);
  }

 private:
  ClassifyTask& task_;
};

}  // namespace

int batch_positives(int batch_size, double positive_fraction) {
  return int(std::lround(double(batch_size) * positive_fraction));
}

BankSplit split_bank(const std::vector<data::MinedDetection>& entries, double val_fraction,
                     double min_score, std::int64_t seed,
                     const std::optional<std::vector<std::string>>& val_flights) {
  std::set<std::string> ids;
  for (const data::MinedDetection& e : entries)
    if (double(e.score) >= min_score) ids.insert(e.flight_id);
  std::set<std::string> held;
  if (val_flights) {
    held.insert(val_flights->begin(), val_flights->end());
  } else {
    // data::held_out_flights on flights that are only ids: the same per-flight keys as the
    // detector's split.
    data::Dataset d;
    for (const std::string& id : ids) {
      data::Flight f;
      f.id = id;
      d.flights.push_back(std::move(f));
    }
    data::SplitParams sp;
    sp.val_fraction = val_fraction;
    sp.seed = std::uint64_t(seed);
    for (const int f : data::held_out_flights(d, sp, "detection bank").val)
      held.insert(d.flights[std::size_t(f)].id);
  }
  BankSplit s;
  for (const std::string& id : ids)
    (held.count(id) ? s.val_flights : s.train_flights).push_back(id);
  if (val_flights) s.val_flights.assign(held.begin(), held.end());
  for (const data::MinedDetection& e : entries)
    if (double(e.score) >= min_score) (held.count(e.flight_id) ? s.val : s.train).push_back(e);
  return s;
}

// ---- ClsSampleSource ---------------------------------------------------------------------

ClsSampleSource::ClsSampleSource(std::vector<data::MinedDetection> entries,
                                 const recipe::ClassifyConfig& config,
                                 std::shared_ptr<data::ImageFileCache> images, std::string bank)
    : entries_(std::move(entries)),
      config_(config),
      images_(std::move(images)),
      bank_(std::move(bank)) {
  for (std::size_t i = 0; i < entries_.size(); ++i) {
    const data::MinedDetection& e = entries_[i];
    if (e.image.empty())
      input_error(bank_ + ": " + entry_name(e) + " has no image path (mined without images)");
    if (config_.frames == 2 && e.prev_image.empty())
      input_error(bank_ + ": " + entry_name(e) +
                  " has no prev_image path (frames 2 needs frame t-1; set frames 1)");
    (e.label == data::MinedLabel::kTruePositive ? positive_ : negative_).push_back(i);
  }
}

void ClsSampleSource::check_images() const {
  std::set<std::string> paths;
  for (const data::MinedDetection& e : entries_) {
    paths.insert(e.image);
    if (config_.frames == 2) paths.insert(e.prev_image);
  }
  for (const std::string& p : paths) {
    const std::vector<data::Problem> problems = data::check_image_file(p);
    if (!problems.empty()) input_error(bank_ + ": image " + data::describe(problems.front()));
  }
}

std::vector<cv::Mat> ClsSampleSource::sample(std::size_t i, std::mt19937_64* rng) {
  const data::MinedDetection& e = entries_.at(i);
  cv::Rect2d window = data::cls_window(e.box, config_.crops);
  if (rng) window = data::jitter_window(window, config_.augment.shift, *rng);
  const cv::Mat cur = images_->load(e.image);
  const cv::Mat prev = config_.frames == 2 ? images_->load(e.prev_image) : cv::Mat();
  std::vector<cv::Mat> channels = pipeline::cls_channels(
      cur, prev, homography(e.prev_to_cur), window, config_.crops.size, config_.frames);
  if (rng) data::augment_channels(channels, config_.augment, *rng);
  return channels;
}

ClsBatch ClsSampleSource::collate(const std::vector<std::size_t>& indices, std::mt19937_64* rng) {
  std::vector<std::vector<cv::Mat>> samples;
  samples.reserve(indices.size());
  for (const std::size_t i : indices) samples.push_back(sample(i, rng));
  ClsBatch b;
  b.input = pipeline::crops_tensor(samples);
  // Filled through the pointer, not by an ATen op (see crops_tensor).
  b.target = torch::empty({std::int64_t(indices.size())}, torch::kFloat);
  float* t = b.target.data_ptr<float>();
  for (std::size_t k = 0; k < indices.size(); ++k)
    t[k] = entries_[indices[k]].label == data::MinedLabel::kTruePositive ? 1.f : 0.f;
  b.entries = indices;
  return b;
}

ClsBatch ClsSampleSource::train_batch(std::int64_t step) {
  std::mt19937_64 rng = step_rng(config_.seed, step, 0);
  const int n_pos = batch_positives(config_.batch_size, config_.data.positive_fraction);
  const int n_neg = config_.batch_size - n_pos;
  if (n_pos > 0 && positive_.empty())
    input_error(bank_ + ": the train flights have no true positives (" +
                std::to_string(negative_.size()) + " false positives)");
  if (n_neg > 0 && negative_.empty())
    input_error(bank_ + ": the train flights have no false positives (" +
                std::to_string(positive_.size()) + " true positives)");
  auto pick = [&rng](const std::vector<std::size_t>& from) {
    return from[std::uniform_int_distribution<std::size_t>(0, from.size() - 1)(rng)];
  };
  std::vector<std::size_t> indices;
  for (int k = 0; k < n_pos; ++k) indices.push_back(pick(positive_));
  for (int k = 0; k < n_neg; ++k) indices.push_back(pick(negative_));
  return collate(indices, &rng);
}

ClsBatch ClsSampleSource::batch(std::size_t first, std::size_t count) {
  std::vector<std::size_t> indices;
  for (std::size_t i = first; i < std::min(entries_.size(), first + count); ++i)
    indices.push_back(i);
  return collate(indices, nullptr);
}

// ---- Jobs ----------------------------------------------------------------------------------

Json to_json(const ClassifyEvalResult& r) {
  return Json{{"entries", r.entries},
              {"positives", r.positives},
              {"negatives", r.negatives},
              {"flights", r.flights},
              {"loss", number_or_null(r.loss)},
              {"at_threshold", eval::to_json(r.at)},
              {"target_recall", r.target_recall},
              {"operating", eval::to_json(r.operating)}};
}

ClassifyEvalResult evaluate_entries(models::SecondaryClassifier& net, ClsSampleSource& source,
                                    const recipe::ClassifyConfig& config, c10::Device device) {
  ClassifyEvalResult r;
  r.entries = std::int64_t(source.size());
  r.positives = std::int64_t(source.positives());
  r.negatives = std::int64_t(source.negatives());
  std::set<std::string> flights;
  for (const data::MinedDetection& e : source.entries()) flights.insert(e.flight_id);
  r.flights = int(flights.size());
  r.target_recall = config.validation.target_recall;
  torch::NoGradGuard no_grad;
  double loss_sum = 0;
  std::vector<int> labels;
  const std::size_t bs = std::size_t(config.batch_size);
  for (std::size_t i = 0; i < source.size(); i += bs) {
    const ClsBatch b = source.batch(i, std::min(bs, source.size() - i));
    const torch::Tensor logits = models::to_float(net->forward(b.input.to(device)));
    const torch::Tensor target = b.target.to(device);
    loss_sum += losses::binary_focal_loss(logits, target, config.loss).item<double>() *
                double(b.entries.size());
    const torch::Tensor p = torch::sigmoid(logits).to(torch::kCPU).to(torch::kFloat).contiguous();
    const float* v = p.data_ptr<float>();
    r.scores.insert(r.scores.end(), v, v + p.numel());
    for (const std::size_t k : b.entries)
      labels.push_back(source.entries()[k].label == data::MinedLabel::kTruePositive ? 1 : 0);
  }
  r.loss = r.entries > 0 ? loss_sum / double(r.entries) : kNaN;
  r.at = eval::count_at(r.scores, labels, config.validation.threshold);
  const double op = eval::operating_threshold(r.scores, labels, r.target_recall);
  r.operating = std::isnan(op) ? eval::BinaryCounts{op} : eval::count_at(r.scores, labels, op);
  return r;
}

ClassifyTrainSummary train_classify(const recipe::ClassifyConfig& config,
                                    const std::filesystem::path& bank,
                                    const std::filesystem::path& out, bool resume,
                                    const std::optional<std::filesystem::path>& init,
                                    c10::Device device) {
  validate(config);
  const auto t0 = std::chrono::steady_clock::now();
  const std::shared_ptr<DistContext> dist =
      DistContext::from_environment(config.trainer.distributed);
  check_run_folder(out, resume, bool(init), dist.get());
  std::vector<data::MinedDetection> entries = data::read_bank(bank);
  // A resumed run sees the bank its checkpoint saw: the first `bank_entries` (the bank is
  // append-only; `mine` may have added more since) and the same held-out flights.
  std::optional<std::vector<std::string>> val_flights;
  if (resume) {
    const Json s = models::read_checkpoint_info(models::last_checkpoint(out)).task_state;
    const std::size_t n = s.value("bank_entries", entries.size());
    if (entries.size() < n)
      input_error(bank.string() + ": holds " + std::to_string(entries.size()) +
                  " entries, the checkpoint's run used " + std::to_string(n));
    const std::string here = std::filesystem::absolute(bank).string();
    if (s.value("bank", here) != here)
      spdlog::warn("resume: the run was trained on {}, now reading {}",
                   s.value("bank", std::string()), here);
    entries.resize(n);
    if (s.contains("val_flights")) val_flights = s["val_flights"].get<std::vector<std::string>>();
  }
  const std::size_t bank_entries = entries.size();
  const BankSplit split = split_bank(entries, config.data.val_fraction, config.data.min_score,
                                     config.seed, val_flights);
  entries.clear();
  auto images = std::make_shared<data::ImageFileCache>(config.data.cache_mb, bank.string());
  // Everything that can fail on the data fails before the run folder is made.
  std::size_t train_pos = 0, train_neg = 0;
  {
    ClsSampleSource probe(split.train, config, images, bank.string());
    probe.check_images();
    ClsSampleSource(split.val, config, images, bank.string()).check_images();
    train_pos = probe.positives(), train_neg = probe.negatives();
    if (train_pos == 0 || train_neg == 0)
      input_error(bank.string() + ": the train flights (" +
                  std::to_string(split.train_flights.size()) + ") hold " +
                  std::to_string(train_pos) + " true and " + std::to_string(train_neg) +
                  " false positives scoring >= data.min_score; the classifier needs both");
  }
  make_run_folder(out, resume, dist.get());
  spdlog::info(
      "train classify: {} train entries ({} TP, {} FP, {} flights), {} val entries ({} "
      "flights) from {}; device {}",
      split.train.size(), train_pos, train_neg, split.train_flights.size(), split.val.size(),
      split.val_flights.size(), bank.string(), device.str());
  if (split.val.empty())
    spdlog::warn(
        "train classify: no held-out flights (data.val_fraction {}, {} flights): no "
        "validation, best.pt is the last checkpoint, and the filter threshold falls back to "
        "validation.threshold",
        config.data.val_fraction, split.train_flights.size());

  ClassifyTask task(config, split, images, bank, bank_entries, device, *dist);
  std::vector<std::unique_ptr<HookBase>> hooks;
  hooks.push_back(std::make_unique<OperatingPointHook>(task));
  const TrainOutcome o = run_training(config, task, out, dist, resume, init, std::move(hooks));
  ClassifyTrainSummary s;
  s.steps = o.steps;
  s.final_loss = o.final_loss;
  s.best_val = o.best_val;
  s.train_entries = std::int64_t(split.train.size());
  s.train_positives = std::int64_t(train_pos);
  s.train_negatives = std::int64_t(train_neg);
  s.train_flights = int(split.train_flights.size());
  s.val_flights = int(split.val_flights.size());
  if (!split.val.empty()) {
    const auto best = models::best_checkpoint(out);
    models::SecondaryClassifier net = models::load_classifier(
        std::filesystem::exists(best) ? best : models::last_checkpoint(out), device);
    s.val = evaluate_entries(net, task.val(), config, device);
  }
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return s;
}

std::string format_summary(const ClassifyTrainSummary& s) {
  std::ostringstream o;
  o << "train classify: " << s.steps << " steps in " << s.seconds << " s, final loss "
    << s.final_loss << ", best val loss " << s.best_val << "; " << s.train_entries
    << " train entries (" << s.train_positives << " TP, " << s.train_negatives << " FP)";
  if (s.val.entries > 0)
    o << "; val (" << s.val.entries << " entries, " << s.val_flights << " flights) P "
      << s.val.at.precision() << " R " << s.val.at.recall() << " at " << s.val.at.threshold
      << ", operating threshold " << s.val.operating.threshold << " (P "
      << s.val.operating.precision() << " R " << s.val.operating.recall() << ", target R "
      << s.val.target_recall << ")";
  else
    o << "; no validation flights";
  return o.str();
}

}  // namespace airtrack::train
