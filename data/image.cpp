#include "data/image.hpp"

#include <spdlog/spdlog.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

std::string describe_type(const cv::Mat& m) {
  const int depth = m.depth();
  const char* d = depth == CV_8U    ? "8-bit"
                  : depth == CV_16U ? "16-bit"
                  : depth == CV_32F ? "32-bit float"
                                    : "non-8-bit";
  return std::string(d) + ", " + std::to_string(m.channels()) + " channel" +
         (m.channels() == 1 ? "" : "s");
}

// The reason an image cannot be used, or empty when it can.
std::string problem(const std::filesystem::path& path, cv::Mat& out) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return "missing";
  try {
    out = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    return std::string("unreadable: ") + e.what();
  }
  if (out.empty()) return "unreadable (not an image OpenCV can decode)";
  if (out.type() != CV_8UC1) return "expected 8-bit grayscale, got " + describe_type(out);
  return {};
}

}  // namespace

cv::Mat read_gray_image(const std::filesystem::path& path, const std::string& what) {
  cv::Mat m;
  const std::string p = problem(path, m);
  if (!p.empty()) input_error(what + ": " + path.string() + ": " + p);
  return m;
}

ImageLoader::ImageLoader(const ReaderConfig& config) : skip_(config.missing_images == "skip") {
  if (config.missing_images != "error" && config.missing_images != "skip")
    config_error("missing_images: expected one of error, skip, got \"" + config.missing_images +
                 "\"");
}

cv::Mat ImageLoader::load(const Flight& flight, const Frame& frame) {
  const std::filesystem::path path = flight.image_path(frame);
  cv::Mat m;
  std::string p = problem(path, m);
  if (p.empty() && (m.cols != flight.width || m.rows != flight.height))
    p = "image is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
        ", the flight's metadata says " + std::to_string(flight.width) + "x" +
        std::to_string(flight.height);
  if (p.empty()) return m;
  const std::string what = "flight " + flight.id + ", frame " + std::to_string(frame.index) + ": " +
                           path.string() + ": " + p;
  if (!skip_) input_error(what + " (set missing_images to \"skip\" to skip such frames)");
  const std::int64_t n = ++skipped_;
  // Every skip for the first few, then sparsely, so a missing folder does not flood the log.
  if (n <= 10 || (n & (n - 1)) == 0) spdlog::warn("skipping image #{}: {}", n, what);
  return {};
}

}  // namespace airtrack::data
