#include "jobs/eval_chain.hpp"

#include <cstdio>
#include <map>
#include <optional>
#include <string>
#include <utility>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/aot.hpp"
#include "data/sidecar.hpp"
#include "models/checkpoint.hpp"

namespace airtrack::jobs {

eval::TrackMetrics score_results(const std::filesystem::path& results_json,
                                 const std::filesystem::path& data,
                                 const eval::TrackMetricsParams& params) {
  const std::string name = results_json.string();
  Json results;
  try {
    results = Json::parse(read_file(results_json));
  } catch (const Json::exception& e) {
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
  for (const auto& [f, frames] : per_flight) {
    const data::Flight& flight = dataset.flights[std::size_t(f)];
    const std::optional<data::FlightTruth> truth = data::read_flight_truth(flight);
    counter.add_flight(flight, frames, truth ? &*truth : nullptr);
  }
  return counter.metrics();
}

TrackRun evaluate_chain(const TrackConfig& config, const TrackInputs& inputs,
                        const std::filesystem::path& out, bool overwrite, c10::Device device,
                        const ChainModels* models) {
  const TrackRun r = track(config, inputs, out, overwrite, device, models);
  char speed[96];
  std::snprintf(speed, sizeof speed, "%.2f frames/s (%.0f ms/frame), peak RSS %.0f MiB",
                r.frames_per_s, r.frames_per_s > 0 ? 1e3 / r.frames_per_s : 0.0, r.peak_rss_mb);
  std::vector<std::pair<std::string, std::string>> facts = {
      {"detector", inputs.detector.string()},
      {"data", inputs.data.string() + " (split " + inputs.split +
                   (inputs.flight ? ", flight " + *inputs.flight : std::string()) + ")"},
      {"flights / frames", std::to_string(r.flights) + " / " + std::to_string(r.frames)},
      {"speed", speed},
      {"backend", r.backend},
      {"inference", r.inference},
      {"score threshold", std::to_string(config.metrics.score_threshold)}};
  if (inputs.secondary) facts.insert(facts.begin() + 1, {"secondary", inputs.secondary->string()});
  if (inputs.classifier)
    facts.insert(facts.begin() + 1,
                 {"classifier", inputs.classifier->string() + " (threshold " +
                                    std::to_string(r.classifier_threshold) + ")"});
  eval::write_track_report(out, "airtrack eval", facts, report_columns(r));
  return r;
}

eval::TrackMetrics evaluate_results(const std::filesystem::path& results_json,
                                    const std::filesystem::path& data,
                                    const eval::TrackMetricsParams& params,
                                    const std::filesystem::path& out, bool overwrite) {
  const eval::TrackMetrics m = score_results(results_json, data, params);
  prepare_output_dir(out, overwrite);
  write_json_atomic(out / "metrics.json", eval::to_json(m));
  eval::write_track_report(out, "airtrack eval --results",
                           {{"results", results_json.string()}, {"data", data.string()}},
                           {{"results", m}});
  return m;
}

}  // namespace airtrack::jobs
