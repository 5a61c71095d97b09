#pragma once
// Decoded frames kept in memory for the jobs that read the same frames again and again
// (training loaders, the aligned pairs of every detector stage, classifier crops).

#include <cstdint>
#include <map>
#include <mutex>
#include <set>
#include <string>

#include <opencv2/core.hpp>

#include "data/aot.hpp"
#include "data/dataset.hpp"
#include "data/image.hpp"

namespace airtrack::data {

/// Decoded frames of one dataset kept in memory up to a byte budget (PNG decoding of full frames
/// otherwise dominates small steps). Thread-safe; the returned Mats are shared and read-only.
class FrameCache {
 public:
  FrameCache(const Dataset& dataset, const ReaderConfig& reader, int budget_mb);
  /// Frame `frame` of flight `flight` (indices into the dataset), CV_8UC1; empty when the
  /// reader's missing-image policy skipped it (a skipped frame is not decoded again).
  cv::Mat load(int flight, int frame);
  const Dataset& dataset() const { return dataset_; }
  /// Distinct frames skipped so far (reader.missing_images "skip"; always 0 under "error").
  std::int64_t skipped() const;

 private:
  const Dataset& dataset_;
  ImageLoader loader_;
  std::size_t budget_;
  mutable std::mutex mutex_;
  std::map<std::int64_t, cv::Mat> cache_;
  std::set<std::int64_t> skipped_;
  std::size_t bytes_ = 0;
};

/// Decoded grey images by file path (data named by path, e.g. the frames of bank entries), kept in
/// memory up to a byte budget; once full, further images are decoded on every load. Thread-safe;
/// the returned Mats are shared and read-only.
class ImageFileCache {
 public:
  /// `owner` names what refers to the files in error messages (e.g. the bank file).
  ImageFileCache(int budget_mb, std::string owner);
  /// The image at `path` as CV_8UC1 (cv::imread grayscale); an input Error naming the path and
  /// the owner when it is missing or unreadable.
  cv::Mat load(const std::string& path);

 private:
  std::string owner_;
  std::size_t budget_;
  std::mutex mutex_;
  std::map<std::string, cv::Mat> cache_;
  std::size_t bytes_ = 0;
};

}  // namespace airtrack::data
