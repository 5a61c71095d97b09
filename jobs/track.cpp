#include "jobs/track.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <future>
#include <map>
#include <memory>
#include <sstream>
#include <utility>
#include <vector>

#include <spdlog/spdlog.h>
#include <torch/torch.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "core/error.hpp"
#include "core/failpoint.hpp"
#include "core/fs.hpp"
#include "core/memory.hpp"
#include "core/progress.hpp"
#include "data/aot.hpp"
#include "data/image.hpp"
#include "data/sidecar.hpp"
#include "eval/track_report.hpp"
#include "jobs/chain.hpp"
#include "jobs/retrack.hpp"
#include "models/decode.hpp"
#include "models/input.hpp"
#include "pipeline/secondary_filter.hpp"

namespace airtrack::jobs {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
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

/// One frame after the chain's first stage (decode and align).
struct Prepared {
  cv::Mat image;  ///< empty: unreadable under reader.missing_images "skip"
  double decode_s = 0, t_s = 0;
  pipeline::PairedFrame aligned;
};

}  // namespace

std::string image_key(const data::Flight& flight, const data::Frame& frame) {
  return flight.id + "/" + frame.img_name;
}

Json results_entry(const std::string& img_name, const std::vector<Detection>& dets) {
  Json list = Json::array();
  for (const Detection& d : dets) list.push_back(to_json(d));
  return {{"img_name", img_name}, {"detections", std::move(list)}};
}

void validate(const TrackConfig& config) {
  eval::validate(config.metrics);
  eval::validate(sc_on_metrics(config));
  if (config.classifier_threshold < 0 && config.classifier_threshold != -1)
    config_error("classifier_threshold: -1 (the classifier run's) or in [0, 1], got " +
                 std::to_string(config.classifier_threshold));
  if (config.sc_on_score_threshold < 0 && config.sc_on_score_threshold != -1)
    config_error("sc_on_score_threshold: -1 (metrics.score_threshold) or in [0, 1], got " +
                 std::to_string(config.sc_on_score_threshold));
}

eval::TrackMetricsParams sc_on_metrics(const TrackConfig& config) {
  eval::TrackMetricsParams params = config.metrics;
  if (config.sc_on_score_threshold >= 0) params.score_threshold = config.sc_on_score_threshold;
  if (!config.sc_on_size_thresholds.empty()) params.size_thresholds = config.sc_on_size_thresholds;
  return params;
}

TrackRun track(const TrackConfig& config, const TrackInputs& inputs,
               const std::filesystem::path& out, bool overwrite, c10::Device device,
               const ChainModels* models) {
  validate(config);
  const auto t0 = Clock::now();
  const ChainModels loaded = models ? *models : load_chain_models(config, inputs, device);
  pipeline::FrameDetector& detector = *loaded.detector;
  pipeline::SecondaryFilter* classifier = loaded.classifier.get();
  // The pair index (which frames continue their predecessor) and, for mode truth, the sidecar
  // homographies; no frame cache: the images are read one at a time below.
  DetectorData run_data(
      loaded.detector_config, inputs.data, inputs.split,
      inputs.flight ? std::vector<std::string>{*inputs.flight} : std::vector<std::string>{},
      config.alignment, inputs.aligner, /*cache_mb=*/0,
      models::Inference::resolve(config.inference, device));
  const data::Dataset& dataset = run_data.dataset();
  const pipeline::DetectAlignConfig& alignment = run_data.alignment();
  pipeline::AlignedPairs& pairs = run_data.pairs();
  prepare_output_dir(out, overwrite, "track");
  write_resolved_config(out, config::to_json(config));
  spdlog::info("track: {} flights, {} frames, alignment {}, {}{} ({}, {})", dataset.flights.size(),
               dataset.num_frames(), alignment.mode, inputs.secondary ? "cascade" : "detector",
               classifier ? " + classifier" : "", loaded.backend, loaded.inference);

  pipeline::PipelineParams params;
  params.tracker = config.tracker;
  params.intruder = config.intruder;
  pipeline::Pipeline chain(
      params,
      [&detector](const cv::Mat& cur, const cv::Mat& warped) {
        return detector.detect(models::pair_tensor({{cur, warped}}));
      },
      run_data.aligner(), classifier);

  TrackRun run;
  run.backend = loaded.backend;
  run.inference = loaded.inference;
  run.has_sc = classifier != nullptr;
  if (classifier) run.classifier_threshold = classifier->threshold();
  eval::TrackMetricsCounter off_counter(config.metrics), on_counter(sc_on_metrics(config));
  Json results_off = Json::array(), results_on = Json::array(), tracks = Json::array();
  Json tracker_inputs = Json::array();
  // The detector run's missing-image policy: under "skip" an unreadable frame gets no
  // detections (a miss for the metrics), the next frame starts a new alignment, and it is counted.
  data::ImageLoader loader(loaded.detector_config.reader);
  Progress progress("track", std::int64_t(dataset.num_frames()), "frames");
  torch::NoGradGuard no_grad;
  for (std::size_t fi = 0; fi < dataset.flights.size(); ++fi) {
    const data::Flight& flight = dataset.flights[fi];
    chain.reset();
    const std::optional<data::FlightTruth> truth = data::read_flight_truth(flight);
    FlightAnnotator annotator(config.annotate, out, flight);

    std::vector<std::vector<Detection>> per_frame_off, per_frame_on;
    Json flight_inputs = Json::array();
    const std::int64_t t_first = flight.frames.empty() ? 0 : flight.frames.front().time_ns;
    // Stage one of frame k: decode, pair with frame k - 1 and align (chain.align). Called in
    // frame order; with `overlap`, frame k + 1's runs on a second thread while frame k is
    // detected and tracked (chain.finish), else just before it is needed.
    bool prev_read = false;
    auto prepare = [&, fi](std::size_t k) {
      Prepared r;
      const data::Frame& frame = flight.frames[k];
      auto t_read = Clock::now();
      r.image = loader.load(flight, frame);
      r.decode_s = seconds_since(t_read);
      const int p = pairs.pair_of(int(fi), int(k));
      const bool continues =
          prev_read && p >= 0 && pairs.pairs()[std::size_t(p)].prev == int(k) - 1;
      prev_read = !r.image.empty();
      std::optional<cv::Matx33d> known_warp;
      if (continues && alignment.mode == "truth") known_warp = pairs.homography(p, {}, {});
      if (alignment.mode == "none") known_warp = cv::Matx33d::eye();
      r.t_s = double(frame.time_ns - t_first) * 1e-9;
      if (!r.image.empty()) r.aligned = chain.align(r.image, r.t_s, continues, known_warp);
      return r;
    };
    const auto policy = config.overlap ? std::launch::async : std::launch::deferred;
    const auto t_loop = Clock::now();
    std::future<Prepared> next;
    if (!flight.frames.empty()) next = std::async(policy, prepare, std::size_t(0));
    for (std::size_t k = 0; k < flight.frames.size(); ++k) {
      const data::Frame& frame = flight.frames[k];
      Prepared cur = next.get();
      if (k + 1 < flight.frames.size()) next = std::async(policy, prepare, k + 1);
      const cv::Mat& image = cur.image;
      const double t_s = cur.t_s;
      pipeline::FrameOutput o;
      if (image.empty())
        ++run.skipped_frames;
      else
        o = chain.finish(std::move(cur.aligned));
      run.times.decode += cur.decode_s;
      if (!o.align_method.empty()) ++run.align_methods[o.align_method];
      run.held_off += o.held_off;
      run.held_on += o.held_on;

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
      if (!image.empty()) annotator.add(int(k), image, frame, chosen, est, t_s);
      flight_inputs.push_back(tracker_input_frame(flight, frame, t_s, !image.empty(), o));
      results_off.push_back(results_entry(image_key(flight, frame), o.sc_off));
      if (classifier) results_on.push_back(results_entry(image_key(flight, frame), o.sc_on));
      per_frame_off.push_back(std::move(o.sc_off));
      per_frame_on.push_back(std::move(o.sc_on));
      ++run.frames;
      if (run.frames % 100 == 0) run.rss_mb.push_back({run.frames, resident_mb()});
      progress.advance();
    }
    run.loop_seconds += seconds_since(t_loop);
    tracker_inputs.push_back({{"id", flight.id}, {"frames", std::move(flight_inputs)}});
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

  failpoint("eval.tracked");
  write_json_atomic(out / "results_sc_off.json", results_off);
  write_json_atomic(out / "results.json", classifier ? results_on : results_off);
  write_json_atomic(out / "tracks.json", tracks);
  write_json_atomic(out / kTrackerInputsFile, {{"version", kTrackerInputsVersion},
                                               {"has_sc", classifier != nullptr},
                                               {"flights", std::move(tracker_inputs)}});
  write_json_atomic(out / "metrics.json",
                    {{"sc_off", eval::to_json(run.sc_off)},
                     {"sc_on", classifier ? eval::to_json(run.sc_on) : Json()},
                     {"skipped_frames", run.skipped_frames}});
  finish_output_dir(out);
  run.seconds = seconds_since(t0);
  run.frames_per_s = run.seconds > 0 ? double(run.frames) / run.seconds : 0;
  return run;
}

namespace {

Json ms_per_frame(const TrackRun& r) {
  const double k = r.frames > 0 ? 1e3 / double(r.frames) : 0;
  const pipeline::StageTimes& t = r.times;
  return {{"decode", t.decode * k},         {"align", t.align * k},       {"detect", t.detect * k},
          {"classifier", t.classifier * k}, {"tracking", t.tracking * k}, {"total", t.total() * k}};
}

Json held_json(const TrackRun& r) {
  const auto one = [](const pipeline::OffsetTracker::Held& h) {
    return Json{{"image_fixed", h.image_fixed}, {"unconfirmed", h.unconfirmed}};
  };
  Json j = {{"sc_off", one(r.held_off)}};
  if (r.has_sc) j["sc_on"] = one(r.held_on);
  return j;
}

}  // namespace

Json to_json(const TrackRun& r) {
  Json j = {{"flights", r.flights},
            {"frames", r.frames},
            {"skipped_frames", r.skipped_frames},
            {"seconds", r.seconds},
            {"frames_per_s", r.frames_per_s},
            {"loop_seconds", r.loop_seconds},
            {"loop_frames_per_s", r.loop_seconds > 0 ? double(r.frames) / r.loop_seconds : 0.0},
            {"ms_per_frame", ms_per_frame(r)},
            {"peak_rss_mb", r.peak_rss_mb},
            {"align_methods", r.align_methods},
            {"held_back", held_json(r)},
            {"rss_mb", r.rss_mb},
            {"sc_off", eval::to_json(r.sc_off)},
            {"sc_on", r.has_sc ? eval::to_json(r.sc_on) : Json()}};
  if (r.has_sc) j["classifier_threshold"] = r.classifier_threshold;
  j["backend"] = r.backend;
  j["inference"] = r.inference;
  return j;
}

std::vector<eval::ReportColumn> report_columns(const TrackRun& r) {
  std::vector<eval::ReportColumn> columns = {{"SC off", r.sc_off}};
  if (r.has_sc) columns.push_back({"SC on", r.sc_on});
  return columns;
}

std::string format_run(const TrackRun& r) {
  const double k = r.frames > 0 ? 1e3 / double(r.frames) : 0;
  const pipeline::StageTimes& t = r.times;
  char line[320];
  std::snprintf(
      line, sizeof line,
      "%lld flights, %lld frames in %.1f s (%.2f frames/s); ms/frame: decode %.1f, align %.1f, "
      "detect %.1f, classifier %.1f, tracking %.2f; peak RSS %.0f MiB\n",
      (long long)r.flights, (long long)r.frames, r.seconds, r.frames_per_s, t.decode * k,
      t.align * k, t.detect * k, t.classifier * k, t.tracking * k, r.peak_rss_mb);
  std::string out = line;
  if (!r.align_methods.empty()) {
    out += "alignment of the frames with a pair:";
    for (const auto& [method, n] : r.align_methods) out += " " + method + " " + std::to_string(n);
    out += "\n";
  }
  const auto held = [](const pipeline::OffsetTracker::Held& h) {
    return std::to_string(h.image_fixed) + " image-fixed, " + std::to_string(h.unconfirmed) +
           " unconfirmed";
  };
  out += "detections the tracker held back: SC off " + held(r.held_off) +
         (r.has_sc ? "; SC on " + held(r.held_on) : std::string()) + "\n";
  if (r.skipped_frames)
    out += std::to_string(r.skipped_frames) +
           " unreadable frame(s) skipped (reader.missing_images): no detections there\n";
  return out + eval::format_track_table(report_columns(r));
}

}  // namespace airtrack::jobs
