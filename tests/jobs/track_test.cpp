// `airtrack track` end to end on a tiny generated dataset: every output file, the AOT results
// format (box centres, track ids shared with tracks.json), rescoring the written results, a
// malformed results file, and a classifier of known output.
#include "jobs/track.hpp"

#include <cmath>
#include <fstream>
#include <map>

#include <unistd.h>

#include <gtest/gtest.h>
#include <torch/torch.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "jobs/chain.hpp"
#include "jobs/eval_chain.hpp"
#include "jobs/retrack.hpp"
#include "pipeline/frame_detector.hpp"
#include "tests/train/fixtures.hpp"

namespace airtrack::jobs {
namespace {

namespace fs = std::filesystem;

class TrackJob : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("airtrack_track_job_test_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    train::testing::generate_tiny_flights(root_ / "data");
    train::testing::train_two_step_detector(root_ / "data", root_ / "det");
    // A classifier of known output (P = sigmoid(-5) = 0.007 < 0.5: rejects everything).
    train::testing::write_constant_classifier(root_ / "reject.pt", -5.0);
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  static jobs::TrackConfig config() {
    jobs::TrackConfig c;
    c.decode.threshold = 0;
    c.decode.top_k = 3;
    c.metrics.score_threshold = 0;
    // Every tracked detection reported with the detector's score: these 4-frame flights check
    // the plumbing (min_hits and the track score: offset_tracker_test).
    c.tracker.min_hits = 1;
    c.tracker.score = "detection";
    return c;
  }
  static jobs::TrackInputs inputs() {
    jobs::TrackInputs in;
    in.detector = root_ / "det" / "checkpoints" / "last.pt";
    in.data = root_ / "data";
    return in;
  }
  static Json read(const fs::path& p) { return Json::parse(read_file(p)); }
  /// A copy of the tiny set without flight 0's frame 2 image (a gap in the middle of a flight).
  static fs::path data_without_frame(const std::string& name) {
    const fs::path data = root_ / name;
    fs::remove_all(data);
    fs::copy(root_ / "data", data, fs::copy_options::recursive);
    const data::Dataset ds = data::read_aot(data);
    fs::remove(data / "Images" / ds.flights[0].id / ds.flights[0].frames[2].img_name);
    return data;
  }
  /// The networks of `in`, with a copy of the detector run's config whose reader skips a
  /// missing image (the run's own fails on it).
  static jobs::ChainModels skipping_models(const jobs::TrackConfig& c,
                                           const jobs::TrackInputs& in) {
    jobs::ChainModels models = jobs::load_chain_models(c, in, c10::Device(c10::kCPU));
    models.detector_config.reader.missing_images = "skip";
    return models;
  }

  static fs::path root_;
};

fs::path TrackJob::root_;

TEST_F(TrackJob, WritesResultsTracksAndMetricsThatRescoreTheSame) {
  const fs::path out = root_ / "run";
  const jobs::TrackRun r = jobs::track(config(), inputs(), out);
  for (const char* f : {"results.json", "results_sc_off.json", "tracks.json", "metrics.json",
                        "config.resolved.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  EXPECT_EQ(r.flights, 2);
  EXPECT_EQ(r.frames, 8);
  EXPECT_FALSE(r.has_sc);

  const Json results = read(out / "results.json");
  const Json tracks = read(out / "tracks.json");
  ASSERT_EQ(results.size(), 8u);  // one entry per frame, the first of each flight included
  ASSERT_EQ(tracks.size(), 8u);
  EXPECT_EQ(results, read(out / "results_sc_off.json"));
  const data::Dataset ds = data::read_aot(root_ / "data");
  std::size_t i = 0, with_dets = 0;
  for (const data::Flight& f : ds.flights)
    for (std::size_t k = 0; k < f.frames.size(); ++k, ++i) {
      const Json& e = results[i];
      EXPECT_EQ(e["img_name"], f.id + "/" + f.frames[k].img_name);
      EXPECT_TRUE(fs::exists(root_ / "data" / "Images" / e["img_name"].get<std::string>()));
      EXPECT_EQ(tracks[i]["img_name"], e["img_name"]);
      // The first frame has no (t-1, t) pair; every other frame has top_k detections.
      EXPECT_EQ(e["detections"].size(), k == 0 ? 0u : 3u);
      const Json& tr = tracks[i]["tracks"];
      ASSERT_EQ(tr.size(), e["detections"].size());
      for (std::size_t d = 0; d < tr.size(); ++d) {
        // x, y: the box centre of tracks.json's [x_left, y_top, w, h], by hand.
        const Json& det = e["detections"][d];
        const Json& box = tr[d]["box"];
        EXPECT_DOUBLE_EQ(det["x"].get<double>(), box[0].get<double>() + box[2].get<double>() / 2);
        EXPECT_DOUBLE_EQ(det["y"].get<double>(), box[1].get<double>() + box[3].get<double>() / 2);
        EXPECT_EQ(det["w"], box[2]);
        EXPECT_EQ(det["n"], "airborne");
        EXPECT_GE(det["track_id"].get<std::int64_t>(), 0);
        EXPECT_EQ(det["track_id"], tr[d]["id"]);
        EXPECT_TRUE(tr[d]["tcpa_s"].is_null() || tr[d]["tcpa_s"].is_number());
        ++with_dets;
      }
    }
  EXPECT_EQ(with_dets, 2u * 3 * 3);
  EXPECT_DOUBLE_EQ(
      tracks[1]["time_s"].get<double>(),
      double(ds.flights[0].frames[1].time_ns - ds.flights[0].frames[0].time_ns) * 1e-9);

  const Json metrics = read(out / "metrics.json");
  EXPECT_TRUE(metrics["sc_on"].is_null());
  EXPECT_EQ(metrics["sc_off"]["frames"], 8);
  // Score threshold 0: every detection is kept; some may be neither TP nor FP (ambiguous eIoU).
  EXPECT_LE(metrics["sc_off"]["false_positives"].get<std::int64_t>() +
                metrics["sc_off"]["true_positives"].get<std::int64_t>(),
            18);
  EXPECT_EQ(
      eval::to_json(jobs::score_results(out / "results.json", root_ / "data", config().metrics)),
      metrics["sc_off"]);
  EXPECT_EQ(eval::to_json(r.sc_off), metrics["sc_off"]);

  // An existing output folder is refused without overwrite.
  EXPECT_THROW(jobs::track(config(), inputs(), out), Error);
  EXPECT_NO_THROW(jobs::track(config(), inputs(), out, true));
}

TEST_F(TrackJob, OneFlightAndAnUnknownFlight) {
  jobs::TrackInputs in = inputs();
  const data::Dataset ds = data::read_aot(root_ / "data");
  in.flight = ds.flights[1].id;
  const jobs::TrackRun r = jobs::track(config(), in, root_ / "one");
  EXPECT_EQ(r.flights, 1);
  EXPECT_EQ(r.frames, 4);
  EXPECT_EQ(eval::to_json(jobs::score_results(root_ / "one" / "results.json", root_ / "data",
                                              config().metrics)),
            read(root_ / "one" / "metrics.json")["sc_off"]);
  in.flight = "nope";
  try {
    jobs::track(config(), in, root_ / "none");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find("nope"), std::string::npos) << e.what();
  }
}

TEST_F(TrackJob, OverlappedStagesGiveTheSameOutputsAsSequential) {
  // Decode + align of frame t+1 on a second thread beside detection + tracking of frame t: the
  // same results, tracks and metrics (LK alignment: the aligner really runs on that thread; a
  // missing image in the middle of a flight checks the pairing across the gap).
  jobs::TrackConfig c = config();
  c.alignment = "lk";
  jobs::TrackInputs in = inputs();
  in.data = data_without_frame("data_gap");
  in.classifier = root_ / "reject.pt";
  const jobs::ChainModels models = skipping_models(c, in);
  const auto run = [&](bool overlap, const fs::path& out) {
    c.overlap = overlap;
    return jobs::track(c, in, out, true, c10::Device(c10::kCPU), &models);
  };
  const jobs::TrackRun seq = run(false, root_ / "seq");
  const jobs::TrackRun ovl = run(true, root_ / "ovl");
  // The preflight drops the unreadable frame: 7 frames.
  EXPECT_EQ(seq.frames, 7);
  EXPECT_EQ(ovl.frames, 7);
  for (const char* f : {"results.json", "results_sc_off.json", "tracks.json", "metrics.json"})
    EXPECT_EQ(read(root_ / "ovl" / f), read(root_ / "seq" / f)) << f;
  // Flight 0's frame 3 follows the gap: no pair, no detections; the first frame of each flight
  // neither; every other frame has top_k = 3.
  const Json results = read(root_ / "ovl" / "results_sc_off.json");
  ASSERT_EQ(results.size(), 7u);
  for (std::size_t i = 0; i < 7; ++i)
    EXPECT_EQ(results[i]["detections"].size(), i == 0 || i == 2 || i == 3 ? 0u : 3u) << i;
  EXPECT_EQ(ovl.align_methods, seq.align_methods);
  std::int64_t aligned = 0;  // LK, or identity where LK is rejected: the 4 frames with a pair
  for (const auto& [method, n] : seq.align_methods) aligned += n;
  EXPECT_EQ(aligned, 4);
}

TEST_F(TrackJob, RetrackReplaysTheTrackersExactlyWithAnyTrackerSettings) {
  // A flight with a dropped frame (the preflight skips the unreadable image) and a classifier
  // that rejects everything: the replay must feed SC on the classifier's survivors (none), not
  // the detector's, and follow the chain's frames, not the dataset's.
  const fs::path data = data_without_frame("data_retrack");
  jobs::TrackInputs in = inputs();
  in.data = data;
  in.classifier = root_ / "reject.pt";
  const jobs::TrackConfig c = config();
  const jobs::ChainModels models = skipping_models(c, in);
  const auto chain = [&](const jobs::TrackConfig& cfg, const fs::path& out) {
    return jobs::track(cfg, in, out, true, c10::Device(c10::kCPU), &models);
  };
  const auto same_outputs = [&](const fs::path& a, const fs::path& b) {
    for (const char* f : {"results.json", "results_sc_off.json"})
      EXPECT_EQ(read(a / f), read(b / f)) << f;
    for (const char* column : {"sc_off", "sc_on"})  // the chain's file also counts skipped frames
      EXPECT_EQ(read(a / "metrics.json")[column], read(b / "metrics.json")[column]) << column;
  };

  // The chain's settings: the replay writes the chain's results and metrics.
  const jobs::TrackRun run = chain(c, root_ / "rt_chain");
  const fs::path inputs_file = root_ / "rt_chain" / jobs::kTrackerInputsFile;
  const Json stored = read(inputs_file);
  EXPECT_EQ(stored["version"], 1);
  EXPECT_EQ(stored["has_sc"], true);
  ASSERT_EQ(stored["flights"].size(), 2u);
  EXPECT_EQ(stored["flights"][0]["frames"].size(), 3u);  // frame 2 dropped by the preflight
  EXPECT_EQ(stored["flights"][1]["frames"].size(), 4u);
  // Flight 1, frame 1: a pair, top_k = 3 detections, none past the classifier.
  const Json& f11 = stored["flights"][1]["frames"][1];
  EXPECT_EQ(f11["has_pair"], true);
  EXPECT_EQ(f11["detections"].size(), 3u);
  EXPECT_TRUE(f11["classified"].empty());
  const jobs::RetrackRun same = jobs::retrack(c, inputs_file, data, root_ / "rt_same");
  EXPECT_EQ(same.frames, run.frames);
  EXPECT_TRUE(same.has_sc);
  same_outputs(root_ / "rt_same", root_ / "rt_chain");
  EXPECT_TRUE(fs::exists(root_ / "rt_same" / "report.md"));
  // min_hits 1: every detection reported; 4 frames have a pair (flight 0's frame 1, flight 1's
  // frames 1-3; flight 0's frame 3 follows the dropped one), 3 detections each.
  std::size_t replayed = 0;
  for (const Json& e : read(root_ / "rt_same" / "results_sc_off.json"))
    replayed += e["detections"].size();
  EXPECT_EQ(replayed, 12u);

  // Other tracker and intruder settings: the replay equals the chain run with them.
  jobs::TrackConfig other = c;
  other.tracker.min_hits = 2;  // the first detection of each track held back
  other.tracker.kappa = 2;
  other.tracker.kappa_size = 0;
  other.intruder.range_alpha = 0.9;
  chain(other, root_ / "rt_chain2");
  const jobs::RetrackRun r2 = jobs::retrack(other, inputs_file, data, root_ / "rt_other");
  same_outputs(root_ / "rt_other", root_ / "rt_chain2");
  // ... and differs from the first settings' (min_hits 2 holds back detections).
  EXPECT_LT(r2.sc_off.true_positives + r2.sc_off.false_positives,
            same.sc_off.true_positives + same.sc_off.false_positives);
  EXPECT_THROW(jobs::retrack(c, inputs_file, data, root_ / "rt_same"), Error);  // not empty

  // Malformed inputs: an input error naming the file and the entry.
  const fs::path bad = root_ / "bad_inputs.json";
  Json wrong_flight = stored, wrong_frame = stored, no_warp = stored;
  wrong_flight["flights"][0]["id"] = "nope";
  wrong_frame["flights"][1]["frames"][2]["img_name"] = "x/y.png";
  no_warp["flights"][1]["frames"][1]["prev_to_cur"] = Json::array({1, 0, 0});
  for (const auto& [doc, field] : std::vector<std::pair<Json, std::string>>{
           {Json{{"version", 2}, {"has_sc", false}, {"flights", Json::array()}}, "/version"},
           {wrong_flight, "/flights/0/id"},
           {wrong_frame, "/flights/1/frames/2/img_name"},
           {no_warp, "/flights/1/frames/1/prev_to_cur"}}) {
    write_file_atomic(bad, doc.dump());
    try {
      jobs::retrack(c, bad, data, root_ / "rt_bad", true);
      FAIL() << field;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kInput);
      EXPECT_NE(std::string(e.what()).find(bad.string() + field), std::string::npos) << e.what();
    }
  }
}

TEST_F(TrackJob, RetrackWithAClassifierGivesWhatTheChainGivesWithIt) {
  // A classifier whose scores depend on the crops of both frames, replayed over the inputs of
  // a run without one: SC on must equal the chain's with that classifier (the same frames, the
  // same warp, the same crops), and the inputs it writes must replay to the same.
  const fs::path crops = root_ / "by_crops.pt";
  train::testing::write_constant_classifier(crops, 0.0, 0.1);
  jobs::TrackConfig c = config();
  jobs::track(c, inputs(), root_ / "rc_plain");
  jobs::TrackInputs in = inputs();
  in.classifier = crops;
  const auto reported = [&](const char* file) {
    std::size_t n = 0;
    for (const Json& e : read(root_ / "rc_chain" / file)) n += e["detections"].size();
    return n;
  };
  // The threshold at which the classifier keeps about half of the 18 detections, with scores
  // on both sides close to it, so that a crop cut a pixel off would change which (its logits,
  // w . features, are small and share a sign: the threshold is found by bisection, not
  // assumed; what it keeps falls as the threshold rises).
  std::size_t kept = 18;
  double lo = 0, hi = 1;
  for (int i = 0; i < 24 && kept != 9; ++i) {
    c.classifier_threshold = (lo + hi) / 2;
    jobs::track(c, in, root_ / "rc_chain", true);
    kept = reported("results.json");
    (kept > 9 ? lo : hi) = c.classifier_threshold;
  }
  EXPECT_EQ(reported("results_sc_off.json"), 18u);
  ASSERT_GT(kept, 0u);
  ASSERT_LT(kept, 18u);

  const jobs::RetrackRun r = jobs::retrack(c, root_ / "rc_plain" / jobs::kTrackerInputsFile,
                                           root_ / "data", root_ / "rc_replay", false, crops);
  EXPECT_TRUE(r.has_sc);
  EXPECT_EQ(r.classifier_threshold, c.classifier_threshold);
  for (const char* f : {"results.json", "results_sc_off.json"})
    EXPECT_EQ(read(root_ / "rc_replay" / f), read(root_ / "rc_chain" / f)) << f;
  EXPECT_EQ(read(root_ / "rc_replay" / "metrics.json")["sc_on"],
            read(root_ / "rc_chain" / "metrics.json")["sc_on"]);
  const Json written = read(root_ / "rc_replay" / jobs::kTrackerInputsFile);
  const Json stored = read(root_ / "rc_chain" / jobs::kTrackerInputsFile);
  EXPECT_EQ(written["has_sc"], true);
  for (std::size_t f = 0; f < 2; ++f)
    for (std::size_t k = 0; k < 4; ++k)
      EXPECT_EQ(written["flights"][f]["frames"][k]["classified"],
                stored["flights"][f]["frames"][k]["classified"])
          << f << "/" << k;
  jobs::retrack(c, root_ / "rc_replay" / jobs::kTrackerInputsFile, root_ / "data",
                root_ / "rc_again");
  EXPECT_EQ(read(root_ / "rc_again" / "results.json"), read(root_ / "rc_chain" / "results.json"));

  // A missing frame image is an input error naming it (the chain had read it).
  const fs::path data = data_without_frame("data_reclassify");
  try {
    jobs::retrack(c, root_ / "rc_plain" / jobs::kTrackerInputsFile, data, root_ / "rc_missing",
                  false, crops);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find(".png"), std::string::npos) << e.what();
  }
}

TEST_F(TrackJob, ARejectingClassifierEmptiesScOnOnly) {
  jobs::TrackInputs in = inputs();
  in.classifier = root_ / "reject.pt";
  const fs::path out = root_ / "sc";
  const jobs::TrackRun r = jobs::track(config(), in, out);
  EXPECT_TRUE(r.has_sc);
  EXPECT_EQ(r.classifier_threshold, 0.5);
  EXPECT_GT(r.sc_off.true_positives + r.sc_off.false_positives, 0);
  EXPECT_EQ(r.sc_on.true_positives + r.sc_on.false_positives, 0);
  std::size_t on = 0, off = 0;
  for (const Json& e : read(out / "results.json")) on += e["detections"].size();
  for (const Json& e : read(out / "results_sc_off.json")) off += e["detections"].size();
  EXPECT_EQ(on, 0u);
  EXPECT_EQ(off, 18u);
  for (const Json& f : read(out / "tracks.json")) EXPECT_TRUE(f["tracks"].empty());
  const Json metrics = read(out / "metrics.json");
  EXPECT_EQ(
      eval::to_json(jobs::score_results(out / "results.json", root_ / "data", config().metrics)),
      metrics["sc_on"]);
  EXPECT_EQ(eval::to_json(
                jobs::score_results(out / "results_sc_off.json", root_ / "data", config().metrics)),
            metrics["sc_off"]);
}

TEST_F(TrackJob, TunedThresholdsAreTheRuleOnTheRescoredResultsAndApplyToEval) {
  jobs::TrackConfig c = config();
  c.thresholds.rule = "max_f1";
  c.thresholds.step = 0.25;
  c.thresholds.max_threshold = 0.75;
  jobs::TrackInputs in = inputs();
  in.classifier = root_ / "reject.pt";
  const fs::path out = root_ / "tune";
  const jobs::ThresholdTuning t = jobs::tune_thresholds(c, in, out);
  EXPECT_TRUE(fs::exists(out / "threshold_sweep.png"));
  const Json file = read(out / "thresholds.json");
  EXPECT_EQ(file["split"], "all");
  EXPECT_EQ(file["rule"]["rule"], "max_f1");
  EXPECT_EQ(file["sc_off"], eval::to_json(t.sc_off));
  // SC off: the candidates 0, 0.25, 0.5, 0.75, each the written results scored there, and the
  // chosen one of the highest F1.
  ASSERT_EQ(t.sc_off.sweep.size(), 4u);
  double best_f1 = -1;
  for (std::size_t i = 0; i < 4; ++i) {
    const eval::ThresholdPoint& p = t.sc_off.sweep[i];
    EXPECT_DOUBLE_EQ(p.threshold, 0.25 * double(i));
    eval::TrackMetricsParams params = c.metrics;
    params.score_threshold = p.threshold;
    const eval::TrackMetrics m =
        jobs::score_results(out / "results_sc_off.json", root_ / "data", params);
    EXPECT_EQ(p.true_positives, m.true_positives);
    EXPECT_EQ(p.false_positives, m.false_positives);
    if (std::isfinite(p.f1)) best_f1 = std::max(best_f1, p.f1);
  }
  // The run itself scored at the config's threshold 0: the first candidate.
  EXPECT_EQ(t.sc_off.sweep[0].true_positives, t.run.sc_off.true_positives);
  EXPECT_EQ(t.sc_off.sweep[0].false_positives, t.run.sc_off.false_positives);
  ASSERT_GE(best_f1, 0);  // the two-step detector finds some of the tiny flights' aircraft
  EXPECT_TRUE(t.sc_off.rule_met);
  for (const eval::ThresholdPoint& p : t.sc_off.sweep) {
    if (p.threshold == t.sc_off.threshold) {
      EXPECT_DOUBLE_EQ(p.f1, best_f1);
    }
  }
  // SC on: the classifier rejects everything, so no candidate has a precision or an F1: the
  // rule is not met and the lowest candidate stands.
  EXPECT_FALSE(t.sc_on.rule_met);
  EXPECT_DOUBLE_EQ(t.sc_on.threshold, 0.0);
  for (const eval::ThresholdPoint& p : t.sc_on.sweep) EXPECT_TRUE(std::isnan(p.precision));

  // The file applied: SC off and SC on thresholds, which track() scores each column at.
  jobs::TrackConfig applied = config();
  jobs::apply_thresholds(out / "thresholds.json", applied);
  EXPECT_DOUBLE_EQ(applied.metrics.score_threshold, t.sc_off.threshold);
  EXPECT_DOUBLE_EQ(applied.sc_on_score_threshold, 0.0);
  applied.metrics.score_threshold = 0.5;
  applied.sc_on_score_threshold = 0.25;
  const jobs::TrackRun r = jobs::track(applied, in, root_ / "applied");
  EXPECT_DOUBLE_EQ(r.sc_off.score_threshold, 0.5);
  EXPECT_DOUBLE_EQ(r.sc_on.score_threshold, 0.25);

  // A file that is not one: an input error naming the file and the field.
  const fs::path bad = root_ / "bad_thresholds.json";
  for (const auto& [text, field] : std::vector<std::pair<std::string, std::string>>{
           {R"({"sc_off": {"threshold": 2}, "sc_on": null})", "sc_off/threshold"},
           {R"({"sc_on": null})", "sc_off"},
           {R"({"sc_off": {"threshold": 0.5}, "sc_on": {"threshold": "x"}})", "sc_on/threshold"},
           {"[", "not JSON"}}) {
    write_file_atomic(bad, text);
    try {
      jobs::apply_thresholds(bad, applied);
      FAIL() << text;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kInput);
      EXPECT_NE(std::string(e.what()).find(bad.string() + ": "), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  }
}

TEST_F(TrackJob, SizeBandThresholdsAreChosenAppliedAndScoredAsChosen) {
  jobs::TrackConfig c = config();
  c.thresholds.rule = "max_f1";
  c.thresholds.step = 0.25;
  c.thresholds.max_threshold = 0.75;
  c.thresholds.size_edges_px = {16};
  c.thresholds.each_background = true;
  const fs::path out = root_ / "tune_bands";
  const jobs::ThresholdTuning t = jobs::tune_thresholds(c, inputs(), out);
  ASSERT_EQ(t.sc_off.bands.size(), 2u);
  // The fixture's flights are all procedural skies: that kind's precision is the whole one.
  for (const eval::ThresholdPoint& p : t.sc_off.sweep) {
    ASSERT_EQ(p.background_precision.size(), 1u);
    const double kind = p.background_precision.at("procedural");
    EXPECT_TRUE(kind == p.precision || (std::isnan(kind) && std::isnan(p.precision)));
  }
  ASSERT_EQ(t.sc_off.size_thresholds.size(), 2u);
  EXPECT_EQ(t.sc_off.bands[0].sweep.size(), 4u);
  // Each band's sweep point is the written results scored with only that band kept.
  for (std::size_t b = 0; b < 2; ++b)
    for (const eval::ThresholdPoint& p : t.sc_off.bands[b].sweep) {
      eval::TrackMetricsParams params = c.metrics;
      params.size_edges_px = {16};
      params.size_thresholds = {2, 2};
      params.size_thresholds[b] = p.threshold;
      const eval::TrackMetrics m =
          jobs::score_results(out / "results_sc_off.json", root_ / "data", params);
      EXPECT_EQ(p.true_positives, m.true_positives);
      EXPECT_EQ(p.false_positives, m.false_positives);
    }
  EXPECT_EQ(read(out / "thresholds.json")["sc_off"]["size_edges_px"], Json({16}));

  // Replayed from the run's tracker inputs (`eval thresholds --inputs`): the same choice, and
  // the folder holds the inputs as a thresholds run does.
  const fs::path again = root_ / "retune_bands";
  const jobs::ThresholdTuning re =
      jobs::retune_thresholds(c, out / "tracker_inputs.json", root_ / "data", again);
  EXPECT_EQ(eval::to_json(re.sc_off), eval::to_json(t.sc_off));
  EXPECT_EQ(re.run.frames, t.run.frames);
  EXPECT_EQ(read_file(again / "tracker_inputs.json"), read_file(out / "tracker_inputs.json"));
  EXPECT_EQ(read(again / "thresholds.json")["inputs"], (out / "tracker_inputs.json").string());

  // Applied, the chain scores each band at its threshold and finds what the choice said.
  jobs::TrackConfig applied = config();
  jobs::apply_thresholds(out / "thresholds.json", applied);
  EXPECT_EQ(applied.metrics.size_edges_px, (std::vector<double>{16}));
  EXPECT_EQ(applied.metrics.size_thresholds, t.sc_off.size_thresholds);
  EXPECT_TRUE(applied.sc_on_size_thresholds.empty());  // no classifier: no SC-on column
  const jobs::TrackRun r = jobs::track(applied, inputs(), root_ / "applied_bands");
  EXPECT_EQ(r.sc_off.true_positives, t.sc_off.banded.true_positives);
  EXPECT_EQ(r.sc_off.false_positives, t.sc_off.banded.false_positives);
  EXPECT_EQ(r.sc_off.size_thresholds, t.sc_off.size_thresholds);

  // A band list that does not fit its edges: an input error naming the file and the column.
  const fs::path bad = root_ / "bad_bands.json";
  write_file_atomic(bad, R"({"sc_off": {"threshold": 0.5, "size_edges_px": [16, 8],
                              "size_thresholds": [0.5, 0.4, 0.3]}, "sc_on": null})");
  try {
    jobs::apply_thresholds(bad, applied);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find(bad.string() + ": sc_off: "), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("size_edges_px"), std::string::npos) << e.what();
  }
}

TEST_F(TrackJob, EvalWritesTheReportPlotsAndAnnotatedFrames) {
  jobs::TrackConfig c = config();
  c.annotate.every = 2;  // frames 0 and 2 of each 4-frame flight
  c.annotate.scale = 0.25;
  const fs::path out = root_ / "eval";
  const jobs::TrackRun r = jobs::evaluate_chain(c, inputs(), out);
  EXPECT_EQ(r.frames, 8);
  const std::string report = read_file(out / eval::kReportFile);
  EXPECT_NE(report.find("| metric | SC off |"), std::string::npos) << report;
  EXPECT_NE(report.find("| ARE (deg/s) |"), std::string::npos);
  for (const char* png : {eval::kPTrackPlot, eval::kRangeErrorPlot})
    EXPECT_EQ(cv::imread((out / png).string()).cols, 800) << png;
  const Json m = read(out / "metrics.json")["sc_off"];
  EXPECT_TRUE(m.contains("are_deg_s"));
  EXPECT_EQ(m["by_range"].size(), c.metrics.range_bins_m.size() - 1);
  // The per-stage times add up to no more than the whole run; the memory samples end at 8.
  EXPECT_GT(r.times.detect, 0);
  EXPECT_LE(r.times.total(), r.seconds);
  ASSERT_FALSE(r.rss_mb.empty());
  EXPECT_EQ(r.rss_mb.back().first, 8);
  EXPECT_GT(r.peak_rss_mb, 0);

  const data::Dataset ds = data::read_aot(root_ / "data");
  for (const data::Flight& f : ds.flights) {
    const fs::path dir = out / "annotated" / f.id;
    std::size_t jpgs = 0;
    for (const auto& e : fs::directory_iterator(dir)) jpgs += e.path().extension() == ".jpg";
    EXPECT_EQ(jpgs, 2u) << f.id;
    const cv::Mat first =
        cv::imread((dir / (fs::path(f.frames[0].img_name).stem().string() + ".jpg")).string());
    EXPECT_EQ(first.cols, int(std::lround(f.width * 0.25)));
    EXPECT_TRUE(fs::exists(out / "annotated" / (f.id + ".avi")));
    EXPECT_FALSE(fs::exists(out / "annotated" / (f.id + ".avi.tmp.avi")));
  }
}

TEST_F(TrackJob, ModelsOfARunFolderAndSplits) {
  const fs::path run = root_ / "runfolder";
  fs::create_directories(run / "detect" / "checkpoints");
  EXPECT_THROW(jobs::inputs_from_run(run), Error);  // no detector yet
  fs::copy_file(inputs().detector, run / "detect" / "checkpoints" / "best.pt");
  const jobs::TrackInputs in = jobs::inputs_from_run(run);
  EXPECT_EQ(in.detector, run / "detect" / "checkpoints" / "best.pt");
  EXPECT_FALSE(in.classifier.has_value());
  EXPECT_FALSE(in.secondary.has_value());

  // train + val = every flight, disjoint; an unknown split is a config error.
  const data::Dataset ds = data::read_aot(root_ / "data");
  recipe::DetectConfig dc;
  dc.data.val_fraction = 0.5;
  const data::Dataset train = data::select_split(ds, "train", dc.split(), "test"),
                      val = data::select_split(ds, "val", dc.split(), "test");
  ASSERT_EQ(train.flights.size() + val.flights.size(), 2u);
  ASSERT_EQ(val.flights.size(), 1u);
  EXPECT_NE(train.flights[0].id, val.flights[0].id);
  EXPECT_EQ(data::select_split(ds, "all", dc.split(), "test").flights.size(), 2u);
  EXPECT_THROW(data::select_split(ds, "test", dc.split(), "test"), Error);
}

TEST_F(TrackJob, AMalformedResultsFileIsAnInputErrorNamingIt) {
  const data::Dataset ds = data::read_aot(root_ / "data");
  const std::string img = ds.flights[0].id + "/" + ds.flights[0].frames[1].img_name;
  auto expect_error = [&](const std::string& name, const std::string& text,
                          const std::string& mentions) {
    const fs::path p = root_ / name;
    std::ofstream(p) << text;
    try {
      jobs::score_results(p, root_ / "data", config().metrics);
      FAIL() << text;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kInput) << e.what();
      EXPECT_NE(std::string(e.what()).find(p.string()), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(mentions), std::string::npos) << e.what();
    }
  };
  expect_error("bad1.json", "{not json", "not JSON");
  expect_error("bad2.json", "{}", "expected a list");
  expect_error("bad3.json",
               "[{\"img_name\": \"" + img +
                   "\", \"detections\": [{\"x\": 1, \"y\": 2, \"w\": 3, \"s\": 0.5}]}]",
               "[0]/detections/0/h");
  expect_error("bad4.json", "[{\"img_name\": \"x/y.png\", \"detections\": []}]", "[0]/img_name");
  expect_error("bad5.json",
               "[{\"img_name\": \"" + img + "\", \"detections\": []}, {\"img_name\": \"" + img +
                   "\", \"detections\": []}]",
               "already listed at [0]");
  // A bare AOT image name is accepted when it is unique.
  const fs::path ok = root_ / "bare.json";
  std::ofstream(ok)
      << "[{\"img_name\": \"" << ds.flights[0].frames[1].img_name
      << "\", \"detections\": [{\"x\": 10, \"y\": 10, \"w\": 4, \"h\": 4, \"s\": 0.9, "
         "\"track_id\": 3}]}]";
  const eval::TrackMetrics m = jobs::score_results(ok, root_ / "data", config().metrics);
  EXPECT_EQ(m.frames, 4);
  EXPECT_LE(m.true_positives + m.false_positives, 1);
}

}  // namespace
}  // namespace airtrack::jobs
