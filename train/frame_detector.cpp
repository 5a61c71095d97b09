#include "train/frame_detector.hpp"

#include "core/error.hpp"
#include "data/split.hpp"

namespace airtrack::train {

data::Dataset select_split(const data::Dataset& all, const std::string& split,
                           const DetectConfig& detector) {
  if (split == "all") return all;
  if (split != "train" && split != "val")
    config_error("split: expected all, train or val, got '" + split + "'");
  data::SplitParams sp;
  sp.val_fraction = detector.data.val_fraction;
  sp.seed = std::uint64_t(detector.data.split_seed_for(detector.seed));
  const data::Split s = data::split_flights(all, sp);
  // Not data::subset: an empty list there means every flight.
  data::Dataset out;
  out.roots = all.roots;
  for (const int f : split == "val" ? s.val : s.train) out.flights.push_back(all.flights[std::size_t(f)]);
  return out;
}

FrameDetector::FrameDetector(const std::filesystem::path& primary,
                             const std::optional<std::filesystem::path>& secondary,
                             const models::DecodeOptions& decode, pipeline::CascadeOptions cascade,
                             const models::Inference& inference, DetectConfig* primary_config)
    : inference_(inference), decode_(decode) {
  models::Detector net = load_detector(primary, inference.device, primary_config);
  if (secondary) {
    cascade.secondary_decode = decode_;
    cascade_ = std::make_unique<pipeline::CascadeDetector>(
        net, load_detector(*secondary, inference.device), cascade, inference);
  } else {
    models::prepare(*net, inference_);
    primary_ = [net](const torch::Tensor& x) mutable { return net->forward(x); };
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

}  // namespace airtrack::train
