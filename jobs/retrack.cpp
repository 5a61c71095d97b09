#include "jobs/retrack.hpp"

#include <map>
#include <string>
#include <utility>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/progress.hpp"
#include "data/aot.hpp"
#include "data/image.hpp"
#include "data/sidecar.hpp"
#include "jobs/chain.hpp"
#include "jobs/eval_chain.hpp"
#include "pipeline/warp.hpp"

namespace airtrack::jobs {
namespace {

/// `j[key]` of an object, or an input error naming `where`/key.
const Json& field(const Json& j, const char* key, const std::string& where) {
  if (!j.is_object() || !j.contains(key))
    input_error(where + "/" + key + ": missing (got " + j.dump().substr(0, 80) + ")");
  return j[key];
}

double number(const Json& j, const char* key, const std::string& where) {
  const Json& v = field(j, key, where);
  if (!v.is_number()) input_error(where + "/" + key + ": expected a number, got " + v.dump());
  return v.get<double>();
}

bool boolean(const Json& j, const char* key, const std::string& where) {
  const Json& v = field(j, key, where);
  if (!v.is_boolean()) input_error(where + "/" + key + ": expected true or false, got " + v.dump());
  return v.get<bool>();
}

std::vector<Detection> detections(const Json& j, const char* key, const std::string& where) {
  const Json& list = field(j, key, where);
  if (!list.is_array()) input_error(where + "/" + key + ": expected a list, got " + list.dump());
  std::vector<Detection> out;
  out.reserve(list.size());
  for (std::size_t i = 0; i < list.size(); ++i)
    out.push_back(tracker_input_from_json(list[i], where + "/" + key + "/" + std::to_string(i)));
  return out;
}

}  // namespace

Json tracker_input_json(const Detection& d) {
  return {{"box", to_json(d.box)}, {"s", d.score},     {"n", d.label},
          {"dx", d.track_dx},      {"dy", d.track_dy}, {"range_m", number_or_null(d.range_m)}};
}

Detection tracker_input_from_json(const Json& j, const std::string& where) {
  if (!j.is_object()) input_error(where + ": expected a detection object, got " + j.dump());
  Detection d;
  d.box = box_from_json(field(j, "box", where), where + "/box");
  d.score = float(number(j, "s", where));
  const Json& label = field(j, "n", where);
  if (!label.is_string()) input_error(where + "/n: expected a label string, got " + label.dump());
  d.label = label.get<std::string>();
  d.track_dx = number(j, "dx", where);
  d.track_dy = number(j, "dy", where);
  if (!field(j, "range_m", where).is_null()) d.range_m = float(number(j, "range_m", where));
  return d;
}

Json tracker_input_frame(const data::Flight& flight, const data::Frame& frame, double t_s, bool run,
                         const pipeline::FrameOutput& o) {
  Json dets = Json::array(), kept = Json::array();
  for (const Detection& d : o.detections) dets.push_back(tracker_input_json(d));
  for (const Detection& d : o.classified) kept.push_back(tracker_input_json(d));
  Json warp = Json::array();
  for (int i = 0; i < 9; ++i) warp.push_back(o.prev_to_cur.val[i]);
  return {{"img_name", image_key(flight, frame)},
          {"t_s", t_s},
          {"run", run},
          {"has_pair", o.has_pair},
          {"prev_to_cur", std::move(warp)},
          {"detections", std::move(dets)},
          {"classified", std::move(kept)}};
}

RetrackRun retrack(const TrackConfig& config, const std::filesystem::path& inputs_json,
                   const std::filesystem::path& data, const std::filesystem::path& out,
                   bool overwrite, const std::optional<std::filesystem::path>& classifier_file,
                   c10::Device device) {
  validate(config);
  const std::string name = inputs_json.string();
  Json inputs = read_json_input(inputs_json);
  if (number(inputs, "version", name) != kTrackerInputsVersion)
    input_error(name + "/version: expected " + std::to_string(kTrackerInputsVersion) + ", got " +
                inputs["version"].dump());
  std::optional<pipeline::SecondaryFilter> classifier;
  if (classifier_file)
    classifier.emplace(load_secondary_filter(*classifier_file,
                                             models::Inference::resolve(config.inference, device),
                                             config.classifier_threshold));
  RetrackRun run;
  run.has_sc = boolean(inputs, "has_sc", name) || classifier;
  if (classifier) run.classifier_threshold = classifier->threshold();
  field(inputs, "flights", name);
  Json& flights = inputs["flights"];
  if (!flights.is_array())
    input_error(name + "/flights: expected a list, got " + flights.dump().substr(0, 80));
  std::int64_t stored_frames = 0;
  for (const Json& f : flights)
    if (f.is_object() && f.contains("frames")) stored_frames += std::int64_t(f["frames"].size());

  data::ReaderConfig reader;
  reader.progress = false;
  const data::Dataset dataset = data::read_aot(data, reader);
  prepare_output_dir(out, overwrite, "eval retrack");
  write_resolved_config(out, config::to_json(config));

  pipeline::PipelineParams params;
  params.tracker = config.tracker;
  params.intruder = config.intruder;
  pipeline::TrackingBranch off(params), on(params);
  eval::TrackMetricsCounter off_counter(config.metrics), on_counter(sc_on_metrics(config));
  Json results_off = Json::array(), results_on = Json::array();
  // With a classifier: the frames read again as the chain read them (a frame it ran was
  // readable), each once: a frame's image is the next frame's previous one.
  data::ImageLoader loader;
  std::optional<Progress> progress;
  if (classifier) progress.emplace("retrack", stored_frames, "frames");
  for (std::size_t fi = 0; fi < flights.size(); ++fi) {
    const std::string where = name + "/flights/" + std::to_string(fi);
    const Json& id = field(flights[fi], "id", where);
    const int f = id.is_string() ? dataset.find_flight(id.get<std::string>()) : -1;
    if (f < 0) input_error(where + "/id: " + id.dump() + " is no flight of " + data.string());
    // The frames the chain ran (its preflight may have dropped unreadable ones), in order.
    const data::Flight& full = dataset.flights[std::size_t(f)];
    std::map<std::string, std::size_t> index;
    for (std::size_t k = 0; k < full.frames.size(); ++k) index[image_key(full, full.frames[k])] = k;
    field(flights[fi], "frames", where);
    Json& frames = flights[fi]["frames"];
    if (!frames.is_array())
      input_error(where + "/frames: expected a list, got " + frames.dump().substr(0, 80));
    data::Flight flight = full;
    flight.frames.clear();
    off.reset();
    on.reset();
    off.set_frame_width(full.width);
    on.set_frame_width(full.width);
    std::vector<std::vector<Detection>> per_frame_off, per_frame_on;
    std::vector<pipeline::IntruderEstimate> estimates;
    std::ptrdiff_t last = -1;  // the stored frames' indices in `full` increase
    std::ptrdiff_t read_index = -1;
    cv::Mat read_image;
    const auto image = [&](std::size_t i) {
      if (std::ptrdiff_t(i) != read_index) {
        read_image = loader.load(full, full.frames[i]);
        read_index = std::ptrdiff_t(i);
      }
      return read_image;  // a header: stays valid when the next frame is read
    };
    for (std::size_t k = 0; k < frames.size(); ++k) {
      const std::string at = where + "/frames/" + std::to_string(k);
      Json& fr = frames[k];
      const Json& img = field(fr, "img_name", at);
      const auto it = img.is_string() ? index.find(img.get<std::string>()) : index.end();
      if (it == index.end() || std::ptrdiff_t(it->second) <= last)
        input_error(at + "/img_name: " + img.dump() + " is no later frame of flight " + full.id +
                    " in " + data.string());
      last = std::ptrdiff_t(it->second);
      flight.frames.push_back(full.frames[it->second]);
      const std::string& key = it->first;
      std::vector<Detection> tracked_off, tracked_on;
      if (boolean(fr, "run", at)) {
        const Json& w = field(fr, "prev_to_cur", at);
        if (!w.is_array() || w.size() != 9)
          input_error(at + "/prev_to_cur: expected 9 numbers, got " + w.dump());
        cv::Matx33d warp;
        for (int i = 0; i < 9; ++i) {
          if (!w[std::size_t(i)].is_number())
            input_error(at + "/prev_to_cur: expected 9 numbers, got " + w.dump());
          warp.val[i] = w[std::size_t(i)].get<double>();
        }
        const double t_s = number(fr, "t_s", at);
        const bool has_pair = boolean(fr, "has_pair", at);
        const std::vector<Detection> dets = detections(fr, "detections", at);
        std::vector<Detection> classified;
        if (classifier && has_pair) {
          if (it->second == 0)
            input_error(at + "/has_pair: true on the first frame of flight " + full.id);
          const cv::Mat prev = image(it->second - 1), cur = image(it->second);
          const cv::Mat warped = classifier->frames() == 2
                                     ? pipeline::warp_previous(prev, warp, cur.size())
                                     : cv::Mat();
          classified = classifier->filter(cur, warped, dets);
          Json kept = Json::array();
          for (const Detection& d : classified) kept.push_back(tracker_input_json(d));
          fr["classified"] = std::move(kept);
        } else if (classifier) {
          fr["classified"] = Json::array();
        } else if (run.has_sc) {
          classified = detections(fr, "classified", at);
        }
        tracked_off = off.update(t_s, dets, warp, has_pair, estimates);
        if (run.has_sc) tracked_on = on.update(t_s, classified, warp, has_pair, estimates);
      }
      if (progress) progress->advance();
      results_off.push_back(results_entry(key, tracked_off));
      if (run.has_sc) results_on.push_back(results_entry(key, tracked_on));
      per_frame_off.push_back(std::move(tracked_off));
      per_frame_on.push_back(std::move(tracked_on));
      ++run.frames;
    }
    const std::optional<data::FlightTruth> truth = data::read_flight_truth(flight);
    off_counter.add_flight(flight, per_frame_off, truth ? &*truth : nullptr);
    if (run.has_sc) on_counter.add_flight(flight, per_frame_on, truth ? &*truth : nullptr);
    ++run.flights;
  }
  run.sc_off = off_counter.metrics();
  run.sc_on = run.has_sc ? on_counter.metrics() : run.sc_off;

  if (progress) progress->finish();
  if (classifier) {
    inputs["has_sc"] = true;
    write_json_atomic(out / kTrackerInputsFile, inputs);
  }
  write_json_atomic(out / "results_sc_off.json", results_off);
  write_json_atomic(out / "results.json", run.has_sc ? results_on : results_off);
  write_json_atomic(out / "metrics.json",
                    {{"sc_off", eval::to_json(run.sc_off)},
                     {"sc_on", run.has_sc ? eval::to_json(run.sc_on) : Json()}});
  std::vector<eval::ReportColumn> columns = {{"SC off", run.sc_off}};
  if (run.has_sc) columns.push_back({"SC on", run.sc_on});
  std::vector<std::pair<std::string, std::string>> header = {
      {"tracker inputs", name},
      {"data", data.string()},
      {"flights / frames", std::to_string(run.flights) + " / " + std::to_string(run.frames)}};
  if (classifier)
    header.push_back({"classifier (run again on the stored detections)",
                      classifier_file->string() + " (threshold " +
                          std::to_string(run.classifier_threshold) + ")"});
  eval::write_track_report(out, "airtrack eval retrack", header, columns);
  finish_output_dir(out);
  return run;
}

}  // namespace airtrack::jobs
