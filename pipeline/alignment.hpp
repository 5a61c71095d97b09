#pragma once
// How every detector stage aligns frame t-1 onto frame t (detector training and validation,
// `mine`, `track`, `eval`): the alignment config a detector run is trained with, the override a
// chain stage may give, and the Aligner it builds (pipeline/aligner.hpp).

#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "core/config.hpp"
#include "models/inference.hpp"
#include "pipeline/aligner.hpp"

namespace airtrack::pipeline {

/// How frame t-1 is aligned onto frame t. "truth": the generator's ground homography from the
/// sidecar (generated data only; the ablation baseline); "lk": Lucas-Kanade + RANSAC affine;
/// "flownet": a trained FlowNet (`checkpoint`), falling back as pipeline::Aligner does; "none":
/// no warp.
struct DetectAlignConfig {
  std::string mode = "truth";
  std::string checkpoint;  ///< `train align` checkpoint, for mode "flownet"
  AlignerParams aligner;

  template <class V>
  void fields(V& v) {
    v("mode", mode, config::one_of({"truth", "lk", "flownet", "none"}));
    v("checkpoint", checkpoint);
    v("aligner", aligner);
  }
};

/// The alignment a chain stage runs with: "onboard" (an aligner the drone has: the detector
/// run's FlowNet when it was trained with one, else LK; never the generator's truth), the
/// detector's own (`mode` "detector": truth for a detector trained on truth), or `mode`; an
/// `aligner` checkpoint selects "flownet" with it. A config error for "flownet" without one.
DetectAlignConfig resolve_alignment(const DetectAlignConfig& trained, const std::string& mode,
                                    const std::optional<std::filesystem::path>& aligner);

/// The estimator of modes lk and flownet (null for truth and none). FlowNet runs under
/// `inference` (a device alone: fp32 NCHW there; the chain's jobs pass their own precision).
std::unique_ptr<Aligner> make_aligner(const DetectAlignConfig& config,
                                      const models::Inference& inference);
}  // namespace airtrack::pipeline
