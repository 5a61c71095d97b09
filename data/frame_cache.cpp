#include "data/frame_cache.hpp"

#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"

namespace airtrack::data {

FrameCache::FrameCache(const Dataset& dataset, const ReaderConfig& reader, int budget_mb)
    : dataset_(dataset), loader_(reader), budget_(std::size_t(budget_mb) << 20) {}

cv::Mat FrameCache::load(int flight, int frame) {
  const std::int64_t key = (std::int64_t(flight) << 32) | std::uint32_t(frame);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = cache_.find(key);
    if (it != cache_.end()) return it->second;
    if (skipped_.count(key)) return {};
  }
  const Flight& fl = dataset_.flights[std::size_t(flight)];
  cv::Mat m = loader_.load(fl, fl.frames[std::size_t(frame)]);
  const std::size_t bytes = m.total() * m.elemSize();
  std::lock_guard<std::mutex> lock(mutex_);
  if (m.empty())
    skipped_.insert(key);
  else if (bytes_ + bytes <= budget_ && cache_.emplace(key, m).second)
    bytes_ += bytes;
  return m;
}

std::int64_t FrameCache::skipped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return std::int64_t(skipped_.size());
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

}  // namespace airtrack::data
