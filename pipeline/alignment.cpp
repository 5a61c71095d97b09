#include "pipeline/alignment.hpp"

#include "core/error.hpp"
#include "models/checkpoint.hpp"

namespace airtrack::pipeline {

DetectAlignConfig resolve_alignment(const DetectAlignConfig& trained, const std::string& mode,
                                    const std::optional<std::filesystem::path>& aligner) {
  DetectAlignConfig a = trained;
  if (mode == "onboard") {
    // What the drone can run: the detector run's FlowNet when it trained with one, else LK.
    if (a.mode != "flownet" || a.checkpoint.empty()) a.mode = "lk";
  } else if (mode != "detector") {
    a.mode = mode;
  }
  if (aligner) {
    a.mode = "flownet";
    a.checkpoint = aligner->string();
  }
  if (a.mode == "flownet" && a.checkpoint.empty())
    config_error("alignment: \"flownet\" needs --aligner <`train align` checkpoint>");
  return a;
}

std::unique_ptr<Aligner> make_aligner(const DetectAlignConfig& c,
                                      const models::Inference& inference) {
  if (c.mode == "lk") return std::make_unique<Aligner>(c.aligner);
  if (c.mode == "flownet")
    return std::make_unique<Aligner>(
        c.aligner, models::load_flownet(c.checkpoint, inference.device), inference);
  return nullptr;
}

}  // namespace airtrack::pipeline
