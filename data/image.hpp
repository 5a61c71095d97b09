#pragma once
// Loading frame images, with the missing-image policy of ReaderConfig.

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

#include "data/aot.hpp"
#include "data/dataset.hpp"

namespace airtrack::data {

/// Reads an 8-bit grayscale PNG (or any format OpenCV reads) as CV_8UC1 [H, W]. An input Error
/// naming `what` and the path when the file is missing, unreadable or not 8-bit single-channel.
cv::Mat read_gray_image(const std::filesystem::path& path, const std::string& what = "image");

/// Loads frame images and applies the missing-image policy. Thread-safe: data loader workers
/// may share one.
class ImageLoader {
 public:
  explicit ImageLoader(const ReaderConfig& config = {});

  /// The frame's image, CV_8UC1 [height, width] in pixels. When it is missing, unreadable, not
  /// 8-bit grayscale or not the flight's resolution: an input Error naming flight, frame and
  /// path under "error"; under "skip" an empty Mat, counted in `skipped()` and logged.
  cv::Mat load(const Flight& flight, const Frame& frame);

  /// Images skipped so far (always 0 under "error").
  std::int64_t skipped() const { return skipped_.load(); }

 private:
  bool skip_;
  std::atomic<std::int64_t> skipped_{0};
};

}  // namespace airtrack::data
