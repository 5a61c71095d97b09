#include "core/types.hpp"

#include <cmath>
#include <thread>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "core/progress.hpp"

namespace airtrack {
namespace {

TEST(Box, IouOfKnownBoxes) {
  // [0,0,10,10] and [5,0,10,10]: intersection 50, union 150.
  EXPECT_NEAR(iou({0, 0, 10, 10}, {5, 0, 10, 10}), 1.0 / 3.0, 1e-12);
  EXPECT_DOUBLE_EQ(iou({0, 0, 4, 4}, {0, 0, 4, 4}), 1.0);
  EXPECT_DOUBLE_EQ(iou({0, 0, 4, 4}, {4, 0, 4, 4}), 0.0);  // touching edges
  EXPECT_DOUBLE_EQ(iou({0, 0, 0, 0}, {0, 0, 0, 0}), 0.0);
}

TEST(Box, JsonIsLeftTopWidthHeight) {
  const Box b = box_from_json(Json::parse("[10, 20, 3, 4]"), "gt.json: bb");
  EXPECT_EQ(b, (Box{10, 20, 3, 4}));
  EXPECT_DOUBLE_EQ(b.cx(), 11.5);
  EXPECT_EQ(to_json(b).dump(), "[10.0,20.0,3.0,4.0]");
  try {
    box_from_json(Json::parse("[1, 2, 3]"), "gt.json: samples/f/entities/17/bb");
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(),
                 "gt.json: samples/f/entities/17/bb: expected 4 numbers [x_left, y_top, w, h], "
                 "got [1,2,3]");
  }
  EXPECT_THROW(box_from_json(Json::parse("[1, 2, -3, 4]"), "bb"), Error);
}

TEST(Detection, ResultsFileUsesBoxCentre) {
  Detection d;
  d.box = {10, 20, 4, 6};
  d.score = 0.5f;
  d.track_id = 7;
  const Json j = to_json(d);
  EXPECT_DOUBLE_EQ(j["x"].get<double>(), 12.0);
  EXPECT_DOUBLE_EQ(j["y"].get<double>(), 23.0);
  EXPECT_EQ(j["n"], "airborne");
  const Detection back = detection_from_json(j, "results.json: 0");
  EXPECT_EQ(back.box, d.box);
  EXPECT_EQ(back.track_id, 7);
  EXPECT_THROW(detection_from_json(Json{{"x", 1}}, "r"), Error);
  // Range and angular rate only when known, and read back.
  EXPECT_FALSE(j.contains("range_m"));
  EXPECT_FALSE(j.contains("angular_rate_deg_s"));
  EXPECT_TRUE(std::isnan(back.range_m));
  d.range_m = 850.f;
  d.angular_rate_deg_s = 0.25f;
  const Detection known = detection_from_json(to_json(d), "r");
  EXPECT_FLOAT_EQ(known.range_m, 850.f);
  EXPECT_FLOAT_EQ(known.angular_rate_deg_s, 0.25f);
  EXPECT_THROW(detection_from_json(
                   Json{{"x", 1}, {"y", 1}, {"w", 1}, {"h", 1}, {"s", 1}, {"range_m", "far"}}, "r"),
               Error);
}

TEST(Progress, FormatsDurations) {
  EXPECT_EQ(Progress::format_duration(0), "00:00");
  EXPECT_EQ(Progress::format_duration(125), "02:05");
  EXPECT_EQ(Progress::format_duration(3723), "1:02:03");
  EXPECT_EQ(Progress::format_duration(-1), "--:--");
}

TEST(Progress, CountsFromSeveralThreads) {
  Progress p("test", 4000, "items");
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&] {
      for (int i = 0; i < 1000; ++i) p.advance();
    });
  for (auto& t : threads) t.join();
  p.finish();
  EXPECT_EQ(p.done(), 4000);
}

}  // namespace
}  // namespace airtrack
