// Tracking metrics: the paper's P, R, FPPI, IDSPI, EDR and the AOT
// evaluator's encounters, EDR at 300 m, HFAR, AFDR, on hand-made flights whose numbers are
// worked out in the comments. Frames are at 10 Hz (time = blob.frame x 100 ms), boxes 10x10
// (area 100: not grown by the extended IoU) unless said otherwise.
#include "eval/track_metrics.hpp"

#include <cmath>
#include <functional>
#include <tuple>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "eval/interval.hpp"

namespace airtrack::eval {
namespace {

constexpr std::int64_t kFrameNs = 100'000'000;  // 10 Hz
constexpr std::int64_t kMiss = -99;             // "no detection" for track_of below

data::Object object(const std::string& id, double x, double y, float range_m = NAN,
                    data::Horizon horizon = data::Horizon::kUnclear) {
  data::Object o;
  o.id = id;
  o.cls = data::class_from_id(id);
  o.box = {x, y, 10, 10};
  o.range_m = range_m;
  o.horizon = horizon;
  return o;
}

Detection det(double x, double y, std::int64_t track_id, float score = 0.9f) {
  Detection d;
  d.box = {x, y, 10, 10};
  d.score = score;
  d.track_id = track_id;
  return d;
}

/// A flight whose frames have these blob.frame indices, no objects yet.
data::Flight flight(const std::string& id, const std::vector<int>& indices) {
  data::Flight f;
  f.id = id;
  for (const int i : indices) {
    data::Frame fr;
    fr.time_ns = i * kFrameNs;
    fr.index = i;
    fr.img_name = std::to_string(fr.time_ns) + id + ".png";
    f.frames.push_back(fr);
  }
  return f;
}

std::vector<int> range_of(int begin, int end) {  // [begin, end)
  std::vector<int> v;
  for (int i = begin; i < end; ++i) v.push_back(i);
  return v;
}

using PerFrame = std::vector<std::vector<Detection>>;

/// One flight of `range.size()` frames (blob.frame 0, 1, ...) with Airplane1 at (100, 100) at
/// range[i]; frame i has a detection on it with track track_of(i) unless that is kMiss.
TrackMetrics one_encounter(const std::vector<float>& range,
                           const std::function<std::int64_t(int)>& track_of) {
  data::Flight f = flight("f", range_of(0, int(range.size())));
  PerFrame dets(f.frames.size());
  for (std::size_t i = 0; i < range.size(); ++i) {
    f.frames[i].objects.push_back(object("Airplane1", 100, 100, range[i]));
    if (track_of(int(i)) != kMiss) dets[i].push_back(det(100, 100, track_of(int(i))));
  }
  TrackMetricsCounter c({});
  c.add_flight(f, dets);
  return c.metrics();
}

std::vector<float> linear_range(int n, float start, float step) {
  std::vector<float> r;
  for (int i = 0; i < n; ++i) r.push_back(start + step * float(i));
  return r;
}

// ---- Paper metrics --------------------------------------------------------------------------

/// Frame 0: A (above the horizon) and B (below); a TP on A (track 1), an FP (track 2), and a
/// hit on B scoring 0.4 (ignored at 0.5). Frame 1: A; a TP (track 1) and a duplicate at
/// (102, 100) scoring 0.6 (IoU 80 / 120: neither). Frame 2: no object; an FP (track 3).
TEST(TrackMetrics, PrecisionRecallFppiByHand) {
  data::Flight f = flight("f", {0, 1, 2});
  f.frames[0].objects = {object("Airplane1", 100, 100, NAN, data::Horizon::kAbove),
                         object("Bird1", 300, 300, NAN, data::Horizon::kBelow)};
  f.frames[1].objects = {object("Airplane1", 100, 100, NAN, data::Horizon::kAbove)};
  const PerFrame dets = {{det(100, 100, 1), det(600, 600, 2), det(300, 300, 9, 0.4f)},
                         {det(100, 100, 1), det(102, 100, 4, 0.6f)},
                         {det(50, 50, 3)}};
  TrackMetricsCounter c({});
  c.add_flight(f, dets);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.frames, 3);
  EXPECT_EQ(m.truth, 3);  // A, B, A
  EXPECT_EQ(m.true_positives, 2);
  EXPECT_EQ(m.false_positives, 2);
  EXPECT_EQ(m.precision, 0.5);            // 2 / (2 + 2)
  EXPECT_NEAR(m.recall, 2.0 / 3, 1e-12);  // A twice of A, B, A
  EXPECT_NEAR(m.fppi, 2.0 / 3, 1e-12);    // 2 FP / 3 frames
  EXPECT_EQ(m.id_switches, 0);            // A: track 1, then track 1
  EXPECT_EQ(m.idspi, 0.0);
  // Above: A twice, both matched; below: B, missed. Each split's precision counts both FPs.
  EXPECT_EQ(m.above.truth, 2);
  EXPECT_EQ(m.above.recall, 1.0);
  EXPECT_EQ(m.above.precision, 0.5);  // 2 / (2 + 2)
  EXPECT_EQ(m.below.truth, 1);
  EXPECT_EQ(m.below.recall, 0.0);
  EXPECT_EQ(m.below.precision, 0.0);  // 0 / (0 + 2)
  EXPECT_TRUE(std::isnan(m.edr));     // no planned object
  // Objects behind P and R: (f, Airplane1) and (f, Bird1). Wilson 95 % of 2 / 4: p 0.5, n 4,
  // z^2 / n = 0.9604: centre 0.5, half 1.96 / 1.9604 x sqrt(0.0625 + 0.0600) = 0.3500.
  EXPECT_EQ(m.objects, 2);
  EXPECT_EQ(m.flights, 1);
  EXPECT_NEAR(m.precision_ci.lo, 0.15004, 1e-5);
  EXPECT_NEAR(m.precision_ci.hi, 0.84996, 1e-5);
  EXPECT_NEAR(m.recall_ci.lo, 0.20766, 1e-5);  // 2 / 3
  EXPECT_NEAR(m.recall_ci.hi, 0.93851, 1e-5);
  EXPECT_TRUE(std::isnan(m.edr_ci.lo));  // no encounter: no interval
  // AOT: FPs of tracks 2 and 3 in one flight: 2 / (1 x 2/60 h) = 60 per hour; FPPI as above.
  EXPECT_EQ(m.aot.false_tracks, 2);
  EXPECT_NEAR(m.aot.hfar, 60.0, 1e-9);
  EXPECT_NEAR(m.aot.fppi, 2.0 / 3, 1e-12);
  EXPECT_EQ(m.aot.encounters, 0);
  EXPECT_TRUE(std::isnan(m.aot.edr_300));
  EXPECT_TRUE(std::isnan(m.aot.afdr));

  const Json j = to_json(m);
  EXPECT_EQ(j["frames"], 3);
  EXPECT_EQ(j["precision"], 0.5);
  EXPECT_EQ(j["idspi"], 0.0);
  EXPECT_TRUE(j["edr"].is_null());
  EXPECT_NEAR(j["aot"]["hfar"].get<double>(), 60.0, 1e-9);
  EXPECT_TRUE(j["aot"]["edr_300"].is_null());
  EXPECT_TRUE(j["aot"]["afdr"].is_null());
  EXPECT_EQ(j["aot"]["encounters"], 0);
  EXPECT_EQ(j["horizon"]["below"]["recall"], 0.0);
  EXPECT_EQ(j["objects"], 2);
  EXPECT_NEAR(j["precision_ci"][0].get<double>(), 0.15004, 1e-5);
  EXPECT_TRUE(j["edr_ci"].is_null());
}

/// Flight a: Airplane1 hit in its 3 frames (TP 3). Flight b: hit in frame 0, an FP in frame 1
/// (TP 1, FP 1, 2 frames). A draw of two flights is aa, ab or bb with chances 1/4, 1/2, 1/4: P
/// 6/6, 4/5, 2/4 and FPPI 0/6, 1/5, 2/4, so the flight intervals are [0.5, 1] and [0, 0.5];
/// R is 1 in every draw.
TEST(TrackMetrics, FlightBootstrapIntervalsByHand) {
  data::Flight a = flight("a", {0, 1, 2}), b = flight("b", {0, 1});
  for (auto& fr : a.frames) fr.objects = {object("Airplane1", 100, 100)};
  b.frames[0].objects = {object("Airplane1", 100, 100)};
  TrackMetricsCounter c({});
  c.add_flight(a, {{det(100, 100, 1)}, {det(100, 100, 1)}, {det(100, 100, 1)}});
  c.add_flight(b, {{det(100, 100, 1)}, {det(500, 500, 2)}});
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.precision, 0.8);
  EXPECT_EQ(m.precision_ci_flights.lo, 0.5);
  EXPECT_EQ(m.precision_ci_flights.hi, 1.0);
  EXPECT_EQ(m.recall_ci_flights.lo, 1.0);
  EXPECT_EQ(m.recall_ci_flights.hi, 1.0);
  EXPECT_EQ(m.fppi_ci_flights.lo, 0.0);
  EXPECT_EQ(m.fppi_ci_flights.hi, 0.5);
  const Json j = to_json(m);
  EXPECT_EQ(j["precision_ci_flights"], Json::array({0.5, 1.0}));
  EXPECT_EQ(j["fppi_ci_flights"], Json::array({0.0, 0.5}));
  // bootstrap_resamples 0: no flight intervals.
  TrackMetricsParams none;
  none.bootstrap_resamples = 0;
  TrackMetricsCounter d(none);
  d.add_flight(a, {{det(100, 100, 1)}, {det(100, 100, 1)}, {det(100, 100, 1)}});
  EXPECT_TRUE(to_json(d.metrics())["precision_ci_flights"].is_null());
}

/// Objects whose horizon is unclear (photographs without one) count in P and R but in neither
/// side of Table III; a side without objects has no precision, not 0 / (0 + FP).
TEST(TrackMetrics, HorizonSideWithoutObjectsHasNoPrecision) {
  data::Flight f = flight("f", {0, 1});
  f.frames[0].objects = {object("Airplane1", 100, 100)};
  f.frames[1].objects = {object("Airplane1", 100, 100)};
  TrackMetricsCounter c({});
  c.add_flight(f, {{det(100, 100, 1)}, {det(400, 400, 2)}});
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.precision, 0.5);  // 1 TP, 1 FP
  EXPECT_EQ(m.recall, 0.5);
  EXPECT_EQ(m.above.truth, 0);
  EXPECT_EQ(m.below.truth, 0);
  EXPECT_TRUE(std::isnan(m.above.precision));
  EXPECT_TRUE(std::isnan(m.below.precision));
  EXPECT_TRUE(std::isnan(m.above.recall));
  const Json j = to_json(m);
  EXPECT_TRUE(j["horizon"]["above"]["precision"].is_null());
  EXPECT_TRUE(j["horizon"]["below"]["recall"].is_null());
}

/// A in 5 frames matched by tracks 7, 7, (none), 8, 8: one switch (7 -> 8, across the unmatched
/// frame, which does not reset the memory): IDSPI = 1 / 5. Control: 7 throughout: 0.
TEST(TrackMetrics, IdSwitchesCountedAgainstTheLastMatchedTrack) {
  data::Flight f = flight("f", range_of(0, 5));
  for (auto& fr : f.frames) fr.objects = {object("Airplane1", 100, 100)};
  TrackMetricsCounter c({});
  c.add_flight(
      f, {{det(100, 100, 7)}, {det(100, 100, 7)}, {}, {det(100, 100, 8)}, {det(100, 100, 8)}});
  EXPECT_EQ(c.metrics().id_switches, 1);
  EXPECT_NEAR(c.metrics().idspi, 0.2, 1e-12);

  TrackMetricsCounter control({});
  control.add_flight(
      f, {{det(100, 100, 7)}, {det(100, 100, 7)}, {}, {det(100, 100, 7)}, {det(100, 100, 7)}});
  EXPECT_EQ(control.metrics().id_switches, 0);
  EXPECT_EQ(control.metrics().idspi, 0.0);
}

/// Three planned objects at 700 m in frames 0..39 and 600 m (< 609.6) from frame 40: the first
/// close frame is 40 (t = 4.0 s). Airplane1 is tracked by track 1 in frames 8..39: t 0.8 s to
/// 3.9 s, 3.1 s: tracked. Airplane2 by track 2 in frames 10..39: 1.0 s to 3.9 s, 2.9 s: not.
/// Airplane3 by track 3 in frames 0..39 except 35: the strict rule bridges no missed frame,
/// so the run is 36..39, 0.3 s: not. EDR = 1 / 3.
TEST(TrackMetrics, PaperEdrNeedsThreeSecondsOfOneTrackBeforeTheRange) {
  data::Flight f = flight("f", range_of(0, 50));
  PerFrame dets(50);
  for (int i = 0; i < 50; ++i) {
    const float r = i < 40 ? 700.f : 600.f;
    f.frames[i].objects = {object("Airplane1", 100, 100, r), object("Airplane2", 300, 100, r),
                           object("Airplane3", 500, 100, r)};
    if (i >= 8) dets[i].push_back(det(100, 100, 1));
    if (i >= 10) dets[i].push_back(det(300, 100, 2));
    if (i != 35) dets[i].push_back(det(500, 100, 3));
  }
  TrackMetricsCounter c({});
  c.add_flight(f, dets);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.encounters, 3);
  EXPECT_EQ(m.observable_encounters, 3);  // each labelled in frames 0..39: 3.9 s
  EXPECT_EQ(m.tracked_encounters, 1);
  EXPECT_NEAR(m.edr, 1.0 / 3, 1e-12);
  EXPECT_NEAR(to_json(m)["edr"].get<double>(), 1.0 / 3, 1e-12);
  EXPECT_EQ(to_json(m)["observable_encounters"], 3);
  // Not AOT encounters: the minimum range, 600 m, is over 330 m.
  EXPECT_EQ(m.aot.encounters, 0);
}

/// Encounters that no chain could track by the rule stay out of the rate. First close frame 40
/// for all but Airplane4. Airplane1: labelled in frames 0..49, tracked throughout: observable,
/// tracked. Airplane2: first labelled in frame 12 (run 12..39, 2.7 s): not observable, although
/// its one track matches it in every frame it has. Airplane3: labelled throughout but with an
/// empty box in frame 20 (run 21..39, 1.8 s): not observable. Airplane4: under 609.6 m from its
/// first frame: an encounter, not observable. Airplane5: labelled throughout, never detected:
/// observable, not tracked. EDR = 1 / 2 over 5 encounters, its interval over 2.
TEST(TrackMetrics, PaperEdrLeavesOutEncountersWithoutThreeSecondsOfTruth) {
  data::Flight f = flight("f", range_of(0, 50));
  PerFrame dets(50);
  for (int i = 0; i < 50; ++i) {
    const float r = i < 40 ? 700.f : 600.f;
    auto& objs = f.frames[i].objects;
    objs.push_back(object("Airplane1", 100, 100, r));
    dets[i].push_back(det(100, 100, 1));
    if (i >= 12) {
      objs.push_back(object("Airplane2", 300, 100, r));
      dets[i].push_back(det(300, 100, 2));
    }
    objs.push_back(object("Airplane3", 500, 100, r));
    if (i == 20) objs.back().box.w = 0;
    dets[i].push_back(det(500, 100, 3));
    objs.push_back(object("Airplane4", 700, 100, 500.f));
    dets[i].push_back(det(700, 100, 4));
    objs.push_back(object("Airplane5", 900, 100, r));
  }
  TrackMetricsCounter c({});
  c.add_flight(f, dets);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.encounters, 5);
  EXPECT_EQ(m.observable_encounters, 2);
  EXPECT_EQ(m.tracked_encounters, 1);
  EXPECT_DOUBLE_EQ(m.edr, 0.5);
  const Interval w = wilson_interval(1, 2);
  EXPECT_DOUBLE_EQ(m.edr_ci.lo, w.lo);
  EXPECT_DOUBLE_EQ(m.edr_ci.hi, w.hi);
}

// ---- AOT encounters -------------------------------------------------------------------------

/// The number of valid AOT encounters of Airplane1 at (100, 100) in frames with these blob.frame
/// indices, at range_of_frame(index).
std::int64_t aot_encounters(const std::vector<int>& indices,
                            const std::function<float(int)>& range_of_frame) {
  data::Flight f = flight("f", indices);
  for (auto& fr : f.frames) fr.objects = {object("Airplane1", 100, 100, range_of_frame(fr.index))};
  TrackMetricsCounter c({});
  c.add_flight(f, PerFrame(f.frames.size()));
  return c.metrics().aot.encounters;
}

TEST(TrackMetrics, AotEncountersSplitDropAndKeep) {
  auto at_320 = [](int) { return 320.f; };
  auto concat = [](std::vector<int> a, const std::vector<int>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  };
  // Blob.frame 0..29, then 33..62: a difference of 4 > 3 splits into two of 30 frames each.
  EXPECT_EQ(aot_encounters(concat(range_of(0, 30), range_of(33, 63)), at_320), 2);
  // 0..29, then 32..61: a difference of 3 does not: one encounter of 60 frames.
  EXPECT_EQ(aot_encounters(concat(range_of(0, 30), range_of(32, 62)), at_320), 1);
  // 29 frames: fewer than 30, dropped; two pieces of 29 split by a gap of 4: both dropped.
  EXPECT_EQ(aot_encounters(range_of(0, 29), at_320), 0);
  EXPECT_EQ(aot_encounters(concat(range_of(0, 29), range_of(32, 61)), at_320), 0);
  // Minimum range 331 m > 330 m: dropped; exactly 330 m: kept.
  EXPECT_EQ(aot_encounters(range_of(0, 40), [](int) { return 331.f; }), 0);
  EXPECT_EQ(aot_encounters(range_of(0, 40), [](int) { return 330.f; }), 1);
  // Frames over 700 m are not encounter frames: 15 at 701 m, 25 at 320 m leave 25 < 30.
  EXPECT_EQ(aot_encounters(range_of(0, 40), [](int i) { return i < 15 ? 701.f : 320.f; }), 0);

  // Two objects, 30 frames each in the same frames: the object change splits.
  data::Flight f = flight("f", range_of(0, 30));
  for (auto& fr : f.frames)
    fr.objects = {object("Airplane1", 100, 100, 320), object("Airplane2", 300, 100, 320)};
  TrackMetricsCounter c({});
  c.add_flight(f, PerFrame(30));
  EXPECT_EQ(c.metrics().aot.encounters, 2);
}

/// One encounter of 60 frames, range 500 - 5 i (300 m at frame 40, 295 m at 41, minimum 205 m).
/// The window share of row i is (frames of the most common track in rows i-29..i) / 30.
TEST(TrackMetrics, AotEdrAtTheFirstWindowReachingHalf) {
  const auto range = linear_range(60, 500, -5);
  // Track 1 in frames 25..39: 15 of rows 10..39, share 0.5 first at row 39 (14 at row 38);
  // range 305 m >= 300 m: detected.
  TrackMetrics m = one_encounter(range, [](int i) { return i >= 25 && i < 40 ? 1 : kMiss; });
  EXPECT_EQ(m.aot.encounters, 1);
  EXPECT_EQ(m.aot.detected_encounters, 1);
  EXPECT_EQ(m.aot.edr_300, 1.0);
  // Track 1 in 25..38 only: at most 14 / 30 in any window: not detected.
  m = one_encounter(range, [](int i) { return i >= 25 && i < 39 ? 1 : kMiss; });
  EXPECT_EQ(m.aot.detected_encounters, 0);
  EXPECT_EQ(m.aot.edr_300, 0.0);
  // Every frame matched, but by tracks 1, 2, 3 in turn: 10 / 30 each, under 0.5: not detected
  // (the frame-level rate is 1).
  m = one_encounter(range, [](int i) { return 1 + i % 3; });
  EXPECT_EQ(m.aot.detected_encounters, 0);
  EXPECT_EQ(m.aot.afdr, 1.0);
  // Track 1 in 27..41: share 0.5 first at row 41, where the range is 295 m < 300 m and the
  // latency 41 >= 30 frames: not detected.
  m = one_encounter(range, [](int i) { return i >= 27 && i < 42 ? 1 : kMiss; });
  EXPECT_EQ(m.aot.detected_encounters, 0);
  // Range 250 m throughout, track 1 in every frame: share 1 at row 29, the first full window;
  // under 300 m, but latency 29 < 30 frames: detected.
  m = one_encounter(std::vector<float>(60, 250.f), [](int) { return 1; });
  EXPECT_EQ(m.aot.detected_encounters, 1);
  // The same from frame 16: 14 / 30 at row 29, 15 / 30 first at row 30, latency 30: not fast.
  m = one_encounter(std::vector<float>(60, 250.f), [](int i) { return i >= 16 ? 1 : kMiss; });
  EXPECT_EQ(m.aot.detected_encounters, 0);
}

/// Two flights, three frames each, no objects. Flight a: FPs of track 5 in frames 0 and 1 and of
/// track 6 in frame 2; flight b: an FP of track 5. Distinct (flight, track): (a, 5), (a, 6),
/// (b, 5): 3 / (2 flights x 2/60 h) = 45 per hour. FPPI = 4 FP / 6 frames.
TEST(TrackMetrics, HfarCountsDistinctFlightTrackPairs) {
  const data::Flight a = flight("a", {0, 1, 2}), b = flight("b", {0, 1, 2});
  TrackMetricsCounter c({});
  c.add_flight(a, {{det(10, 10, 5)}, {det(20, 10, 5)}, {det(30, 10, 6)}});
  c.add_flight(b, {{det(10, 10, 5)}, {}, {}});
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.aot.flights, 2);
  EXPECT_EQ(m.aot.false_tracks, 3);
  EXPECT_NEAR(m.aot.hfar, 45.0, 1e-9);
  EXPECT_NEAR(m.aot.fppi, 4.0 / 6, 1e-12);
}

/// Airplane1: a valid encounter in frames 0..39 at 400 - 2 i m (400 m to 322 m), so AFDR counts
/// planned objects up to 400 m. Airplane3 at 350 m in frames 0..4 counts (in no encounter);
/// Airplane2 at 500 m and Bird1 (no range) do not. Matched: Airplane1 in 0..19, Airplane3 in
/// 0..1, Airplane2 and Bird1 always. AFDR = (20 + 2) / (40 + 5).
TEST(TrackMetrics, AfdrUpToTheLargestEncounterRange) {
  data::Flight f = flight("f", range_of(0, 40));
  PerFrame dets(40);
  for (int i = 0; i < 40; ++i) {
    auto& o = f.frames[i].objects;
    o = {object("Airplane1", 100, 100, 400.f - 2 * i), object("Bird1", 700, 100)};
    dets[i] = {det(700, 100, 4)};
    if (i < 20) dets[i].push_back(det(100, 100, 1));
    if (i < 10)
      o.push_back(object("Airplane2", 300, 100, 500)), dets[i].push_back(det(300, 100, 2));
    if (i < 5) o.push_back(object("Airplane3", 500, 100, 350));
    if (i < 2) dets[i].push_back(det(500, 100, 3));
  }
  TrackMetricsCounter c({});
  c.add_flight(f, dets);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.aot.encounters, 1);
  EXPECT_EQ(m.aot.max_encounter_range_m, 400.0);
  EXPECT_EQ(m.aot.afdr_truth, 45);
  EXPECT_EQ(m.aot.afdr_detected, 22);
  EXPECT_NEAR(m.aot.afdr, 22.0 / 45, 1e-12);
  EXPECT_NEAR(to_json(m)["aot"]["afdr"].get<double>(), 22.0 / 45, 1e-12);
}

// ---- Untracked results ----------------------------------------------------------------------

TEST(TrackMetrics, UntrackedDetectionsAreEachTheirOwnTrack) {
  // Two FPs in one flight: with ids all -1, two tracks: 2 / (1 x 2/60 h) = 60 per hour; with
  // both on track 4, one: 30 per hour.
  const data::Flight empty = flight("f", {0, 1});
  TrackMetricsCounter untracked({}), tracked({});
  untracked.add_flight(empty, {{det(10, 10, -1)}, {det(20, 10, -1)}});
  tracked.add_flight(empty, {{det(10, 10, 4)}, {det(20, 10, 4)}});
  EXPECT_NEAR(untracked.metrics().aot.hfar, 60.0, 1e-9);
  EXPECT_NEAR(tracked.metrics().aot.hfar, 30.0, 1e-9);

  // An encounter of 40 frames at 320 m matched in every frame: by untracked detections the
  // most common track has 1 of 30 frames: not detected; by track 1: 30 / 30: detected.
  const std::vector<float> close(40, 320.f);
  EXPECT_EQ(one_encounter(close, [](int) { return -1; }).aot.detected_encounters, 0);
  EXPECT_EQ(one_encounter(close, [](int) { return 1; }).aot.detected_encounters, 1);
  // IDSPI: every frame after the first re-matches the object with a new track: 39 / 40.
  EXPECT_EQ(one_encounter(close, [](int) { return -1; }).id_switches, 39);

  // Mixed ids: the evaluator keeps -1 as one track id for HFAR: FPs of -1 twice and of
  // track 3 once are 2 false tracks.
  TrackMetricsCounter mixed({});
  mixed.add_flight(flight("f", {0, 1, 2}),
                   {{det(10, 10, -1)}, {det(20, 10, -1)}, {det(30, 10, 3)}});
  EXPECT_EQ(mixed.metrics().aot.false_tracks, 2);
}

// ---- Matching and edge cases ----------------------------------------------------------------

/// A 3x3 truth at (100, 100) and a 3x3 detection 2 px off in x and y: IoU 1 / 17 < 0.2, but
/// both grow to 10x10 about their centres, 2 px apart: eIoU 64 / 136 = 0.47 >= 0.2: a match.
TEST(TrackMetrics, ExtendedIouMatchesSmallBoxes) {
  data::Flight f = flight("f", {0});
  data::Object o = object("Airplane1", 100, 100, 500);
  o.box = {100, 100, 3, 3};
  f.frames[0].objects = {o};
  Detection d = det(102, 102, 1);
  d.box.w = d.box.h = 3;
  EXPECT_LT(iou(o.box, d.box), 0.2);
  TrackMetricsCounter c({});
  c.add_flight(f, {{d}});
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.true_positives, 1);
  EXPECT_EQ(m.false_positives, 0);
  EXPECT_EQ(m.recall, 1.0);
}

TEST(TrackMetrics, EmptyIsAllNullAndMisalignedInputIsAnError) {
  TrackMetricsCounter c({});
  const Json j = to_json(c.metrics());
  EXPECT_EQ(j["frames"], 0);
  for (const char* k : {"precision", "recall", "edr", "fppi", "idspi"}) EXPECT_TRUE(j[k].is_null());
  for (const char* k : {"edr_300", "hfar", "fppi", "afdr"}) EXPECT_TRUE(j["aot"][k].is_null());
  EXPECT_THROW(c.add_flight(flight("f", {0, 1}), PerFrame(1)), Error);
  TrackMetricsParams bad;
  bad.match.fp_iou = 0.5;
  EXPECT_THROW(TrackMetricsCounter{bad}, Error);
  TrackMetricsParams bins;
  bins.range_bins_m = {0, 500, 500};
  EXPECT_THROW(TrackMetricsCounter{bins}, Error);
  EXPECT_TRUE(j["are_deg_s"].is_null());
  EXPECT_EQ(j["are_truth"], "");
  EXPECT_TRUE(j["by_range"][0]["p_track"].is_null());
}

/// Size bands: each detection is kept at the threshold of its box's longer side's band.
TEST(TrackMetrics, SizeThresholdsKeepEachBandAtItsOwnScore) {
  TrackMetricsParams p;
  p.score_threshold = 0.9;  // replaced band by band
  p.size_edges_px = {16, 32};
  p.size_thresholds = {0.6, 0.45, 0.3};
  Box box{0, 0, 10, 10};
  EXPECT_EQ(p.threshold_for(box), 0.6);  // side 10 < 16
  box.h = 16;
  EXPECT_EQ(p.threshold_for(box), 0.45);  // 16 <= side < 32: an edge opens its band
  box.w = 40;
  EXPECT_EQ(p.threshold_for(box), 0.3);  // side 40 >= 32
  EXPECT_EQ(describe_thresholds(p), "0.6 < 16 px, 0.45 16-32 px, 0.3 >= 32 px");
  TrackMetricsParams one;
  one.score_threshold = 0.55;
  EXPECT_EQ(one.threshold_for(box), 0.55);
  EXPECT_EQ(describe_thresholds(one), "0.55");

  // Frame 0: a 10 x 10 false positive at 0.5 (band 0: dropped) and a 40 x 40 aircraft found at
  // 0.35 (band 2: kept). Frame 1: a 10 x 10 aircraft at 0.5 (band 0: dropped, a miss) and a
  // 20 x 20 false positive at 0.5 (band 1: kept). TP 1, FP 1 of truth 2.
  data::Flight f = flight("f", {0, 1});
  f.frames[0].objects = {object("Airplane1", 100, 100)};
  f.frames[0].objects[0].box = {100, 100, 40, 40};
  f.frames[1].objects = {object("Airplane1", 100, 100)};
  Detection big = det(100, 100, 1, 0.35f), mid = det(400, 400, 2, 0.5f);
  big.box.w = big.box.h = 40;
  mid.box.w = mid.box.h = 20;
  const PerFrame dets = {{det(300, 300, 3, 0.5f), big}, {det(100, 100, 1, 0.5f), mid}};
  TrackMetricsCounter c(p);
  c.add_flight(f, dets);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.true_positives, 1);
  EXPECT_EQ(m.false_positives, 1);
  EXPECT_EQ(m.truth, 2);
  const Json j = to_json(m);
  EXPECT_EQ(j["size_thresholds"], Json({0.6, 0.45, 0.3}));
  EXPECT_EQ(j["size_edges_px"], Json({16, 32}));
  EXPECT_FALSE(to_json(TrackMetricsCounter({}).metrics()).contains("size_thresholds"));

  // One threshold per band, and edges that ascend: else a config error naming the field.
  for (const auto& [edges, thresholds, field] :
       std::vector<std::tuple<std::vector<double>, std::vector<double>, std::string>>{
           {{16, 32}, {0.5, 0.4}, "metrics.size_thresholds"},
           {{32, 16}, {0.5, 0.4, 0.3}, "metrics.size_edges_px"},
           {{0}, {0.5, 0.4}, "metrics.size_edges_px"}}) {
    TrackMetricsParams bad;
    bad.size_edges_px = edges;
    bad.size_thresholds = thresholds;
    try {
      TrackMetricsCounter{bad};
      FAIL() << field;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kConfig);
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  }
}

TEST(TrackMetrics, PTrackAndRangeErrorByRange) {
  // Bins [0, 200) [200, 1000). Airplane1 at 150 m in frames 0-3: tracked (id 1) with range
  // 165 m (10 %) and 120 m (20 %) in frames 0-1, detected but untracked (id -1, no range) in
  // frame 2, missed in frame 3: P(track) 2/4, range error median and mean 0.15. At 500 m in
  // frame 4: tracked with 550 m: P(track) 1, error 0.1. Airplane2 (no range) never counts.
  TrackMetricsParams p;
  p.range_bins_m = {0, 200, 1000};
  data::Flight f = flight("f", range_of(0, 5));
  for (int i = 0; i < 4; ++i) f.frames[i].objects = {object("Airplane1", 100, 100, 150)};
  f.frames[4].objects = {object("Airplane1", 100, 100, 500), object("Airplane2", 300, 300)};
  auto ranged = [](Detection d, float r) {
    d.range_m = r;
    return d;
  };
  TrackMetricsCounter c(p);
  c.add_flight(f, {{ranged(det(100, 100, 1), 165)},
                   {ranged(det(100, 100, 1), 120)},
                   {det(100, 100, -1)},
                   {},
                   {ranged(det(100, 100, 1), 550), det(300, 300, 2)}});
  const TrackMetrics m = c.metrics();
  ASSERT_EQ(m.by_range.size(), 2u);
  EXPECT_EQ(m.by_range[0].truth, 4);
  EXPECT_EQ(m.by_range[0].tracked, 2);
  EXPECT_DOUBLE_EQ(m.by_range[0].p_track, 0.5);
  EXPECT_EQ(m.by_range[0].range_samples, 2);
  EXPECT_NEAR(m.by_range[0].median_range_error, 0.15, 1e-6);
  EXPECT_NEAR(m.by_range[0].mean_range_error, 0.15, 1e-6);
  EXPECT_EQ(m.by_range[0].objects, 1);                      // Airplane1's four frames
  EXPECT_NEAR(m.by_range[0].p_track_ci.lo, 0.15004, 1e-5);  // Wilson of 2 / 4
  EXPECT_NEAR(m.by_range[0].p_track_ci.hi, 0.84996, 1e-5);
  EXPECT_EQ(m.by_range[1].truth, 1);
  EXPECT_EQ(m.by_range[1].objects, 1);  // Airplane2 has no range: not a planned object here
  EXPECT_NEAR(m.by_range[1].p_track_ci.lo, 0.20655, 1e-5);  // 1 / 1
  EXPECT_EQ(m.by_range[1].p_track_ci.hi, 1.0);
  EXPECT_DOUBLE_EQ(m.by_range[1].p_track, 1.0);
  EXPECT_NEAR(m.by_range[1].median_range_error, 0.1, 1e-6);
  const Json j = to_json(m);
  EXPECT_EQ(j["by_range"][1]["lo"], 200.0);
  EXPECT_EQ(j["by_range"][1]["hi"], 1000.0);
  EXPECT_EQ(j["by_range"][0]["tracked"], 2);
}

TEST(TrackMetrics, AngularRateErrorFromBoxMotion) {
  // Airplane1 moves 2 px per 100 ms in x: 20 px/s x 0.0156625 deg/px = 0.31325 deg/s. The
  // tracker says 0.41325 in frames 1-2 (error 0.1 each); frame 0 has no previous box, so no
  // sample; frame 3's detection has no rate (a track's first frame).
  data::Flight f = flight("f", range_of(0, 4));
  for (int i = 0; i < 4; ++i) f.frames[i].objects = {object("Airplane1", 100 + 2 * i, 100, 900)};
  std::vector<std::vector<Detection>> per(4);
  for (int i = 0; i < 4; ++i) {
    Detection d = det(100 + 2 * i, 100, 1);
    if (i < 3) d.angular_rate_deg_s = 0.41325f;
    per[std::size_t(i)] = {d};
  }
  TrackMetricsCounter c({});
  c.add_flight(f, per);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.are_samples, 2);
  EXPECT_NEAR(m.are_deg_s, 0.1, 1e-6);
  EXPECT_EQ(m.are_truth, "boxes");
}

TEST(TrackMetrics, AngularRateErrorFromTheSidecar) {
  // The sidecar's image rate (1.0 deg/s in frame 0, 2.0 in frame 1) against 1.5 and 1.5:
  // ARE (0.5 + 0.5) / 2. Frames are matched by blob.frame (7, 8), not by position.
  data::Flight f = flight("f", {7, 8});
  data::FlightTruth truth;
  for (int i = 0; i < 2; ++i) {
    f.frames[i].objects = {object("Airplane1", 100, 100, 900)};
    data::FrameTruth ft;
    ft.frame = 7 + i;
    data::ObjectTruth ot;
    ot.id = "Airplane1";
    ot.image_rate_deg_s = 1.0 + i;
    ft.objects = {ot};
    truth.frames.push_back(ft);
  }
  Detection d = det(100, 100, 1);
  d.angular_rate_deg_s = 1.5f;
  TrackMetricsCounter c({});
  c.add_flight(f, {{d}, {d}}, &truth);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.are_samples, 2);
  EXPECT_NEAR(m.are_deg_s, 0.5, 1e-6);
  EXPECT_EQ(m.are_truth, "sidecar");
  EXPECT_NEAR(to_json(m)["are_deg_s"].get<double>(), 0.5, 1e-6);
}

TEST(TrackMetrics, FalsePositivesAreCountedByTheSourceTheSidecarNamesThere) {
  // Frame 0: an FP centred (55, 55) inside a vehicle (45, 45, 15, 15) and, grown by 2 px,
  // a hot pixel (53, 53, 1, 1): the smaller source, the hot pixel, takes it; one on an
  // unlabelled bird; one on nothing ("other"). Frame 1: an FP centred (53, 55) on the vehicle.
  data::Flight f = flight("f", {0, 1});
  data::FlightTruth truth;
  for (int i = 0; i < 2; ++i) {
    data::FrameTruth ft;
    ft.frame = i;
    ft.distractors = {{"vehicle", {45, 45, 15, 15}}};
    if (i == 0) {
      ft.distractors.push_back({"hot_pixel", {53, 53, 1, 1}});
      data::ObjectTruth bird;
      bird.id = "Bird1";
      bird.cls = data::ObjectClass::kBird;
      bird.labelled = false;
      bird.box = {200, 200, 10, 10};
      ft.objects = {bird};
    }
    truth.frames.push_back(ft);
  }
  TrackMetricsCounter c({});
  c.add_flight(f, {{det(50, 50, 1), det(200, 200, 2), det(400, 400, 3)}, {det(48, 50, 1)}}, &truth);
  const TrackMetrics m = c.metrics();
  EXPECT_EQ(m.false_positives, 4);
  EXPECT_EQ(m.false_positives_by_source,
            (std::map<std::string, std::int64_t>{
                {"hot_pixel", 1}, {"unlabelled bird", 1}, {"other", 1}, {"vehicle", 1}}));
  EXPECT_EQ(to_json(m)["false_positives_by_source"]["vehicle"], 1);
  // Without a sidecar nothing is attributed.
  TrackMetricsCounter none({});
  none.add_flight(f, {{det(50, 50, 1)}, {}});
  EXPECT_TRUE(none.metrics().false_positives_by_source.empty());
}

}  // namespace
}  // namespace airtrack::eval
