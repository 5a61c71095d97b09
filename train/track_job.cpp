#include "train/track_job.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <sstream>
#include <utility>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/memory.hpp"
#include "core/progress.hpp"
#include "data/aot.hpp"
#include "data/image.hpp"
#include "data/sidecar.hpp"
#include "models/decode.hpp"
#include "pipeline/secondary_filter.hpp"
#include "train/aligned_pairs.hpp"
#include "train/classify_job.hpp"
#include "train/trainer.hpp"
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

/// Annotated frames of one flight (every `every` frames, at most max_frames) as JPEGs under
/// out/annotated/<flight>/ and, with video, an MJPG .avi written under a temporary name and
/// renamed into place by finish().
class FlightAnnotator {
 public:
  FlightAnnotator(const pipeline::AnnotateParams& params, const std::filesystem::path& out,
                  const data::Flight& flight)
      : params_(params), flight_(flight) {
    if (params_.every <= 0) return;
    dir_ = out / "annotated" / flight.id;
    std::filesystem::create_directories(dir_);
    video_ = out / "annotated" / (flight.id + ".avi");
  }

  void add(int k, const cv::Mat& image, const data::Frame& frame,
           const std::vector<Detection>& tracked,
           const std::vector<pipeline::IntruderEstimate>& estimates, double t_s) {
    if (params_.every <= 0 || k % params_.every != 0 || written_ >= params_.max_frames) return;
    std::vector<Box> truth;
    for (const data::Object& o : frame.objects)
      if (o.box.area() > 0) truth.push_back(o.box);
    char caption[160];
    std::snprintf(caption, sizeof caption, "%s  frame %d  t = %.2f s", flight_.id.c_str(),
                  frame.index, t_s);
    const cv::Mat img =
        pipeline::annotate_frame(image, tracked, estimates, truth, caption, params_);
    std::vector<uchar> jpg;
    cv::imencode(".jpg", img, jpg, {cv::IMWRITE_JPEG_QUALITY, params_.jpeg_quality});
    write_file_atomic(dir_ / (std::filesystem::path(frame.img_name).stem().string() + ".jpg"),
                      std::string_view(reinterpret_cast<const char*>(jpg.data()), jpg.size()),
                      false);
    if (params_.video) {
      if (!writer_.isOpened()) {
        tmp_video_ = video_.string() + ".tmp.avi";
        writer_.open(tmp_video_.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                     params_.video_fps, img.size());
        if (!writer_.isOpened()) runtime_error(tmp_video_.string() + ": cannot write a video");
      }
      writer_.write(img);
    }
    ++written_;
  }

  void finish() {
    if (!writer_.isOpened()) return;
    writer_.release();
    std::filesystem::rename(tmp_video_, video_);
  }

 private:
  pipeline::AnnotateParams params_;
  const data::Flight& flight_;
  std::filesystem::path dir_, video_, tmp_video_;
  cv::VideoWriter writer_;
  int written_ = 0;
};

}  // namespace

void validate(const TrackConfig& config) {
  eval::validate(config.metrics.match);
  if (config.classifier_threshold < 0 && config.classifier_threshold != -1)
    config_error("classifier_threshold: -1 (the classifier run's) or in [0, 1], got " +
                 std::to_string(config.classifier_threshold));
}

ChainModels load_chain_models(const TrackConfig& config, const TrackInputs& inputs,
                              c10::Device device) {
  const models::Inference inference = models::Inference::resolve(config.inference, device);
  ChainModels m;
  m.inference = inference.describe();
  m.detector = std::make_shared<FrameDetector>(inputs.detector, inputs.secondary, config.decode,
                                               config.cascade, inference, &m.detector_config);
  if (inputs.classifier)
    m.classifier = std::make_shared<pipeline::SecondaryFilter>(
        load_secondary_filter(*inputs.classifier, inference, config.classifier_threshold));
  return m;
}

TrackRun track(const TrackConfig& config, const TrackInputs& inputs,
               const std::filesystem::path& out, bool overwrite, c10::Device device,
               const ChainModels* models) {
  validate(config);
  const auto t0 = Clock::now();
  const ChainModels loaded = models ? *models : load_chain_models(config, inputs, device);
  const DetectConfig& detector_config = loaded.detector_config;
  FrameDetector& detector = *loaded.detector;
  pipeline::SecondaryFilter* classifier = loaded.classifier.get();

  const DetectAlignConfig alignment =
      resolve_alignment(detector_config.alignment, config.alignment, inputs.aligner);

  data::Dataset dataset = select_split(data::read_aot(inputs.data, detector_config.reader),
                                       inputs.split, detector_config);
  if (inputs.flight) {
    const int f = dataset.find_flight(*inputs.flight);
    if (f < 0)
      input_error(inputs.data.string() + ": no flight " + *inputs.flight + " in split " +
                  inputs.split + " (" + std::to_string(dataset.flights.size()) + " flights)");
    data::Flight only = std::move(dataset.flights[std::size_t(f)]);
    dataset.flights.clear();
    dataset.flights.push_back(std::move(only));
  }
  prepare_output_dir(out, overwrite);
  write_resolved_config(out, config::to_json(config));

  const std::unique_ptr<pipeline::Aligner> aligner = make_aligner(alignment, device);
  // The pair index (which frames continue their predecessor) and, for mode truth, the
  // sidecar homographies; the images themselves are read one at a time below.
  AlignedPairs pairs(dataset, detector_config.reader, 0, detector_config.data.max_frame_gap,
                     alignment, aligner.get());
  spdlog::info("track: {} flights, {} frames, alignment {}, {}{} ({}, {})",
               dataset.flights.size(), dataset.num_frames(), alignment.mode,
               inputs.secondary ? "cascade" : "detector", classifier ? " + classifier" : "",
               loaded.backend, loaded.inference);

  pipeline::PipelineParams params;
  params.tracker = config.tracker;
  params.intruder = config.intruder;
  pipeline::Pipeline chain(
      params,
      [&detector](const cv::Mat& cur, const cv::Mat& warped) {
        return detector.detect(pair_tensor({{cur, warped}}));
      },
      aligner.get(), classifier);

  TrackRun run;
  run.backend = loaded.backend;
  run.inference = loaded.inference;
  run.has_sc = classifier != nullptr;
  if (classifier) run.classifier_threshold = classifier->threshold();
  eval::TrackMetricsCounter off_counter(config.metrics), on_counter(config.metrics);
  Json results_off = Json::array(), results_on = Json::array(), tracks = Json::array();
  Progress progress("track", std::int64_t(dataset.num_frames()), "frames");
  torch::NoGradGuard no_grad;
  for (std::size_t fi = 0; fi < dataset.flights.size(); ++fi) {
    const data::Flight& flight = dataset.flights[fi];
    chain.reset();
    const std::filesystem::path sidecar =
        data::sidecar_path(flight.image_dir.parent_path().parent_path(), flight.id);
    std::optional<data::FlightTruth> truth;
    if (std::filesystem::exists(sidecar)) truth = data::read_sidecar(sidecar);
    FlightAnnotator annotator(config.annotate, out, flight);

    std::vector<std::vector<Detection>> per_frame_off, per_frame_on;
    const std::int64_t t_first = flight.frames.empty() ? 0 : flight.frames.front().time_ns;
    for (std::size_t k = 0; k < flight.frames.size(); ++k) {
      const data::Frame& frame = flight.frames[k];
      auto t_read = Clock::now();
      const cv::Mat image = data::read_gray_image(flight.image_path(frame), "frame");
      const double decode_s = seconds_since(t_read);
      const int p = pairs.pair_of(int(fi), int(k));
      const bool continues = p >= 0 && pairs.pairs()[std::size_t(p)].prev == int(k) - 1;
      std::optional<cv::Matx33d> known_warp;
      if (continues && alignment.mode == "truth") known_warp = pairs.homography(p, {}, {});
      if (alignment.mode == "none") known_warp = cv::Matx33d::eye();

      const double t_s = double(frame.time_ns - t_first) * 1e-9;
      pipeline::FrameOutput o = chain.process(image, t_s, continues, known_warp);
      run.times.decode += decode_s;

      const std::vector<Detection>& chosen = classifier ? o.sc_on : o.sc_off;
      const std::vector<pipeline::IntruderEstimate>& est =
          classifier ? o.estimates_on : o.estimates_off;
      Json frame_tracks = Json::array();
      std::size_t e = 0;
      for (const Detection& d : chosen)
        if (d.track_id >= 0) frame_tracks.push_back(track_entry(d, est[e++]));
      tracks.push_back({{"img_name", image_key(flight, frame)},
                        {"time_s", t_s},
                        {"time_ns", frame.time_ns},
                        {"tracks", std::move(frame_tracks)}});
      annotator.add(int(k), image, frame, chosen, est, t_s);
      results_off.push_back(results_entry(flight, frame, o.sc_off));
      if (classifier) results_on.push_back(results_entry(flight, frame, o.sc_on));
      per_frame_off.push_back(std::move(o.sc_off));
      per_frame_on.push_back(std::move(o.sc_on));
      ++run.frames;
      if (run.frames % 100 == 0) run.rss_mb.push_back({run.frames, resident_mb()});
      progress.advance();
    }
    annotator.finish();
    run.times += chain.times();
    off_counter.add_flight(flight, per_frame_off, truth ? &*truth : nullptr);
    if (classifier) on_counter.add_flight(flight, per_frame_on, truth ? &*truth : nullptr);
    ++run.flights;
  }
  progress.finish();
  run.rss_mb.push_back({run.frames, resident_mb()});
  run.peak_rss_mb = peak_resident_mb();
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
  for (const auto& [f, frames] : per_flight) {
    const data::Flight& flight = dataset.flights[std::size_t(f)];
    const auto sidecar = data::sidecar_path(flight.image_dir.parent_path().parent_path(), flight.id);
    std::optional<data::FlightTruth> truth;
    if (std::filesystem::exists(sidecar)) truth = data::read_sidecar(sidecar);
    counter.add_flight(flight, frames, truth ? &*truth : nullptr);
  }
  return counter.metrics();
}

TrackInputs inputs_from_run(const std::filesystem::path& run) {
  TrackInputs in;
  in.detector = best_checkpoint(run / "detect");
  if (!std::filesystem::exists(in.detector))
    input_error(run.string() + ": no detector run (expected " + in.detector.string() + ")");
  if (const auto s = best_checkpoint(run / "secondary"); std::filesystem::exists(s)) in.secondary = s;
  if (const auto c = best_checkpoint(run / "classify"); std::filesystem::exists(c)) in.classifier = c;
  return in;
}

std::vector<eval::ReportColumn> report_columns(const TrackRun& r) {
  std::vector<eval::ReportColumn> columns = {{"SC off", r.sc_off}};
  if (r.has_sc) columns.push_back({"SC on", r.sc_on});
  return columns;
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
    facts.insert(facts.begin() + 1, {"classifier", inputs.classifier->string() + " (threshold " +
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

Json ms_per_frame(const TrackRun& r) {
  const double k = r.frames > 0 ? 1e3 / double(r.frames) : 0;
  const pipeline::StageTimes& t = r.times;
  return {{"decode", t.decode * k},         {"align", t.align * k},
          {"detect", t.detect * k},         {"classifier", t.classifier * k},
          {"tracking", t.tracking * k},     {"total", t.total() * k}};
}

}  // namespace

Json to_json(const TrackRun& r) {
  Json j = {{"flights", r.flights},
            {"frames", r.frames},
            {"seconds", r.seconds},
            {"frames_per_s", r.frames_per_s},
            {"ms_per_frame", ms_per_frame(r)},
            {"peak_rss_mb", r.peak_rss_mb},
            {"rss_mb", r.rss_mb},
            {"sc_off", eval::to_json(r.sc_off)},
            {"sc_on", r.has_sc ? eval::to_json(r.sc_on) : Json()}};
  if (r.has_sc) j["classifier_threshold"] = r.classifier_threshold;
  j["backend"] = r.backend;
  j["inference"] = r.inference;
  return j;
}

}  // namespace airtrack::train
