#include "train/detect_miner.hpp"

#include <algorithm>
#include <set>

#include <unistd.h>

#include <spdlog/spdlog.h>

#include "core/error.hpp"
#include "eval/match.hpp"
#include "models/decode.hpp"

namespace airtrack::train {

HardNegativeMiner::HardNegativeMiner(const recipe::DetectConfig& config, const DetSource& train,
                                     const std::filesystem::path& bank_file,
                                     std::shared_ptr<DistContext> dist)
    : config_(config), train_(train), dist_(std::move(dist)) {
  open_bank(bank_file);
}

HardNegativeMiner::~HardNegativeMiner() {
  stop();
  bank_.reset();
  std::error_code ec;
  if (!mirror_.empty()) std::filesystem::remove(mirror_, ec);
}

void HardNegativeMiner::stop() {
  {
    std::lock_guard<std::mutex> lock(mined_mutex_);
    stopping_ = true;
  }
  mined_cv_.notify_all();
}

/// Adds the false positives of a mined bank (`airtrack mine`) on this run's train flights to
/// the hard-negative share, eligible from the first step. Only the bank's first `count`
/// entries when given (a resume replays what the checkpoint saw); the bank is read and closed.
void HardNegativeMiner::use_mined(const std::filesystem::path& file,
                                  std::optional<std::size_t> count) {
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

Json HardNegativeMiner::state() const {
  Json j{{"bank_size", bank_->size()}};
  if (!mined_file_.empty()) {
    j["mined_bank"] = mined_file_.string();
    j["mined_entries"] = mined_entries_;
  }
  return j;
}
void HardNegativeMiner::restore(const Json& s) {
  if (s.contains("mined_bank")) {
    const std::filesystem::path file = s["mined_bank"].get<std::string>();
    if (!mined_file_.empty() && mined_file_ != file)
      usage_error("--bank " + mined_file_.string() + ": the run was trained with " + file.string());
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

/// A false positive found before `cutoff` (a bank shared with `mine` holds true positives
/// too, and entries of `mine` runs, step -1, are always eligible).
bool HardNegativeMiner::hard_negative(const data::MinedDetection& e, std::int64_t cutoff) {
  return e.label == data::MinedLabel::kFalsePositive && e.step < cutoff;
}

/// Epoch e's batches sample only the entries found before epoch e began.
std::int64_t HardNegativeMiner::epoch_start(std::int64_t step) const {
  return step / config_.trainer.steps_per_epoch * config_.trainer.steps_per_epoch;
}

std::size_t HardNegativeMiner::eligible_count(std::int64_t step) const {
  const std::int64_t cutoff = epoch_start(step);
  const std::vector<data::MinedDetection> all = bank_->snapshot();
  return mined_.size() +
         std::size_t(std::count_if(all.begin(), all.end(), [&](const data::MinedDetection& e) {
           return hard_negative(e, cutoff);
         }));
}

/// The entries a batch of `step` may sample, once the steps before its epoch are mined.
std::vector<data::MinedDetection> HardNegativeMiner::eligible(std::int64_t step) {
  const std::int64_t cutoff = epoch_start(step);
  {
    std::unique_lock<std::mutex> lock(mined_mutex_);
    mined_cv_.wait(lock, [&] { return stopping_ || through_ >= cutoff - 1; });
    if (stopping_) throw std::runtime_error("train detect: stopping");
  }
  std::vector<data::MinedDetection> all = bank_->snapshot();
  all.erase(
      std::remove_if(all.begin(), all.end(),
                     [&](const data::MinedDetection& e) { return !hard_negative(e, cutoff); }),
      all.end());
  return all;
}

void HardNegativeMiner::mined_through(std::int64_t step) {
  {
    std::lock_guard<std::mutex> lock(mined_mutex_);
    through_ = step;
  }
  mined_cv_.notify_all();
}

/// Detections over the mining threshold that match no object of their crop, inside the
/// frame, go into the bank in frame pixels (paper IV).
void HardNegativeMiner::mine(const models::DetectorOutput& out, const DetBatch& b,
                             std::int64_t step) {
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
      const Box box = c.window.to_frame(dets[i][k].box);
      const double cx = box.cx(), cy = box.cy();
      if (cx < 0 || cy < 0 || cx >= fl.width || cy >= fl.height) continue;  // padding
      const data::FramePair& fp = train_.pair_of(c.flight, c.frame);
      Detection d = dets[i][k];
      d.box = box;
      data::MinedDetection e =
          data::mined_detection(fl, fp.prev, fp.cur, d, c.prev_to_cur, step, "train detect");
      found.push_back(std::move(e));
    }
  }
  // Each rank mined its shard; every rank adds all of them, in rank order (= the order of the
  // global batch, as the single process mines it), so the banks, and the batches drawn from
  // them, stay identical; only rank 0's is the run's file.
  if (dist_->active()) found = gather(found);
  if (!found.empty()) bank_->add(found);
}

/// Every rank's `found`, concatenated in rank order (CBOR through an all-gather of bytes).
std::vector<data::MinedDetection> HardNegativeMiner::gather(
    const std::vector<data::MinedDetection>& found) {
  Json local = Json::array();
  for (const data::MinedDetection& e : found)
    local.push_back({e.flight_id, e.frame, e.box.x, e.box.y, e.box.w, e.box.h, e.score, e.step,
                     int(e.label), int(e.object_class), e.range_m, e.source, e.image, e.prev_image,
                     e.prev_to_cur});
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
void HardNegativeMiner::open_bank(const std::filesystem::path& file) {
  if (dist_->is_main()) bank_ = std::make_unique<data::HardNegativeBank>(file);
  dist_->barrier("hard-negative bank");
  if (dist_->is_main()) return;
  mirror_ =
      std::filesystem::temp_directory_path() / ("airtrack-bank-" + std::to_string(::getpid()) +
                                                "-rank" + std::to_string(dist_->rank()) + ".bank");
  std::filesystem::copy_file(file, mirror_, std::filesystem::copy_options::overwrite_existing);
  bank_ = std::make_unique<data::HardNegativeBank>(mirror_);
}

}  // namespace airtrack::train
