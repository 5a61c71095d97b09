#include "train/frame_detector.hpp"

namespace airtrack::train {

FrameDetector::FrameDetector(const std::filesystem::path& primary,
                             const std::optional<std::filesystem::path>& secondary,
                             const models::DecodeOptions& decode, pipeline::CascadeOptions cascade,
                             c10::Device device, DetectConfig* primary_config)
    : device_(device), decode_(decode) {
  models::Detector net = load_detector(primary, device, primary_config);
  if (secondary) {
    cascade.secondary_decode = decode_;
    cascade_ = std::make_unique<pipeline::CascadeDetector>(net, load_detector(*secondary, device),
                                                           cascade, device);
  } else {
    primary_ = net;
  }
}

std::vector<Detection> FrameDetector::detect(const torch::Tensor& input) {
  if (cascade_) return cascade_->detect(input);
  return models::decode(primary_->forward(input.to(device_)), decode_)[0];
}

}  // namespace airtrack::train
