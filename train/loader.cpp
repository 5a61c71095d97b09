#include "train/loader.hpp"

#include <opencv2/imgcodecs.hpp>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/log.hpp"
#include "data/split.hpp"
#include "train/distributed.hpp"
#include "train/trainer.hpp"

namespace airtrack::train {

torch::Tensor pair_tensor(const std::vector<std::pair<cv::Mat, cv::Mat>>& pairs) {
  const int h = pairs.front().first.rows, w = pairs.front().first.cols;
  torch::Tensor t = torch::empty({std::int64_t(pairs.size()), 2, h, w}, torch::kFloat);
  float* data = t.data_ptr<float>();
  for (std::size_t i = 0; i < pairs.size(); ++i)
    for (int c = 0; c < 2; ++c) {
      const cv::Mat& m = c == 0 ? pairs[i].first : pairs[i].second;
      CV_Assert(m.type() == CV_8UC1 && m.rows == h && m.cols == w);
      cv::Mat plane(h, w, CV_32FC1, data + (i * 2 + std::size_t(c)) * std::size_t(h) * w);
      m.convertTo(plane, CV_32F, 1.0 / 255.0);
    }
  return t;
}

void check_run_folder(const std::filesystem::path& out, bool resume, bool init,
                      const DistContext* dist) {
  if (resume && init) usage_error("--resume and --init exclude each other");
  if (resume) {
    if (!std::filesystem::exists(last_checkpoint(out)))
      usage_error("--resume: " + last_checkpoint(out).string() + " does not exist");
  } else if (!dist || dist->is_main()) {
    std::error_code ec;
    if (std::filesystem::exists(out, ec) && std::filesystem::is_directory(out, ec) &&
        !std::filesystem::is_empty(out, ec))
      usage_error(out.string() +
                  ": folder exists and is not empty (pass --resume to continue its run, or "
                  "choose a new --out)");
  }
}

void make_run_folder(const std::filesystem::path& out, bool resume, DistContext* dist) {
  if (!dist || dist->is_main()) {
    if (!resume) prepare_output_dir(out, /*overwrite=*/false);
    add_log_file(out / "log.txt");
  }
  if (dist) dist->barrier("run folder " + out.string());
}

RunData open_run(const std::filesystem::path& out, bool resume, bool init,
                 const std::filesystem::path& data_root, const data::ReaderConfig& reader,
                 double val_fraction, std::int64_t seed, DistContext* dist) {
  check_run_folder(out, resume, init, dist);
  RunData d;
  d.all = data::read_aot(data_root, reader);
  make_run_folder(out, resume, dist);
  data::SplitParams sp;
  sp.val_fraction = val_fraction;
  sp.seed = std::uint64_t(seed);
  const data::Split split = data::split_flights(d.all, sp);
  d.train = data::subset(d.all, split.train);
  d.val = data::subset(d.all, split.val);
  return d;
}

std::mt19937_64 step_rng(std::int64_t seed, std::int64_t step, std::int64_t stream) {
  std::seed_seq seq{std::uint64_t(seed), std::uint64_t(step), std::uint64_t(stream)};
  return std::mt19937_64(seq);
}

FrameCache::FrameCache(const data::Dataset& dataset, const data::ReaderConfig& reader,
                       int budget_mb)
    : dataset_(dataset), loader_(reader), budget_(std::size_t(budget_mb) << 20) {}

cv::Mat FrameCache::load(int flight, int frame) {
  const std::int64_t key = (std::int64_t(flight) << 32) | std::uint32_t(frame);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = cache_.find(key);
    if (it != cache_.end()) return it->second;
  }
  const data::Flight& fl = dataset_.flights[std::size_t(flight)];
  cv::Mat m = loader_.load(fl, fl.frames[std::size_t(frame)]);
  const std::size_t bytes = m.total() * m.elemSize();
  std::lock_guard<std::mutex> lock(mutex_);
  if (!m.empty() && bytes_ + bytes <= budget_ && cache_.emplace(key, m).second) bytes_ += bytes;
  return m;
}

ImageFileCache::ImageFileCache(int budget_mb, std::string owner)
    : owner_(std::move(owner)), budget_(std::size_t(budget_mb) << 20) {}

cv::Mat ImageFileCache::load(const std::string& path) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = cache_.find(path);
    if (it != cache_.end()) return it->second;
  }
  // Decoded outside the lock, so loader threads decode in parallel (two may decode the same
  // file once; the first one cached wins).
  if (!std::filesystem::exists(path)) input_error(owner_ + ": image " + path + " does not exist");
  cv::Mat m = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (m.empty()) input_error(owner_ + ": cannot read image " + path);
  const std::size_t bytes = m.total() * m.elemSize();
  std::lock_guard<std::mutex> lock(mutex_);
  if (bytes_ + bytes <= budget_ && cache_.emplace(path, m).second) bytes_ += bytes;
  return m;
}

}  // namespace airtrack::train
