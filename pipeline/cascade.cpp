#include "pipeline/cascade.hpp"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

namespace airtrack::pipeline {

namespace {

/// Crop origin along one axis: centred, then clamped into [0, length - crop] when it fits.
int crop_origin(double centre, int length, int crop) {
  if (length < crop) return 0;
  const int origin = static_cast<int>(std::floor(centre - crop / 2.0 + 0.5));
  return std::clamp(origin, 0, length - crop);
}

}  // namespace

cv::Rect cascade_crop(cv::Point2d centre, cv::Size frame, int crop_size) {
  return {crop_origin(centre.x, frame.width, crop_size),
          crop_origin(centre.y, frame.height, crop_size), crop_size, crop_size};
}

std::vector<Detection> map_crop_detections(const std::vector<std::vector<Detection>>& per_crop,
                                           const std::vector<cv::Rect>& crops, cv::Size frame,
                                           double merge_iou) {
  TORCH_CHECK(per_crop.size() == crops.size(), "map_crop_detections: ", per_crop.size(),
              " detection lists for ", crops.size(), " crops");
  std::vector<Detection> all;
  for (std::size_t k = 0; k < crops.size(); ++k) {
    for (Detection d : per_crop[k]) {
      d.box.x += crops[k].x;
      d.box.y += crops[k].y;
      const double cx = d.box.cx(), cy = d.box.cy();
      // A centre in a crop's zero padding, or in a crop that runs past the frame, is no object.
      if (cx < 0 || cy < 0 || cx >= frame.width || cy >= frame.height) continue;
      all.push_back(d);
    }
  }
  std::stable_sort(all.begin(), all.end(),
                   [](const Detection& a, const Detection& b) { return a.score > b.score; });
  std::vector<Detection> kept;
  for (const Detection& d : all) {
    const bool duplicate = std::any_of(kept.begin(), kept.end(), [&](const Detection& k) {
      return iou(k.box, d.box) >= merge_iou;
    });
    if (!duplicate) kept.push_back(d);
  }
  return kept;
}

CascadeDetector::CascadeDetector(models::Detector primary, models::Detector secondary,
                                 CascadeOptions options, const models::Inference& inference)
    : primary_(std::move(primary)),
      secondary_(std::move(secondary)),
      options_(std::move(options)),
      inference_(inference) {
  TORCH_CHECK(!primary_.is_empty() && !secondary_.is_empty(),
              "CascadeDetector: both detectors are required");
  for (auto* net : {&primary_, &secondary_}) models::prepare(**net, inference_);
}

std::vector<cv::Rect> CascadeDetector::crops_for(const models::DetectorOutput& primary_out,
                                                 cv::Size frame) const {
  const models::DecodeOptions peaks{options_.top_k, options_.primary_threshold};
  const std::vector<std::vector<Detection>> found = models::decode(primary_out, peaks);
  std::vector<cv::Rect> crops;
  for (const Detection& d : found.at(0))
    crops.push_back(cascade_crop({d.box.cx(), d.box.cy()}, frame, options_.crop_size));
  return crops;
}

std::vector<Detection> CascadeDetector::detect(const torch::Tensor& input) {
  TORCH_CHECK(input.dim() == 4 && input.size(0) == 1 && input.size(1) == 2,
              "CascadeDetector: expected [1, 2, H, W], got ", input.sizes());
  torch::NoGradGuard no_grad;
  const torch::Tensor x = input.to(inference_.device, torch::kFloat);
  const int height = static_cast<int>(x.size(2)), width = static_cast<int>(x.size(3));
  const cv::Size frame(width, height);
  auto primary = [this](const torch::Tensor& t) { return primary_->forward(t); };
  auto secondary = [this](const torch::Tensor& t) { return secondary_->forward(t); };
  const std::vector<cv::Rect> crops = crops_for(models::infer(inference_, primary, x), frame);
  if (crops.empty()) return {};

  const int c = options_.crop_size;
  torch::Tensor batch = torch::zeros({std::int64_t(crops.size()), 2, c, c}, x.options());
  for (std::size_t k = 0; k < crops.size(); ++k) {
    // The part of the crop inside the frame; the rest stays zero (frame shorter than the crop).
    const cv::Rect r = crops[k];
    const int h = std::min(c, height - r.y), w = std::min(c, width - r.x);
    batch[k].slice(1, 0, h).slice(2, 0, w).copy_(
        x[0].slice(1, r.y, r.y + h).slice(2, r.x, r.x + w));
  }
  return map_crop_detections(
      models::decode(models::infer(inference_, secondary, batch), options_.secondary_decode), crops,
      frame, options_.merge_iou);
}

}  // namespace airtrack::pipeline
