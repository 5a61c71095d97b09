#include "jobs/mine.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <set>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/failpoint.hpp"
#include "core/progress.hpp"
#include "data/hard_negative_bank.hpp"
#include "data/split.hpp"
#include "jobs/chain.hpp"
#include "models/checkpoint.hpp"
#include "models/decode.hpp"
#include "models/input.hpp"
#include "recipe/detect.hpp"

namespace airtrack::jobs {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// CRC-32 of a file's bytes, as 8 hex digits; an input error naming a missing file.
std::string file_crc(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) input_error(file.string() + ": cannot read the checkpoint");
  std::uint32_t crc = 0;
  std::vector<char> buffer(1 << 20);
  while (in) {
    in.read(buffer.data(), std::streamsize(buffer.size()));
    crc = data::crc32(buffer.data(), std::size_t(in.gcount()), crc);
  }
  char hex[9];
  std::snprintf(hex, sizeof hex, "%08x", crc);
  return hex;
}

std::string threshold_text(double t) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", t);
  return b;
}

}  // namespace

std::string model_source(const std::filesystem::path& detector,
                         const std::optional<std::filesystem::path>& secondary) {
  std::string s = detector.string() + "#" + file_crc(detector);
  if (secondary) s += "+" + secondary->string() + "#" + file_crc(*secondary);
  return s;
}

void validate(const MineConfig& config) {
  eval::validate(config.match);
  for (std::size_t i = 1; i < config.summary_thresholds.size(); ++i)
    if (!(config.summary_thresholds[i] > config.summary_thresholds[i - 1]))
      config_error("summary_thresholds: must be ascending, got " +
                   threshold_text(config.summary_thresholds[i]) + " after " +
                   threshold_text(config.summary_thresholds[i - 1]));
}

MineSummary mine(const MineConfig& config, const MineInputs& inputs, c10::Device device) {
  validate(config);
  const auto t0 = Clock::now();
  MineSummary s;
  s.source = model_source(inputs.detector, inputs.secondary);
  // A frame is done for this model at this threshold; a lower threshold is a new pass.
  const std::string mark_source = s.source + "@" + threshold_text(config.threshold);

  models::DecodeOptions decode;
  decode.top_k = config.top_k;
  decode.threshold = config.threshold;
  const models::Inference inference = models::Inference::resolve(config.inference, device);
  spdlog::info("mine: detector {}", inference.describe());
  models::CheckpointInfo info;
  models::Detector primary = models::load_detector(inputs.detector, inference.device, &info);
  const auto detector_config =
      recipe::config_of<recipe::DetectConfig>(info, inputs.detector.string());
  models::Detector secondary{nullptr};
  if (inputs.secondary) secondary = models::load_detector(*inputs.secondary, inference.device);
  pipeline::FrameDetector detector(primary, secondary, decode, config.cascade, inference);
  DetectorData run_data(detector_config, inputs.data, config.split, config.flights,
                        config.alignment, inputs.aligner, detector_config.data.cache_mb, inference);
  const data::Dataset& dataset = run_data.dataset();
  const pipeline::DetectAlignConfig& alignment = run_data.alignment();
  pipeline::AlignedPairs& pairs = run_data.pairs();
  data::HardNegativeBank bank(inputs.bank);

  std::vector<int> todo;
  const std::size_t n_pairs = pairs.size();
  const std::size_t n =
      config.max_frames > 0 ? std::min(n_pairs, std::size_t(config.max_frames)) : n_pairs;
  for (std::size_t i = 0; i < n; ++i) {
    const int p = int(i * n_pairs / n);
    const data::FramePair& fp = pairs.pairs()[std::size_t(p)];
    if (bank.is_marked(mark_source, dataset.flights[std::size_t(fp.flight)].id, fp.cur))
      ++s.resumed;
    else
      todo.push_back(p);
  }
  spdlog::info(
      "mine: {} flights, {} frames ({} mined before by this model), alignment {}, {} -> {}",
      dataset.flights.size(), n, s.resumed, alignment.mode, s.source, inputs.bank.string());

  eval::DetectionMetricsParams params;
  params.match = config.match;
  params.score_threshold = config.threshold;
  eval::DetectionCounter counter(params);
  Progress progress("mine", std::int64_t(todo.size()), "frames");
  torch::NoGradGuard no_grad;
  for (const int p : todo) {
    const data::FramePair& fp = pairs.pairs()[std::size_t(p)];
    const data::Flight& flight = dataset.flights[std::size_t(fp.flight)];
    const data::Frame& frame = pairs.frame(fp.flight, fp.cur);
    const pipeline::AlignedFrame f = pairs.full(p);
    if (f.cur.empty()) {  // reader.missing_images "skip": not marked, so a rerun tries it again
      progress.advance();
      continue;
    }
    const auto tn = Clock::now();
    const std::vector<Detection> dets = detector.detect(models::pair_tensor({{f.cur, f.warped}}));
    s.network_seconds += seconds_since(tn);

    std::vector<Box> truth;
    std::vector<const data::Object*> objects;
    for (const data::Object& o : frame.objects)
      if (o.box.area() > 0) {
        truth.push_back(o.box);
        objects.push_back(&o);
      }
    const eval::FrameMatch match = eval::match_frame(dets, truth, config.match);
    counter.add_frame(dets, frame.objects, fp.flight);
    std::vector<data::MinedDetection> entries;
    for (std::size_t k = 0; k < dets.size(); ++k) {
      if (match.detection[k] == eval::MatchStatus::kNeither) {
        ++s.ambiguous;
        continue;
      }
      data::MinedDetection e =
          data::mined_detection(flight, fp.prev, fp.cur, dets[k], f.prev_to_cur, -1, s.source);
      if (match.detection[k] == eval::MatchStatus::kTruePositive) {
        const data::Object& o = *objects[std::size_t(match.detection_gt[k])];
        e.label = data::MinedLabel::kTruePositive;
        e.object_class = std::uint8_t(o.cls);
        e.range_m = o.range_m;
        ++s.true_positives;
      } else {
        ++s.false_positives;
      }
      entries.push_back(std::move(e));
    }
    s.added += std::int64_t(bank.add(entries, {{mark_source, flight.id, fp.cur}}));
    failpoint("mine.frame");
    ++s.frames;
    progress.set_status(std::to_string(s.true_positives) + " TP " +
                        std::to_string(s.false_positives) + " FP");
    progress.advance();
  }
  progress.finish();
  s.bank_size = std::int64_t(bank.size());
  s.skipped_frames = pairs.skipped_frames();
  for (const double t : config.summary_thresholds)
    if (t >= config.threshold - 1e-12)
      s.sweep.push_back(counter.metrics(std::max(t, config.threshold)));
  s.seconds = seconds_since(t0);
  s.frames_per_s = s.seconds > 0 ? double(s.frames) / s.seconds : 0;
  return s;
}

Json to_json(const MineSummary& s) {
  Json j = {{"source", s.source},
            {"frames", s.frames},
            {"resumed_frames", s.resumed},
            {"skipped_frames", s.skipped_frames},
            {"true_positives", s.true_positives},
            {"false_positives", s.false_positives},
            {"ambiguous", s.ambiguous},
            {"added", s.added},
            {"bank_size", s.bank_size},
            {"seconds", s.seconds},
            {"network_seconds", s.network_seconds},
            {"frames_per_s", s.frames_per_s}};
  j["sweep"] = Json::array();
  for (const eval::DetectionMetrics& m : s.sweep) j["sweep"].push_back(eval::to_json(m));
  return j;
}

std::string format_summary(const MineSummary& s) {
  char line[256];
  std::string out;
  std::snprintf(line, sizeof line,
                "mine: %lld frames (%lld resumed), %lld TP, %lld FP, %lld ambiguous; %lld new "
                "entries, bank %lld\n",
                (long long)s.frames, (long long)s.resumed, (long long)s.true_positives,
                (long long)s.false_positives, (long long)s.ambiguous, (long long)s.added,
                (long long)s.bank_size);
  out += line;
  if (s.skipped_frames)
    out += std::to_string(s.skipped_frames) +
           " unreadable frame(s) skipped (reader.missing_images); their pairs were not mined\n";
  std::snprintf(line, sizeof line, "%.2f frames/s, network %.0f%% of the time\n", s.frames_per_s,
                s.seconds > 0 ? 100 * s.network_seconds / s.seconds : 0.0);
  out += line;
  if (s.frames == 0) return out + "nothing new to mine: every frame was mined by this model\n";
  out += "threshold     TP     FP        P        R     FPPI\n";
  for (const eval::DetectionMetrics& m : s.sweep) {
    std::snprintf(line, sizeof line, "%9.2f %6lld %6lld %8.4f %8.4f %8.4f\n", m.score_threshold,
                  (long long)m.true_positives, (long long)m.false_positives, m.precision, m.recall,
                  m.fppi);
    out += line;
  }
  return out;
}

}  // namespace airtrack::jobs
