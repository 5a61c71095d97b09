#include "pipeline/frame_detector.hpp"

#include "core/error.hpp"

namespace airtrack::pipeline {

FrameDetector::FrameDetector(models::Detector primary, models::Detector secondary,
                             const models::DecodeOptions& decode, CascadeOptions cascade,
                             const models::Inference& inference)
    : inference_(inference), decode_(decode) {
  if (secondary) {
    cascade.secondary_decode = decode_;
    cascade_ = std::make_unique<CascadeDetector>(primary, secondary, cascade, inference);
  } else {
    models::prepare(*primary, inference_);
    primary_ = [primary](const torch::Tensor& x) mutable { return primary->forward(x); };
  }
}

FrameDetector::FrameDetector(ForwardFn forward, const models::DecodeOptions& decode,
                             const models::Inference& inference)
    : inference_(inference), decode_(decode), primary_(std::move(forward)) {
  if (!primary_) usage_error("FrameDetector: no network");
}

std::vector<Detection> FrameDetector::detect(const torch::Tensor& input) {
  if (cascade_) return cascade_->detect(input);
  return models::decode(models::infer(inference_, primary_, input), decode_)[0];
}

}  // namespace airtrack::pipeline
