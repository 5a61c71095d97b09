#include "jobs/chain.hpp"

#include <algorithm>
#include <set>

#include <spdlog/spdlog.h>

#include "core/error.hpp"
#include "data/aot.hpp"
#include "data/check.hpp"
#include "data/split.hpp"
#include "export/bundle_runtime.hpp"
#include "models/checkpoint.hpp"
#include "recipe/classify.hpp"

namespace airtrack::jobs {

ChainModels load_chain_models(const TrackConfig& config, const TrackInputs& inputs,
                              c10::Device device) {
  const models::Inference inference = models::Inference::resolve(config.inference, device);
  ChainModels m;
  m.inference = inference.describe();
  models::CheckpointInfo info;
  models::Detector primary = models::load_detector(inputs.detector, inference.device, &info);
  m.detector_config = recipe::config_of<recipe::DetectConfig>(info, inputs.detector.string());
  models::Detector secondary{nullptr};
  if (inputs.secondary) secondary = models::load_detector(*inputs.secondary, inference.device);
  m.detector = std::make_shared<pipeline::FrameDetector>(primary, secondary, config.decode,
                                                         config.cascade, inference);
  if (inputs.classifier)
    m.classifier = std::make_shared<pipeline::SecondaryFilter>(
        load_secondary_filter(*inputs.classifier, inference, config.classifier_threshold));
  return m;
}

ChainModels load_bundle_chain(const std::filesystem::path& bundle_dir, const TrackConfig& config,
                              c10::Device device) {
  const std::vector<std::string> names = exporter::bundle_model_names(bundle_dir);
  auto has = [&](const char* n) { return std::find(names.begin(), names.end(), n) != names.end(); };
  if (has("secondary"))
    usage_error((bundle_dir / "manifest.json").string() +
                ": has a secondary detector; the cascade runs on LibTorch modules only, so run "
                "it from the run folder (--models RUN --backend libtorch)");
  const models::Inference inference = models::Inference::resolve(config.inference, device);
  ChainModels m;
  m.backend = "torchscript";
  m.inference = inference.describe();
  auto primary = std::make_shared<exporter::BundleModel>(bundle_dir, "primary");
  primary->to(device);
  m.detector_config = config::from_json<recipe::DetectConfig>(
      primary->model().config, (bundle_dir / "manifest.json").string() + ": primary/config");
  m.detector = std::make_shared<pipeline::FrameDetector>(
      [primary](const torch::Tensor& x) { return primary->detect(x); }, config.decode, inference);
  if (has("classifier")) {
    auto cls = std::make_shared<exporter::BundleModel>(bundle_dir, "classifier");
    cls->to(device);
    const auto cc = config::from_json<recipe::ClassifyConfig>(
        cls->model().config, (bundle_dir / "manifest.json").string() + ": classifier/config");
    double threshold = config.classifier_threshold;
    if (threshold < 0)
      threshold = cls->model().threshold("operating").value_or(cc.validation.threshold);
    m.classifier = std::make_shared<pipeline::SecondaryFilter>(
        [cls](const torch::Tensor& x) { return cls->classify(x); }, cc.crops, cc.frames, threshold,
        inference);
  }
  return m;
}

pipeline::SecondaryFilter load_secondary_filter(const std::filesystem::path& checkpoint,
                                                const models::Inference& inference,
                                                double threshold_override) {
  models::CheckpointInfo info;
  models::SecondaryClassifier net = models::load_classifier(checkpoint, inference.device, &info);
  const auto config = recipe::config_of<recipe::ClassifyConfig>(info, checkpoint.string());
  double threshold = config.validation.threshold;
  if (threshold_override >= 0) {
    threshold = threshold_override;
  } else {
    const Json& op = info.task_state.contains("operating") ? info.task_state["operating"] : Json();
    if (op.is_object() && op.contains("threshold") && op["threshold"].is_number()) {
      threshold = op["threshold"].get<double>();
      if (op.value("step", std::int64_t(-1)) != info.step)
        spdlog::warn("{}: its operating threshold {} is from the validation at step {}, not {}",
                     checkpoint.string(), threshold, op.value("step", std::int64_t(-1)), info.step);
    } else {
      spdlog::warn(
          "{}: no operating threshold stored (no validation); using validation.threshold {}",
          checkpoint.string(), threshold);
    }
  }
  return pipeline::SecondaryFilter(std::move(net), config.crops, config.frames, threshold,
                                   inference);
}

ResolvedChain resolve_chain(const ChainSource& source, TrackInputs data, const TrackConfig& config,
                            c10::Device device) {
  ResolvedChain r;
  r.inputs = std::move(data);
  const bool bundle = !source.models.empty() && exporter::is_bundle(source.models);
  if (!source.models.empty()) {
    if (!source.detector.empty() || !source.secondary.empty() || !source.classifier.empty())
      usage_error(
          "--models replaces --detector, --secondary and --classifier; give one or the other");
    if (bundle) {
      r.inputs.detector = source.models;  // describes the run; the networks are loaded below
    } else {
      const TrackInputs run = inputs_from_run(source.models);
      r.inputs.detector = run.detector;
      r.inputs.secondary = run.secondary;
      r.inputs.classifier = run.classifier;
    }
  } else {
    if (source.detector.empty()) usage_error("--detector or --models is required");
    r.inputs.detector = source.detector;
    if (!source.secondary.empty()) r.inputs.secondary = source.secondary;
    if (!source.classifier.empty()) r.inputs.classifier = source.classifier;
  }
  if (!source.aligner.empty()) r.inputs.aligner = source.aligner;
  if (bundle && source.backend == "libtorch")
    usage_error("--backend libtorch needs checkpoints: give the run folder, not the bundle " +
                source.models);
  if (!bundle && source.backend == "torchscript")
    usage_error(
        "--backend torchscript runs a bundle (`airtrack export --run`): give --models "
        "BUNDLE");
  if (bundle) r.models = load_bundle_chain(source.models, config, device);
  return r;
}

TrackInputs inputs_from_run(const std::filesystem::path& run) {
  TrackInputs in;
  in.detector = models::best_checkpoint(run / "detect");
  if (!std::filesystem::exists(in.detector))
    input_error(run.string() + ": no detector run (expected " + in.detector.string() + ")");
  if (const auto s = models::best_checkpoint(run / "secondary"); std::filesystem::exists(s))
    in.secondary = s;
  if (const auto c = models::best_checkpoint(run / "classify"); std::filesystem::exists(c))
    in.classifier = c;
  return in;
}

DetectorData::DetectorData(const recipe::DetectConfig& detector,
                           const std::filesystem::path& data_root, const std::string& split,
                           const std::vector<std::string>& flights, const std::string& alignment,
                           const std::optional<std::filesystem::path>& aligner, int cache_mb,
                           const models::Inference& inference)
    : alignment_(pipeline::resolve_alignment(detector.alignment, alignment, aligner)) {
  dataset_ = data::select_split(data::read_aot(data_root, detector.reader), split, detector.split(),
                                data_root.string());
  if (!flights.empty()) {  // kept in the dataset's order
    for (const std::string& id : flights)
      if (dataset_.find_flight(id) < 0)
        input_error(data_root.string() + ": flights: " + id + " is not a flight of the " + split +
                    " split (" + std::to_string(dataset_.flights.size()) + " flights)");
    const std::set<std::string> wanted(flights.begin(), flights.end());
    std::vector<int> kept;
    for (std::size_t f = 0; f < dataset_.flights.size(); ++f)
      if (wanted.count(dataset_.flights[f].id)) kept.push_back(int(f));
    dataset_ = data::subset(dataset_, kept);
  }
  data::preflight(dataset_, detector.reader, "preflight of " + data_root.string());
  aligner_ = pipeline::make_aligner(alignment_, inference);
  pairs_ = std::make_unique<pipeline::AlignedPairs>(
      dataset_, detector.reader, cache_mb, detector.data.max_frame_gap, alignment_, aligner_.get());
}

}  // namespace airtrack::jobs
