// The sidecar reader: what write_sidecar writes reads back, and a value the fields cannot hold is
// an input Error naming the file and the JSON path (fuzz/sidecar.cpp fuzzes the same reader).
#include "data/sidecar.hpp"

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

FlightTruth one_frame() {
  FlightTruth t;
  t.flight_id = "f1";
  t.width = 320, t.height = 256;
  t.fx = t.fy = 480, t.cx = 159.5, t.cy = 127.5;
  t.hfov_deg = 37, t.deg_per_px = 0.12;
  t.visibility = "good", t.visibility_m = 20000;
  t.frames.emplace_back();
  t.frames[0].frame = 3;
  return t;
}

std::string error_of(const Json& j) {
  try {
    flight_truth_from_json(j, "s.json");
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_code(), 1);
    return e.what();
  }
  return "";
}

TEST(Sidecar, RoundTrips) {
  const Json j = to_json(one_frame());
  const FlightTruth back = flight_truth_from_json(j, "s.json");
  EXPECT_EQ(back.width, 320);
  EXPECT_EQ(back.height, 256);
  ASSERT_EQ(back.frames.size(), 1u);
  EXPECT_EQ(back.frames[0].frame, 3);
  EXPECT_EQ(to_json(back), j);
}

TEST(Sidecar, DistractorsAndTheBackgroundRoundTripAndAreOptional) {
  FlightTruth t = one_frame();
  t.background = "photo:sky.png";
  t.frames[0].distractors = {{"vehicle", {10, 20, 4, 3}}, {"hot_pixel", {5, 6, 1, 1}}};
  const Json j = to_json(t);
  EXPECT_EQ(j["background"], "photo:sky.png");
  EXPECT_EQ(j["frames"][0]["distractors"][0]["class"], "vehicle");
  const FlightTruth back = flight_truth_from_json(j, "s.json");
  EXPECT_EQ(back.background, "photo:sky.png");
  ASSERT_EQ(back.frames[0].distractors.size(), 2u);
  EXPECT_EQ(back.frames[0].distractors[1].cls, "hot_pixel");
  EXPECT_EQ(back.frames[0].distractors[0].box.w, 4);
  EXPECT_EQ(to_json(back), j);
  // A sidecar written before either existed reads as procedural, without distractors.
  Json old = j;
  old.erase("background");
  old["frames"][0].erase("distractors");
  const FlightTruth o = flight_truth_from_json(old, "s.json");
  EXPECT_EQ(o.background, "procedural");
  EXPECT_TRUE(o.frames[0].distractors.empty());
  Json bad = j;
  bad["frames"][0]["distractors"][0]["box"] = "x";
  EXPECT_NE(error_of(bad).find("frames/0/distractors/0/box"), std::string::npos) << error_of(bad);
}

// Found by fuzz/sidecar.cpp: a width of 1.9e13 was cast to int (undefined behaviour).
TEST(Sidecar, AnIntegerFieldOutOfRangeOrFractionalIsAnErrorNamingIt) {
  Json j = to_json(one_frame());
  j["camera"]["height"] = 18959403886294.0;
  EXPECT_EQ(error_of(j),
            "s.json: camera/height: expected an integer in [1, 1048576], got 18959403886294.0");
  j = to_json(one_frame());
  j["frames"][0]["frame"] = 2.5;
  EXPECT_EQ(error_of(j), "s.json: frames/0/frame: expected an integer in [0, 1073741824], got 2.5");
  j = to_json(one_frame());
  j["version"] = -7;
  EXPECT_EQ(error_of(j), "s.json: version: expected an integer in [0, 1073741824], got -7");
}

}  // namespace
}  // namespace airtrack::data
