#pragma once
// The chain's networks and the detector run they come from, opened as `track`, `eval`, `mine`
// and `eval detect` all need them: the detector and its run's config, the secondary classifier
// with its operating threshold, and the detector run's data (split, alignment, aligned pairs).

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "data/dataset.hpp"
#include "jobs/track.hpp"
#include "models/inference.hpp"
#include "pipeline/aligned_pairs.hpp"
#include "pipeline/aligner.hpp"
#include "pipeline/alignment.hpp"
#include "pipeline/frame_detector.hpp"
#include "pipeline/secondary_filter.hpp"
#include "recipe/detect.hpp"

namespace airtrack::jobs {

/// The chain's networks, loaded: from the checkpoints of TrackInputs (load_chain_models,
/// LibTorch modules) or from elsewhere (a bundle's TorchScript files:
/// load_bundle_chain).
struct ChainModels {
  std::shared_ptr<pipeline::FrameDetector> detector;
  recipe::DetectConfig
      detector_config;  ///< the detector run's: reader, split, alignment, frame gap
  std::shared_ptr<pipeline::SecondaryFilter> classifier;  ///< null: SC off only
  std::string backend = "libtorch";                       ///< what runs them, for the report
  std::string inference;  ///< precision and memory format (models::Inference::describe)
};

/// The networks of `inputs` (checkpoints) on `device`; the classifier threshold is the
/// config's, or the classifier run's operating threshold for -1.
ChainModels load_chain_models(const TrackConfig& config, const TrackInputs& inputs,
                              c10::Device device);

/// The chain's networks from a bundle's TorchScript files (`--backend torchscript` of track and
/// eval, export/bundle_runtime.hpp): the primary detector decoded with `config.decode`, and the
/// classifier when the bundle has one, at config.classifier_threshold or (for -1) the
/// manifest's operating threshold. The detector run's config comes from the manifest. A usage
/// Error for a bundle with a secondary detector: the cascade runs on LibTorch modules only, for
/// now.
ChainModels load_bundle_chain(const std::filesystem::path& bundle_dir, const TrackConfig& config,
                              c10::Device device);

/// The models of a run folder in the demo's layout (jobs/demo.hpp): `detect/` (required),
/// `secondary/`, `classify/` (each `checkpoints/best.pt` when present). The alignment stays the
/// detector run's. An input error naming the folder when it holds no detector.
TrackInputs inputs_from_run(const std::filesystem::path& run);

/// Where the chain's networks come from, as `track` and `eval` are given them: a bundle
/// (`airtrack export --run`) or a run folder in the demo's layout (`models`), or the
/// checkpoints one by one; `backend` "libtorch" (modules from checkpoints) or "torchscript" (a
/// bundle's files), "" for the natural one (torchscript for a bundle, libtorch otherwise).
struct ChainSource {
  std::string models, detector, secondary, classifier, aligner, backend;
};

/// The run's inputs (`data` holds the dataset, split and flight; its model paths are filled
/// from `source`) and, for a bundle, its networks loaded (null otherwise: track() loads the
/// checkpoints). Usage Errors for options that contradict each other.
struct ResolvedChain {
  TrackInputs inputs;
  std::optional<ChainModels> models;
};
ResolvedChain resolve_chain(const ChainSource& source, TrackInputs data, const TrackConfig& config,
                            c10::Device device);

/// The chain's filter from a checkpoint: its config's crops and frames, and threshold =
/// `threshold_override` when >= 0, else the operating threshold stored with the checkpoint
/// (its validation's), else the config's validation.threshold (with a warning). The network
/// runs under `inference` (device, precision, memory format).
pipeline::SecondaryFilter load_secondary_filter(const std::filesystem::path& checkpoint,
                                                const models::Inference& inference = {},
                                                double threshold_override = -1);

/// The frames a detector stage runs over, opened as the detector run would: its reader, the
/// flights of `split` ("all", or the run's "train" or "val": data::select_split with the run's
/// split), only `flights` when not empty (an input Error naming an id that is not in the
/// split), the alignment resolved (pipeline::resolve_alignment: `alignment` "detector" = the
/// run's; an `aligner` checkpoint selects FlowNet) with its Aligner (FlowNet under `inference`),
/// and the aligned pairs with `cache_mb` of decoded frames. Not copyable: the pairs refer to the
/// dataset.
class DetectorData {
 public:
  DetectorData(const recipe::DetectConfig& detector, const std::filesystem::path& data_root,
               const std::string& split, const std::vector<std::string>& flights,
               const std::string& alignment, const std::optional<std::filesystem::path>& aligner,
               int cache_mb, const models::Inference& inference);
  DetectorData(const DetectorData&) = delete;
  DetectorData& operator=(const DetectorData&) = delete;

  const data::Dataset& dataset() const { return dataset_; }
  const pipeline::DetectAlignConfig& alignment() const { return alignment_; }
  /// Null for alignment modes truth and none.
  pipeline::Aligner* aligner() const { return aligner_.get(); }
  pipeline::AlignedPairs& pairs() { return *pairs_; }

 private:
  data::Dataset dataset_;
  pipeline::DetectAlignConfig alignment_;
  std::unique_ptr<pipeline::Aligner> aligner_;
  std::unique_ptr<pipeline::AlignedPairs> pairs_;
};

}  // namespace airtrack::jobs
