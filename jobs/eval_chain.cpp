#include "jobs/eval_chain.hpp"

#include <cstdio>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <utility>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/plot.hpp"
#include "data/aot.hpp"
#include "data/sidecar.hpp"
#include "jobs/retrack.hpp"
#include "models/checkpoint.hpp"

namespace airtrack::jobs {

namespace {

/// An AOT results file read against a dataset: per flight index, the detections of each frame.
struct LoadedResults {
  data::Dataset dataset;
  std::map<int, std::vector<std::vector<Detection>>> per_flight;
  std::map<int, std::optional<data::FlightTruth>> truth;  ///< the sidecars of those flights
};

LoadedResults load_results(const std::filesystem::path& results_json,
                           const std::filesystem::path& data) {
  const std::string name = results_json.string();
  const Json results = read_json_input(results_json);
  if (!results.is_array())
    input_error(name + ": expected a list of {img_name, detections}, got " +
                std::string(results.type_name()));

  data::ReaderConfig reader;
  reader.progress = false;
  LoadedResults loaded;
  loaded.dataset = data::read_aot(data, reader);
  const data::Dataset& dataset = loaded.dataset;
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
    auto& frames = loaded.per_flight[f];
    if (frames.empty()) frames.resize(dataset.flights[std::size_t(f)].frames.size());
    const Json dets = entry.value("detections", Json::array());
    if (!dets.is_array()) input_error(where + "/detections: expected a list, got " + dets.dump());
    for (std::size_t d = 0; d < dets.size(); ++d)
      frames[std::size_t(k)].push_back(
          detection_from_json(dets[d], where + "/detections/" + std::to_string(d)));
  }
  for (const auto& [f, frames] : loaded.per_flight)
    loaded.truth[f] = data::read_flight_truth(dataset.flights[std::size_t(f)]);
  return loaded;
}

/// A flight's kind of sky: its sidecar's background up to ':' ("procedural", "photo"), or
/// "procedural" without a sidecar.
std::string background_kind(const std::optional<data::FlightTruth>& truth) {
  return truth ? truth->background.substr(0, truth->background.find(':')) : "procedural";
}

/// The metrics of the flights of one kind of sky, or of all ("" ).
eval::TrackMetrics score(const LoadedResults& loaded, const eval::TrackMetricsParams& params,
                         const std::string& kind = "") {
  eval::TrackMetricsCounter counter(params);
  for (const auto& [f, frames] : loaded.per_flight) {
    const std::optional<data::FlightTruth>& truth = loaded.truth.at(f);
    if (!kind.empty() && background_kind(truth) != kind) continue;
    counter.add_flight(loaded.dataset.flights[std::size_t(f)], frames, truth ? &*truth : nullptr);
  }
  return counter.metrics();
}

/// The sweep point at `params`; with rule.each_background, also each kind of sky's precision.
eval::ThresholdPoint score_point(const LoadedResults& loaded,
                                 const eval::TrackMetricsParams& params,
                                 const eval::ThresholdRule& rule) {
  eval::ThresholdPoint p = eval::threshold_point(score(loaded, params));
  if (rule.each_background) {
    std::set<std::string> kinds;
    for (const auto& [f, truth] : loaded.truth) kinds.insert(background_kind(truth));
    for (const std::string& kind : kinds)
      p.background_precision[kind] = score(loaded, params, kind).precision;
  }
  return p;
}

/// The rule applied to the results file at every candidate threshold from `lowest` up.
eval::ThresholdChoice sweep_results(const std::filesystem::path& results_json,
                                    const std::filesystem::path& data,
                                    const eval::TrackMetricsParams& params,
                                    const eval::ThresholdRule& rule, double lowest) {
  const LoadedResults loaded = load_results(results_json, data);
  const std::vector<double> candidates = eval::candidate_thresholds(rule, lowest);
  std::vector<eval::ThresholdPoint> sweep;
  for (double t : candidates) {
    eval::TrackMetricsParams p = params;
    p.score_threshold = t;
    p.size_thresholds.clear();
    sweep.push_back(score_point(loaded, p, rule));
  }
  eval::ThresholdChoice choice = eval::choose_threshold(std::move(sweep), rule);
  eval::choose_band_thresholds(choice, candidates, rule, [&](const std::vector<double>& t) {
    eval::TrackMetricsParams p = params;
    p.size_edges_px = rule.size_edges_px;
    p.size_thresholds = t;
    return score_point(loaded, p, rule);
  });
  return choice;
}

plot::Chart sweep_chart(const ThresholdTuning& t) {
  plot::Chart c;
  // Short legend entries: the chart's title row holds them.
  c.title = "Val flights: P, R vs score threshold";
  char chosen[96];
  if (t.run.has_sc)
    std::snprintf(chosen, sizeof chosen, "score threshold (chosen: SC off %.2f, SC on %.2f)",
                  t.sc_off.threshold, t.sc_on.threshold);
  else
    std::snprintf(chosen, sizeof chosen, "score threshold (chosen: %.2f)", t.sc_off.threshold);
  c.x_label = chosen;
  c.y_label = "P, R";
  c.y_min = 0;
  c.y_max = 1;
  auto add = [&c](const eval::ThresholdChoice& choice, const std::string& column,
                  cv::Scalar p_color, cv::Scalar r_color) {
    plot::Series p, r;
    p.name = "P " + column;
    r.name = "R " + column;
    p.color = p_color;
    r.color = r_color;
    for (const eval::ThresholdPoint& q : choice.sweep) {
      p.points.emplace_back(q.threshold, q.precision);
      r.points.emplace_back(q.threshold, q.recall);
    }
    c.series.push_back(std::move(p));
    c.series.push_back(std::move(r));
  };
  add(t.sc_off, "off", {200, 80, 0}, {0, 140, 255});
  if (t.run.has_sc) add(t.sc_on, "on", {120, 30, 120}, {0, 160, 0});
  if (t.rule.rule == "min_precision") {
    char label[48];
    std::snprintf(label, sizeof label, "min precision %.2f", t.rule.min_precision);
    c.references.push_back({t.rule.min_precision, label, {0, 0, 220}});
  }
  return c;
}

}  // namespace

Json read_json_input(const std::filesystem::path& file) {
  try {
    return Json::parse(read_file(file));
  } catch (const Json::exception& e) {
    input_error(file.string() + ": not JSON: " + e.what());
  }
}

eval::TrackMetrics score_results(const std::filesystem::path& results_json,
                                 const std::filesystem::path& data,
                                 const eval::TrackMetricsParams& params) {
  return score(load_results(results_json, data), params);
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
      {"score threshold", r.has_sc
                              ? "SC off " + eval::describe_thresholds(config.metrics) + "; SC on " +
                                    eval::describe_thresholds(sc_on_metrics(config))
                              : eval::describe_thresholds(config.metrics)}};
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

namespace {

/// The rule on the results `out` holds (SC off, and SC on when t.run.has_sc), into t; writes
/// thresholds.json (to_json(t) plus `facts`) and the sweep plot.
void choose_on_results(ThresholdTuning& t, const TrackConfig& config,
                       const std::filesystem::path& data, const std::filesystem::path& out,
                       const Json& facts) {
  t.rule = config.thresholds;
  // The results hold every tracked detection over the decode threshold: the lowest candidate.
  const double lowest = config.decode.threshold;
  t.sc_off = sweep_results(out / "results_sc_off.json", data, config.metrics, t.rule, lowest);
  if (t.run.has_sc)
    t.sc_on = sweep_results(out / "results.json", data, config.metrics, t.rule, lowest);
  Json j = to_json(t);
  j.update(facts);
  write_json_atomic(out / kThresholdsFile, j);
  write_file_atomic(out / kThresholdSweepPlot, plot::render_png(sweep_chart(t)));
}

}  // namespace

ThresholdTuning tune_thresholds(const TrackConfig& config, const TrackInputs& inputs,
                                const std::filesystem::path& out, bool overwrite,
                                c10::Device device, const ChainModels* models) {
  ThresholdTuning t;
  t.run = track(config, inputs, out, overwrite, device, models);
  choose_on_results(t, config, inputs.data, out,
                    {{"detector", inputs.detector.string()},
                     {"classifier", inputs.classifier ? Json(inputs.classifier->string()) : Json()},
                     {"data", inputs.data.string()},
                     {"split", inputs.split}});
  return t;
}

ThresholdTuning retune_thresholds(const TrackConfig& config,
                                  const std::filesystem::path& inputs_json,
                                  const std::filesystem::path& data,
                                  const std::filesystem::path& out, bool overwrite) {
  const RetrackRun r = retrack(config, inputs_json, data, out, overwrite);
  ThresholdTuning t;
  t.run.flights = r.flights;
  t.run.frames = r.frames;
  t.run.has_sc = r.has_sc;
  t.run.classifier_threshold = kUnknownClassifierThreshold;
  // The folder is then a thresholds run like any other (bench/tune_tracker.py replays it).
  if (std::filesystem::weakly_canonical(inputs_json) !=
      std::filesystem::weakly_canonical(out / kTrackerInputsFile))
    write_file_atomic(out / kTrackerInputsFile, read_file(inputs_json));
  choose_on_results(t, config, data, out,
                    {{"inputs", inputs_json.string()}, {"data", data.string()}, {"split", "all"}});
  return t;
}

Json to_json(const ThresholdTuning& t) {
  return {{"rule", config::to_json(t.rule)},
          {"flights", t.run.flights},
          {"frames", t.run.frames},
          {"classifier_threshold",
           t.run.has_sc && t.run.classifier_threshold != kUnknownClassifierThreshold
               ? Json(t.run.classifier_threshold)
               : Json()},
          {"sc_off", eval::to_json(t.sc_off)},
          {"sc_on", t.run.has_sc ? eval::to_json(t.sc_on) : Json()}};
}

std::string format_tuning(const ThresholdTuning& t) {
  char head[200];
  std::snprintf(head, sizeof head, "%lld flights, %lld frames; rule %s", (long long)t.run.flights,
                (long long)t.run.frames, t.rule.rule.c_str());
  std::string out = head;
  if (t.rule.rule == "min_precision") {
    char p[48];
    std::snprintf(p, sizeof p, " (P >= %.3f, the highest R)", t.rule.min_precision);
    out += p;
  }
  out += "\n";
  auto column = [&out](const char* name, const eval::ThresholdChoice& c) {
    char line[160];
    std::snprintf(line, sizeof line, "%s: threshold %.2f%s\n", name, c.threshold,
                  c.rule_met ? "" : " (rule not met on these flights: the highest F1 instead)");
    out += line + eval::format_sweep(c);
  };
  column("SC off", t.sc_off);
  if (t.run.has_sc) column("SC on", t.sc_on);
  return out;
}

void apply_thresholds(const std::filesystem::path& file, TrackConfig& config) {
  const std::string name = file.string();
  const Json j = read_json_input(file);
  auto threshold_of = [&](const char* column) -> std::optional<double> {
    if (!j.is_object() || !j.contains(column)) input_error(name + ": no field " + column);
    const Json& c = j[column];
    if (c.is_null()) return std::nullopt;
    if (!c.is_object() || !c.contains("threshold") || !c["threshold"].is_number())
      input_error(name + ": " + column + "/threshold: expected a number, got " +
                  (c.is_object() && c.contains("threshold") ? c["threshold"].dump() : c.dump()));
    const double t = c["threshold"].get<double>();
    if (!(t >= 0 && t <= 1))
      input_error(name + ": " + column + "/threshold: expected a value in [0, 1], got " +
                  c["threshold"].dump());
    return t;
  };
  // With size bands: the column's size_thresholds and size_edges_px, checked as the config's.
  auto bands_of = [&](const char* column) {
    std::vector<double> edges, thresholds;
    const Json& c = j[column];
    if (c.is_null() || !c.contains("size_thresholds")) return std::pair{edges, thresholds};
    auto numbers = [&](const char* field, std::vector<double>& out) {
      const Json& a = c.contains(field) ? c[field] : Json();
      if (!a.is_array())
        input_error(name + ": " + column + "/" + field + ": expected a list of numbers, got " +
                    a.dump());
      for (const Json& x : a) {
        if (!x.is_number() || !(x.get<double>() >= 0))
          input_error(name + ": " + column + "/" + field + ": expected numbers >= 0, got " +
                      a.dump());
        out.push_back(x.get<double>());
      }
    };
    numbers("size_edges_px", edges);
    numbers("size_thresholds", thresholds);
    eval::TrackMetricsParams check;
    check.size_edges_px = edges;
    check.size_thresholds = thresholds;
    try {
      eval::validate(check);
    } catch (const Error& e) {
      input_error(name + ": " + column + ": " + e.what());
    }
    return std::pair{edges, thresholds};
  };
  const std::optional<double> off = threshold_of("sc_off");
  if (!off) input_error(name + ": sc_off: expected {threshold, ...}, got null");
  config.metrics.score_threshold = *off;
  config.sc_on_score_threshold = threshold_of("sc_on").value_or(-1);
  const auto [edges_off, bands_off] = bands_of("sc_off");
  const auto [edges_on, bands_on] = bands_of("sc_on");
  if (!bands_off.empty() && !bands_on.empty() && edges_on != edges_off)
    input_error(name + ": sc_on/size_edges_px: differ from sc_off's");
  config.metrics.size_edges_px = bands_off.empty() ? edges_on : edges_off;
  config.metrics.size_thresholds = bands_off;
  config.sc_on_size_thresholds = bands_on;
}

}  // namespace airtrack::jobs
