#include "train/track_job.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <sstream>
#include <utility>
#include <vector>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/progress.hpp"
#include "data/aot.hpp"
#include "models/decode.hpp"
#include "pipeline/secondary_filter.hpp"
#include "train/aligned_pairs.hpp"
#include "train/classify_job.hpp"
#include "train/detect_job.hpp"
#include "train/frame_detector.hpp"
#include "train/loader.hpp"

namespace airtrack::train {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// NaN -> null, so that no output file holds a NaN.
Json number_or_null(double v) { return std::isfinite(v) ? Json(v) : Json(); }

std::string image_key(const data::Flight& flight, const data::Frame& frame) {
  return flight.id + "/" + frame.img_name;
}

Json results_entry(const data::Flight& flight, const data::Frame& frame,
                   const std::vector<Detection>& dets) {
  Json list = Json::array();
  for (const Detection& d : dets) list.push_back(to_json(d));
  return {{"img_name", image_key(flight, frame)}, {"detections", std::move(list)}};
}

Json track_entry(const Detection& d, const pipeline::IntruderEstimate& e) {
  return {{"id", e.track_id},
          {"box", to_json(d.box)},
          {"score", d.score},
          {"position", {e.position.x, e.position.y}},
          {"velocity", {e.velocity.x, e.velocity.y}},
          {"angular_rate_deg_s", number_or_null(e.angular_rate_deg_s)},
          {"tcpa_s", number_or_null(e.tcpa_s)},
          {"range_m", number_or_null(e.range_m)}};
}

std::string cell(double v) {
  if (!std::isfinite(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, "%.3f", v);
  return b;
}

}  // namespace

void validate(const TrackConfig& config) {
  eval::validate(config.metrics.match);
  if (config.classifier_threshold < 0 && config.classifier_threshold != -1)
    config_error("classifier_threshold: -1 (the classifier run's) or in [0, 1], got " +
                 std::to_string(config.classifier_threshold));
}

TrackRun track(const TrackConfig& config, const TrackInputs& inputs,
               const std::filesystem::path& out, bool overwrite, c10::Device device) {
  validate(config);
  const auto t0 = Clock::now();
  DetectConfig detector_config;
  FrameDetector detector(inputs.detector, inputs.secondary, config.decode, config.cascade, device,
                         &detector_config);
  std::optional<pipeline::SecondaryFilter> classifier;
  if (inputs.classifier)
    classifier.emplace(
        load_secondary_filter(*inputs.classifier, device, config.classifier_threshold));

  const DetectAlignConfig alignment =
      resolve_alignment(detector_config.alignment, config.alignment, inputs.aligner);

  data::Dataset dataset = data::read_aot(inputs.data, detector_config.reader);
  if (inputs.flight) {
    const int f = dataset.find_flight(*inputs.flight);
    if (f < 0)
      input_error(inputs.data.string() + ": no flight " + *inputs.flight + " (" +
                  std::to_string(dataset.flights.size()) + " flights)");
    data::Flight only = std::move(dataset.flights[std::size_t(f)]);
    dataset.flights.clear();
    dataset.flights.push_back(std::move(only));
  }
  prepare_output_dir(out, overwrite);
  write_resolved_config(out, config::to_json(config));

  const std::unique_ptr<pipeline::Aligner> aligner = make_aligner(alignment, device);
  AlignedPairs pairs(dataset, detector_config.reader, detector_config.data.cache_mb,
                     detector_config.data.max_frame_gap, alignment, aligner.get());
  spdlog::info("track: {} flights, {} frames, alignment {}, {}{}", dataset.flights.size(),
               dataset.num_frames(), alignment.mode, inputs.secondary ? "cascade" : "detector",
               classifier ? " + classifier" : "");

  TrackRun run;
  run.has_sc = classifier.has_value();
  if (classifier) run.classifier_threshold = classifier->threshold();
  eval::TrackMetricsCounter off_counter(config.metrics), on_counter(config.metrics);
  Json results_off = Json::array(), results_on = Json::array(), tracks = Json::array();
  Progress progress("track", std::int64_t(dataset.num_frames()), "frames");
  torch::NoGradGuard no_grad;
  for (std::size_t fi = 0; fi < dataset.flights.size(); ++fi) {
    const data::Flight& flight = dataset.flights[fi];
    pipeline::OffsetTracker tracker_off(config.tracker), tracker_on(config.tracker);
    pipeline::IntruderState intruder(config.intruder);
    std::vector<std::vector<Detection>> per_frame_off, per_frame_on;
    const std::int64_t t_first = flight.frames.empty() ? 0 : flight.frames.front().time_ns;
    for (std::size_t k = 0; k < flight.frames.size(); ++k) {
      const data::Frame& frame = flight.frames[k];
      const int p = pairs.pair_of(int(fi), int(k));
      std::vector<Detection> off, on;
      if (p >= 0) {
        const AlignedFrame f = pairs.full(p);
        const std::vector<Detection> dets = detector.detect(pair_tensor({{f.cur, f.warped}}));
        off = tracker_off.update(dets, f.prev_to_cur);
        if (classifier)
          on = tracker_on.update(classifier->filter(f.cur, f.warped, dets), f.prev_to_cur);
      } else {
        tracker_off.update({});
        if (classifier) tracker_on.update({});
      }
      const std::vector<Detection>& chosen = classifier ? on : off;
      const double t_s = double(frame.time_ns - t_first) * 1e-9;
      const std::vector<pipeline::IntruderEstimate> est = intruder.update(t_s, chosen);
      Json frame_tracks = Json::array();
      std::size_t e = 0;
      for (const Detection& d : chosen)
        if (d.track_id >= 0) frame_tracks.push_back(track_entry(d, est[e++]));
      tracks.push_back({{"img_name", image_key(flight, frame)},
                        {"time_s", t_s},
                        {"time_ns", frame.time_ns},
                        {"tracks", std::move(frame_tracks)}});
      results_off.push_back(results_entry(flight, frame, off));
      if (classifier) results_on.push_back(results_entry(flight, frame, on));
      per_frame_off.push_back(std::move(off));
      per_frame_on.push_back(std::move(on));
      ++run.frames;
      progress.advance();
    }
    off_counter.add_flight(flight, per_frame_off);
    if (classifier) on_counter.add_flight(flight, per_frame_on);
    ++run.flights;
  }
  progress.finish();
  run.sc_off = off_counter.metrics();
  run.sc_on = classifier ? on_counter.metrics() : run.sc_off;

  write_json_atomic(out / "results_sc_off.json", results_off);
  write_json_atomic(out / "results.json", classifier ? results_on : results_off);
  write_json_atomic(out / "tracks.json", tracks);
  write_json_atomic(out / "metrics.json",
                    {{"sc_off", eval::to_json(run.sc_off)},
                     {"sc_on", classifier ? eval::to_json(run.sc_on) : Json()}});
  run.seconds = seconds_since(t0);
  run.frames_per_s = run.seconds > 0 ? double(run.frames) / run.seconds : 0;
  return run;
}

eval::TrackMetrics score_results(const std::filesystem::path& results_json,
                                 const std::filesystem::path& data,
                                 const eval::TrackMetricsParams& params) {
  const std::string name = results_json.string();
  Json results;
  try {
    results = Json::parse(read_file(results_json));
  } catch (const Json::parse_error& e) {
    input_error(name + ": not JSON: " + e.what());
  }
  if (!results.is_array())
    input_error(name + ": expected a list of {img_name, detections}, got " +
                std::string(results.type_name()));

  data::ReaderConfig reader;
  reader.progress = false;
  const data::Dataset dataset = data::read_aot(data, reader);
  // "<flight_id>/<img_name>" and, where unique, the bare AOT img_name -> (flight, frame).
  std::map<std::string, std::pair<int, int>> by_key, by_name;
  std::map<std::string, int> name_count;
  for (std::size_t f = 0; f < dataset.flights.size(); ++f) {
    const data::Flight& flight = dataset.flights[f];
    for (std::size_t k = 0; k < flight.frames.size(); ++k) {
      by_key[image_key(flight, flight.frames[k])] = {int(f), int(k)};
      by_name[flight.frames[k].img_name] = {int(f), int(k)};
      ++name_count[flight.frames[k].img_name];
    }
  }

  std::map<int, std::vector<std::vector<Detection>>> per_flight;
  std::map<std::pair<int, int>, std::size_t> seen;
  for (std::size_t i = 0; i < results.size(); ++i) {
    const std::string where = name + ": [" + std::to_string(i) + "]";
    const Json& entry = results[i];
    if (!entry.is_object() || !entry.contains("img_name") || !entry["img_name"].is_string())
      input_error(where + ": expected {\"img_name\": string, \"detections\": [...]}, got " +
                  entry.dump());
    const std::string img = entry["img_name"].get<std::string>();
    auto it = by_key.find(img);
    if (it == by_key.end()) {
      it = by_name.find(img);
      if (it == by_name.end() || name_count[img] != 1)
        input_error(where + "/img_name: " + img + " is " +
                    (it == by_name.end() ? "no frame of " : "ambiguous (bare name) in ") +
                    data.string());
    }
    if (auto [s, fresh] = seen.emplace(it->second, i); !fresh)
      input_error(where + "/img_name: " + img + " already listed at [" + std::to_string(s->second) +
                  "]");
    const auto [f, k] = it->second;
    auto& frames = per_flight[f];
    if (frames.empty()) frames.resize(dataset.flights[std::size_t(f)].frames.size());
    const Json dets = entry.value("detections", Json::array());
    if (!dets.is_array()) input_error(where + "/detections: expected a list, got " + dets.dump());
    for (std::size_t d = 0; d < dets.size(); ++d)
      frames[std::size_t(k)].push_back(
          detection_from_json(dets[d], where + "/detections/" + std::to_string(d)));
  }

  eval::TrackMetricsCounter counter(params);
  for (const auto& [f, frames] : per_flight)
    counter.add_flight(dataset.flights[std::size_t(f)], frames);
  return counter.metrics();
}

Json to_json(const TrackRun& r) {
  Json j = {{"flights", r.flights},
            {"frames", r.frames},
            {"seconds", r.seconds},
            {"frames_per_s", r.frames_per_s},
            {"sc_off", eval::to_json(r.sc_off)},
            {"sc_on", r.has_sc ? eval::to_json(r.sc_on) : Json()}};
  if (r.has_sc) j["classifier_threshold"] = r.classifier_threshold;
  return j;
}

std::string format_track_table(const eval::TrackMetrics& sc_off, const eval::TrackMetrics* sc_on) {
  std::ostringstream o;
  char line[256];
  std::snprintf(line, sizeof line, "%-8s %7s %7s %7s %7s %7s %9s %9s %7s\n", "", "P", "R", "EDR",
                "FPPI", "IDSPI", "edr_300", "hfar", "afdr");
  o << line;
  auto row = [&](const char* name, const eval::TrackMetrics& m) {
    std::snprintf(line, sizeof line, "%-8s %7s %7s %7s %7s %7s %9s %9s %7s\n", name,
                  cell(m.precision).c_str(), cell(m.recall).c_str(), cell(m.edr).c_str(),
                  cell(m.fppi).c_str(), cell(m.idspi).c_str(), cell(m.aot.edr_300).c_str(),
                  cell(m.aot.hfar).c_str(), cell(m.aot.afdr).c_str());
    o << line;
  };
  row("SC off", sc_off);
  if (sc_on) row("SC on", *sc_on);
  return o.str();
}

}  // namespace airtrack::train
