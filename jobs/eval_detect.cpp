#include "jobs/eval_detect.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>

#include <torch/torch.h>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "jobs/chain.hpp"
#include "models/checkpoint.hpp"
#include "models/decode.hpp"
#include "pipeline/aligned_pairs.hpp"
#include "pipeline/frame_detector.hpp"
#include "pipeline/secondary_filter.hpp"
#include "recipe/detect.hpp"

namespace airtrack::jobs {

DetectEvalResult evaluate_detector(const std::filesystem::path& checkpoint,
                                   const std::filesystem::path& data_root,
                                   const DetectEvalOptions& options, c10::Device device) {
  if (options.split != "val" && options.split != "all")
    usage_error("--split: expected val or all, got " + options.split);
  models::CheckpointInfo info;
  const models::Detector net = models::load_detector(checkpoint, device, &info);
  const auto config = recipe::config_of<recipe::DetectConfig>(info, checkpoint.string());
  DetectorData run_data(config, data_root, options.split, {}, options.alignment,
                        options.aligner.empty()
                            ? std::nullopt
                            : std::optional<std::filesystem::path>(options.aligner),
                        config.data.cache_mb, device);
  if (run_data.dataset().flights.empty())
    usage_error(data_root.string() + ": the run held out no flights (data.val_fraction " +
                std::to_string(config.data.val_fraction) + "); use --split all");
  pipeline::AlignedPairs& pairs = run_data.pairs();
  eval::DetectionMetricsParams params = config.validation.metrics;
  const double threshold =
      options.score_threshold >= 0 ? options.score_threshold : params.score_threshold;
  models::DecodeOptions decode = config.validation.decode;
  decode.threshold = std::min({decode.threshold, threshold, 0.1});
  params.score_threshold = decode.threshold;  // count low scores too, for the sweep
  eval::DetectionCounter counter(params), sc_counter(params);
  // The chain's detector stage: the primary alone or the cascade, fp32 with batch norm folded.
  const models::Detector secondary = options.secondary.empty()
                                         ? models::Detector{nullptr}
                                         : models::load_detector(options.secondary, device);
  pipeline::FrameDetector detector(net, secondary, decode, options.cascade,
                                   models::Inference(device));
  std::unique_ptr<pipeline::SecondaryFilter> classifier;
  if (!options.classifier.empty())
    classifier = std::make_unique<pipeline::SecondaryFilter>(load_secondary_filter(
        options.classifier, models::Inference(device), options.classifier_threshold));
  const std::size_t n = options.max_frames > 0
                            ? std::min(pairs.size(), std::size_t(options.max_frames))
                            : pairs.size();
  Progress progress("eval detect", std::int64_t(n), "frames");
  double seconds = 0, sc_seconds = 0;
  torch::NoGradGuard no_grad;
  pipeline::detect_full_frames(
      pairs, pipeline::evenly_spaced(pairs.size(), n),
      [&](const torch::Tensor& x) {
        const auto t0 = std::chrono::steady_clock::now();
        std::vector<Detection> dets = detector.detect(x);
        seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        return dets;
      },
      [&](const pipeline::AlignedFrame& f, const std::vector<Detection>& dets,
          const std::vector<data::Object>& objects) {
        counter.add_frame(dets, objects, f.flight);
        if (classifier) {
          const auto t0 = std::chrono::steady_clock::now();
          const std::vector<Detection> kept = classifier->filter(f.cur, f.warped, dets);
          sc_seconds +=
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
          sc_counter.add_frame(kept, objects, f.flight);
        }
        progress.advance();
      });
  progress.finish();
  DetectEvalResult r;
  r.metrics = counter.metrics(threshold);
  for (int k = 1; k <= 9; ++k)
    if (0.1 * k >= decode.threshold - 1e-12) r.sweep.push_back(counter.metrics(0.1 * k));
  r.flights = int(run_data.dataset().flights.size());
  r.alignment = run_data.alignment().mode;
  r.ms_per_frame = n ? 1000 * seconds / double(n) : 0;
  r.secondary = options.secondary;
  r.cascade = options.cascade;
  if (classifier) {
    r.has_sc = true;
    r.sc_on = sc_counter.metrics(threshold);
    for (const eval::DetectionMetrics& m : r.sweep)
      r.sc_on_sweep.push_back(sc_counter.metrics(m.score_threshold));
    r.classifier_threshold = classifier->threshold();
    r.classifier_ms_per_frame = n ? 1000 * sc_seconds / double(n) : 0;
  }
  return r;
}

Json to_json(const DetectEvalResult& r) {
  Json j = eval::to_json(r.metrics);
  j["flights"] = r.flights;
  j["alignment"] = r.alignment;
  j["ms_per_frame"] = r.ms_per_frame;
  if (!r.secondary.empty()) {
    j["secondary"] = r.secondary;
    j["cascade"] = {{"crop_size", r.cascade.crop_size},
                    {"top_k", r.cascade.top_k},
                    {"primary_threshold", r.cascade.primary_threshold}};
  }
  j["sweep"] = Json::array();
  for (const eval::DetectionMetrics& m : r.sweep) j["sweep"].push_back(eval::to_json(m));
  if (r.has_sc) {
    Json sc = eval::to_json(r.sc_on);
    sc["classifier_threshold"] = r.classifier_threshold;
    sc["classifier_ms_per_frame"] = r.classifier_ms_per_frame;
    sc["sweep"] = Json::array();
    for (const eval::DetectionMetrics& m : r.sc_on_sweep) sc["sweep"].push_back(eval::to_json(m));
    j["sc_on"] = sc;
  }
  return j;
}

std::string format_sweep(const std::vector<eval::DetectionMetrics>& sweep,
                         const std::vector<eval::DetectionMetrics>& sc_on) {
  auto cell = [](double v) {
    char b[16];
    if (std::isnan(v))
      std::snprintf(b, sizeof b, "%9s", "-");
    else
      std::snprintf(b, sizeof b, "%9.4f", v);
    return std::string(b);
  };
  std::string out = sc_on.empty()
                        ? "threshold        P        R     FPPI\n"
                        : "          |         SC off           |          SC on\n"
                          "threshold        P        R     FPPI        P        R     FPPI\n";
  for (std::size_t i = 0; i < sweep.size(); ++i) {
    const eval::DetectionMetrics& m = sweep[i];
    char t[16];
    std::snprintf(t, sizeof t, "%9.2f", m.score_threshold);
    out += std::string(t) + cell(m.precision) + cell(m.recall) + cell(m.fppi);
    if (i < sc_on.size())
      out += cell(sc_on[i].precision) + cell(sc_on[i].recall) + cell(sc_on[i].fppi);
    out += "\n";
  }
  return out;
}

}  // namespace airtrack::jobs
