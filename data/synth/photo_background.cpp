#include "data/synth/photo_background.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "data/synth/footage_background.hpp"

namespace airtrack::data::synth {

namespace fs = std::filesystem;

std::vector<fs::path> list_photos(const fs::path& folder, const std::string& field) {
  std::error_code ec;
  if (!fs::is_directory(folder, ec))
    input_error(field + ": " + folder.string() + " is not a folder");
  std::vector<fs::path> photos;
  for (auto it = fs::recursive_directory_iterator(folder, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    std::string ext = it->path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return char(std::tolower(c)); });
    for (const char* e : {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm"})
      if (ext == e) photos.push_back(it->path());
  }
  if (ec) input_error(field + ": " + folder.string() + ": " + ec.message());
  if (photos.empty())
    input_error(field + ": " + folder.string() +
                " holds no image (.png, .jpg, .jpeg, .bmp, .tif, .tiff, .webp, .pgm)");
  std::sort(photos.begin(), photos.end());
  return photos;
}

cv::Mat photo_canvas(const fs::path& path, cv::Size size) {
  const cv::Mat photo = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
  if (photo.empty() || photo.cols < 2 || photo.rows < 2)
    input_error("background photo " + path.string() + ": cannot decode it as an image");
  return apply_fit(photo, cover_fit(photo.size(), size), size);
}

double estimate_noise_sigma(const cv::Mat& gray) {
  if (gray.cols < 3 || gray.rows < 3) return 0;
  cv::Mat f;
  gray.convertTo(f, CV_64F);
  const cv::Matx33d mask(1, -2, 1, -2, 4, -2, 1, -2, 1);
  cv::Mat r;
  cv::filter2D(f, r, CV_64F, mask, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
  const cv::Rect inner(1, 1, gray.cols - 2, gray.rows - 2);
  const double sum = cv::norm(r(inner), cv::NORM_L1);
  return std::sqrt(M_PI / 2) * sum / (6.0 * double(inner.width) * double(inner.height));
}

double topped_up_sigma(double target, double existing) {
  return std::sqrt(std::max(0.0, target * target - existing * existing));
}

double local_background(const cv::Mat& clean16, const cv::Rect2d& box) {
  CV_Assert(clean16.type() == CV_16U);
  const double grow = std::max(2.0, std::max(box.width, box.height));
  const cv::Rect image(0, 0, clean16.cols, clean16.rows);
  const cv::Rect outer = cv::Rect(int(std::floor(box.x - grow)), int(std::floor(box.y - grow)),
                                  int(std::ceil(box.width + 2 * grow)) + 1,
                                  int(std::ceil(box.height + 2 * grow)) + 1) &
                         image;
  if (outer.empty()) return 0;
  const cv::Rect inner = cv::Rect(int(std::floor(box.x)), int(std::floor(box.y)),
                                  int(std::ceil(box.width)) + 1, int(std::ceil(box.height)) + 1) &
                         outer;
  const double all = cv::sum(clean16(outer))[0];
  const double in = inner.empty() ? 0.0 : cv::sum(clean16(inner))[0];
  const double n = double(outer.area()) - double(inner.area());
  const double mean = n > 0 ? (all - in) / n : all / double(outer.area());
  return mean / 256.0;
}

double composite_level(double background, double contrast, double transmission) {
  const double c = std::clamp(contrast, 0.0, 1.0) * std::clamp(transmission, 0.0, 1.0);
  return background >= 128 ? background * (1 - c) : background + c * (255 - background);
}

}  // namespace airtrack::data::synth
