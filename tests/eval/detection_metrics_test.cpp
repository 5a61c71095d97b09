// Frame-level P, R, FPPI and recall by range over three hand-checked
// frames, threshold sweeps, and the JSON / text forms.
#include "eval/detection_metrics.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

Detection det(double x, double y, float score) {
  Detection d;
  d.box = {x, y, 10, 10};
  d.score = score;
  return d;
}

data::Object object(double x, double y, float range_m = NAN) {
  data::Object o;
  o.id = "Airplane1";
  o.box = {x, y, 10, 10};
  o.range_m = range_m;
  return o;
}

/// Frame 1: objects A (range 250 m) and B (700 m); a TP on A (0.9), an FP (0.8), and a hit on B
/// scoring 0.4. Frame 2: object C without a range; a TP (0.7) and a duplicate on C (0.6,
/// IoU 80 / 120: neither). Frame 3: only a zero-area object, which is no object.
void add_three_frames(DetectionCounter& c) {
  c.add_frame({det(100, 100, 0.9f), det(600, 600, 0.8f), det(300, 300, 0.4f)},
              {object(100, 100, 250), object(300, 300, 700)});
  c.add_frame({det(50, 50, 0.7f), det(52, 50, 0.6f)}, {object(50, 50)});
  data::Object empty = object(0, 0);
  empty.box.w = 0;
  c.add_frame({}, {empty});
}

TEST(DetectionCounter, ThreeFramesByHand) {
  DetectionCounter c({});
  add_three_frames(c);
  const DetectionMetrics m = c.metrics();
  // Threshold 0.5 keeps 0.9 (TP), 0.8 (FP), 0.7 (TP), 0.6 (neither); 0.4 is ignored.
  EXPECT_EQ(m.frames, 3);
  EXPECT_EQ(m.truth, 3);  // A, B, C
  EXPECT_EQ(m.detections, 4);
  EXPECT_EQ(m.true_positives, 2);
  EXPECT_EQ(m.false_positives, 1);
  EXPECT_EQ(m.matched_truth, 2);
  EXPECT_NEAR(m.precision, 2.0 / 3, 1e-12);  // 2 / (2 + 1)
  EXPECT_NEAR(m.recall, 2.0 / 3, 1e-12);     // A and C of A, B, C
  EXPECT_NEAR(m.fppi, 1.0 / 3, 1e-12);       // 1 FP in 3 frames
  ASSERT_EQ(m.recall_by_range.size(), 5u);
  // [0, 300): A, matched. [300, 600): nothing. [600, 1000): B, missed. C has no range.
  EXPECT_EQ(m.recall_by_range[0].lo, 0);
  EXPECT_EQ(m.recall_by_range[0].hi, 300);
  EXPECT_EQ(m.recall_by_range[0].truth, 1);
  EXPECT_EQ(m.recall_by_range[0].matched, 1);
  EXPECT_EQ(m.recall_by_range[0].recall, 1.0);
  EXPECT_EQ(m.recall_by_range[1].truth, 0);
  EXPECT_TRUE(std::isnan(m.recall_by_range[1].recall));
  EXPECT_EQ(m.recall_by_range[2].truth, 1);
  EXPECT_EQ(m.recall_by_range[2].matched, 0);
  EXPECT_EQ(m.recall_by_range[2].recall, 0.0);
}

TEST(DetectionCounter, SweepsHigherThresholdsWithoutRematching) {
  DetectionCounter c({});
  add_three_frames(c);
  // >= 0.85: only 0.9 (TP on A): P 1, R 1/3, FPPI 0.
  DetectionMetrics m = c.metrics(0.85);
  EXPECT_EQ(m.score_threshold, 0.85);
  EXPECT_EQ(m.true_positives, 1);
  EXPECT_EQ(m.false_positives, 0);
  EXPECT_EQ(m.precision, 1.0);
  EXPECT_NEAR(m.recall, 1.0 / 3, 1e-12);
  EXPECT_EQ(m.fppi, 0.0);
  EXPECT_EQ(m.recall_by_range[0].matched, 1);
  // >= 0.75: 0.9 TP and 0.8 FP: P 1/2.
  m = c.metrics(0.75);
  EXPECT_EQ(m.precision, 0.5);
  EXPECT_NEAR(m.fppi, 1.0 / 3, 1e-12);
  // Below the counter's own threshold the detections were never kept.
  EXPECT_THROW(c.metrics(0.3), Error);
}

TEST(DetectionCounter, LowThresholdCounterAgreesWhenSweptUp) {
  DetectionMetricsParams p;
  p.score_threshold = 0.3;
  DetectionCounter low(p);
  add_three_frames(low);
  // At 0.3 the 0.4 hit on B counts too: TP 3 (A, B, C), FP 1: P 3/4, R 1, B's bin recall 1.
  const DetectionMetrics all = low.metrics();
  EXPECT_EQ(all.true_positives, 3);
  EXPECT_EQ(all.precision, 0.75);
  EXPECT_EQ(all.recall, 1.0);
  EXPECT_EQ(all.recall_by_range[2].recall, 1.0);
  // Swept up to 0.5 it reports what a 0.5 counter reports.
  DetectionCounter at_half({});
  add_three_frames(at_half);
  EXPECT_EQ(to_json(low.metrics(0.5)).dump(), to_json(at_half.metrics()).dump());
}

TEST(DetectionCounter, UndefinedRatiosAreNullInJson) {
  DetectionCounter c({});
  Json j = to_json(c.metrics());
  EXPECT_TRUE(j["precision"].is_null());
  EXPECT_TRUE(j["recall"].is_null());
  EXPECT_TRUE(j["fppi"].is_null());
  // One frame with an object and no detection: P undefined, R 0, FPPI 0.
  c.add_frame({}, {object(0, 0, 100)});
  j = to_json(c.metrics());
  EXPECT_TRUE(j["precision"].is_null());
  EXPECT_EQ(j["recall"], 0.0);
  EXPECT_EQ(j["fppi"], 0.0);
  EXPECT_EQ(j["recall_by_range"][0]["recall"], 0.0);
  EXPECT_TRUE(j["recall_by_range"][1]["recall"].is_null());
  EXPECT_EQ(j["recall_by_range"][4]["hi"], 1e9);
  EXPECT_EQ(j.dump().find("NaN"), std::string::npos);
}

TEST(DetectionCounter, TextTable) {
  DetectionCounter c({});
  add_three_frames(c);
  const std::string t = format_metrics(c.metrics());
  EXPECT_NE(t.find("detections scoring >= 0.5 over 3 frames"), std::string::npos) << t;
  EXPECT_NE(t.find("precision    0.6667   TP 2, FP 1 of 4 detections"), std::string::npos) << t;
  EXPECT_NE(t.find("recall       0.6667   2 of 3 objects"), std::string::npos) << t;
  EXPECT_NE(t.find("FPPI         0.3333   1 FP / 3"), std::string::npos) << t;
  // Bin [300, 600) has no objects: recall shown as "-".
  EXPECT_NE(t.find("[300, 600)                  0        0        -"), std::string::npos) << t;
}

/// Flight 7: a hit in each of its two frames (TP 2 of 2); flight 3, added between them: one
/// frame with a hit on A, a miss of B and an FP (TP 1 of 2, FP 1). A draw of two flights is 77,
/// 73 or 33 with chances 1/4, 1/2, 1/4: P 4/4, 3/4, 2/4, R the same, FPPI 0/4, 1/3, 2/2, so
/// the 95 % flight intervals are [0.5, 1], [0.5, 1] and [0, 1].
TEST(DetectionCounter, FlightBootstrapIntervalsByHand) {
  DetectionCounter c({});
  c.add_frame({det(100, 100, 0.9f)}, {object(100, 100)}, 7);
  c.add_frame({det(100, 100, 0.9f), det(600, 600, 0.8f)}, {object(100, 100), object(300, 300)}, 3);
  c.add_frame({det(100, 100, 0.9f)}, {object(100, 100)}, 7);
  const DetectionMetrics m = c.metrics();
  EXPECT_EQ(m.flights, 2);
  EXPECT_EQ(m.precision, 0.75);
  EXPECT_EQ(m.precision_ci_flights.lo, 0.5);
  EXPECT_EQ(m.precision_ci_flights.hi, 1.0);
  EXPECT_EQ(m.recall_ci_flights.lo, 0.5);
  EXPECT_EQ(m.recall_ci_flights.hi, 1.0);
  EXPECT_EQ(m.fppi_ci_flights.lo, 0.0);
  EXPECT_EQ(m.fppi_ci_flights.hi, 1.0);
  EXPECT_EQ(to_json(m)["precision_ci_flights"], Json::array({0.5, 1.0}));
  const std::string t = format_metrics(m);
  EXPECT_NE(t.find("95 % over 2 flights: P 0.5000-1.0000, R 0.5000-1.0000, FPPI 0.0000-1.0000"),
            std::string::npos)
      << t;
  // At 0.85 the FP is gone: P 1 in every draw.
  const DetectionMetrics high = c.metrics(0.85);
  EXPECT_EQ(high.precision_ci_flights.lo, 1.0);
  EXPECT_EQ(high.fppi_ci_flights.hi, 0.0);
  // Frames without a flight: no flight interval, no line.
  DetectionCounter none({});
  add_three_frames(none);
  EXPECT_EQ(none.metrics().flights, 0);
  EXPECT_TRUE(to_json(none.metrics())["precision_ci_flights"].is_null());
  EXPECT_EQ(format_metrics(none.metrics()).find("flights"), std::string::npos);
}

TEST(DetectionCounter, RecallBySizeBinsTheLongerSideRangeOrNot) {
  // Bins [0, 12), [12, 40), [40, inf) px. A 10 x 10 object (250 m) and a 50 x 8 one (no range)
  // found by boxes equal to theirs; a 20 x 30 one (600 m) missed.
  DetectionMetricsParams p;
  p.size_bins_px = {0, 12, 40, 1e9};
  DetectionCounter c(p);
  data::Object wide = object(400, 400), tall = object(200, 200, 600);
  wide.box.w = 50, wide.box.h = 8;
  tall.box.w = 20, tall.box.h = 30;
  Detection on_wide = det(400, 400, 0.9f);
  on_wide.box = wide.box;
  c.add_frame({det(100, 100, 0.9f), on_wide}, {object(100, 100, 250), wide, tall});
  const DetectionMetrics m = c.metrics();
  ASSERT_EQ(m.recall_by_size.size(), 3u);
  EXPECT_EQ(m.recall_by_size[0].lo, 0);
  EXPECT_EQ(m.recall_by_size[0].hi, 12);
  EXPECT_EQ(m.recall_by_size[0].truth, 1);
  EXPECT_EQ(m.recall_by_size[0].recall, 1.0);
  EXPECT_EQ(m.recall_by_size[1].truth, 1);  // 30 px: its longer side
  EXPECT_EQ(m.recall_by_size[1].recall, 0.0);
  EXPECT_EQ(m.recall_by_size[2].truth, 1);  // 50 px, no range: binned by size all the same
  EXPECT_EQ(m.recall_by_size[2].matched, 1);
  const Json j = to_json(m);
  EXPECT_EQ(j["recall_by_size"][1]["hi"], 40);
  EXPECT_EQ(j["recall_by_size"][2]["recall"], 1.0);
  EXPECT_NE(format_metrics(m).find("[12, 40)                    1        0   0.0000"),
            std::string::npos)
      << format_metrics(m);
  // The default bins: 16, 32, 64, 128 px.
  EXPECT_EQ(DetectionCounter({}).metrics().recall_by_size.size(), 5u);
  p.size_bins_px = {5};
  EXPECT_THROW(DetectionCounter{p}, Error);
}

TEST(DetectionMetricsParams, InvalidConfigsAreConfigErrors) {
  DetectionMetricsParams p;
  p.range_bins_m = {0};
  EXPECT_THROW(DetectionCounter{p}, Error);
  p.range_bins_m = {0, 300, 200};
  EXPECT_THROW(DetectionCounter{p}, Error);
  p.range_bins_m = {};
  EXPECT_TRUE(DetectionCounter(p).metrics().recall_by_range.empty());
  p.match.fp_iou = 0.5;
  EXPECT_THROW(DetectionCounter{p}, Error);
  // Strict reading: a misspelled key names its path.
  DetectionMetricsParams q;
  try {
    config::Reader::read_struct(Json::parse(R"({"match": {"min_aera": 50}})"), "eval.json", "", q);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("match.min_aera"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace airtrack::eval
