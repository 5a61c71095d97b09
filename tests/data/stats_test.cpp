// Dataset statistics, their JSON, and the preview contact sheet.
#include "data/stats.hpp"

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

namespace fs = std::filesystem;

Object object(const std::string& id, Box box, float range, Horizon h) {
  Object o;
  o.id = id;
  o.cls = class_from_id(id);
  o.box = box;
  o.range_m = range;
  o.horizon = h;
  return o;
}

// Two flights, four frames, one without objects; five objects.
Dataset small_dataset(const fs::path& images) {
  const float none = std::numeric_limits<float>::quiet_NaN();
  Dataset d;
  Flight a;
  a.id = "a";
  a.image_dir = images / "a";
  a.width = 64;
  a.height = 48;
  Frame f0;
  f0.index = 0;
  f0.img_name = "0.png";
  f0.objects = {object("Airplane1", {10, 10, 2, 2}, 600, Horizon::kAbove),  // area 4
                object("BIrd1", {30, 20, 10, 10}, none, Horizon::kBelow)};  // area 100
  Frame f1;
  f1.index = 1;
  f1.img_name = "1.png";  // no objects
  a.frames = {f0, f1};
  Flight b;
  b.id = "b";
  b.image_dir = images / "b";
  b.width = 64;
  b.height = 48;
  Frame g0;
  g0.index = 0;
  g0.img_name = "0.png";
  g0.objects = {object("Bird2", {1, 1, 1, 3}, none, Horizon::kUnclear),         // area 3
                object("Airplane2", {40, 30, 20, 10}, 2500, Horizon::kAbove)};  // area 200
  Frame g1;
  g1.index = 1;
  g1.img_name = "1.png";
  g1.objects = {object("Helicopter1", {5, 5, 4, 4}, 1200.5f, Horizon::kAbove)};  // area 16
  b.frames = {g0, g1};
  d.flights = {a, b};
  return d;
}

TEST(Stats, CountsByClassHorizonAndRange) {
  const DatasetStats s = compute_stats(small_dataset("/nonexistent"));
  EXPECT_EQ(s.flights, 2);
  EXPECT_EQ(s.frames, 4);
  EXPECT_EQ(s.frames_without_objects, 1);
  EXPECT_EQ(s.objects, 5);
  EXPECT_EQ(s.objects_by_class[int(ObjectClass::kAirplane)], 2);
  EXPECT_EQ(s.objects_by_class[int(ObjectClass::kBird)], 2);  // BIrd1 and Bird2
  EXPECT_EQ(s.objects_by_class[int(ObjectClass::kHelicopter)], 1);
  EXPECT_EQ(s.objects_with_range, 3);
  EXPECT_EQ(s.above_horizon, 3);
  EXPECT_EQ(s.below_horizon, 1);
  EXPECT_EQ(s.unclear_horizon, 1);
  // Range bins [0,250) [250,500) [500,750) [750,1000) [1000,1500) [1500,2000) [2000,3000) ...
  EXPECT_EQ(s.range_m.counts, (std::vector<std::int64_t>{0, 0, 1, 0, 1, 0, 1, 0, 0}));
  // Area bins [0,4) [4,16) [16,64) [64,256) ...: 3 | 4 | 16 | 100, 200.
  EXPECT_EQ(s.box_area_px.counts, (std::vector<std::int64_t>{1, 1, 1, 2, 0, 0, 0, 0}));
}

TEST(Stats, JsonHasTheDocumentedKeys) {
  const Json j = stats_to_json(compute_stats(small_dataset("/nonexistent")));
  EXPECT_EQ(j["flights"], 2);
  EXPECT_EQ(j["frames"], 4);
  EXPECT_EQ(j["frames_without_objects"], 1);
  EXPECT_EQ(j["objects"], 5);
  EXPECT_EQ(j["objects_by_class"]["Bird"], 2);
  EXPECT_EQ(j["objects_by_class"]["Drone"], 0);
  EXPECT_EQ(j["objects_with_range"], 3);
  EXPECT_EQ(j["above_horizon"], 3);
  EXPECT_EQ(j["below_horizon"], 1);
  EXPECT_EQ(j["unclear_horizon"], 1);
  const Json& bins = j["range_histogram"]["bins"];
  EXPECT_EQ(bins[2]["from"], 500.0);
  EXPECT_EQ(bins[2]["to"], 750.0);
  EXPECT_EQ(bins[2]["count"], 1);
  EXPECT_TRUE(bins.back()["to"].is_null());
  EXPECT_EQ(j["box_area_histogram"]["unit"], "px^2");

  const std::string table = format_stats(compute_stats(small_dataset("/nonexistent")));
  EXPECT_NE(table.find("frames without objects"), std::string::npos) << table;
  EXPECT_NE(table.find("Bird"), std::string::npos);
}

TEST(Stats, HistogramEdges) {
  Histogram h("m", {0, 10, 20});
  for (double v : {-1.0, 0.0, 9.99, 10.0, 19.0, 20.0, 1e9}) h.add(v);
  h.add(std::nan(""));  // ignored
  EXPECT_EQ(h.counts, (std::vector<std::int64_t>{3, 2, 2}));
  EXPECT_EQ(h.total(), 7);
}

TEST(Stats, PreviewDrawsFramesAndSkipsMissingImages) {
  const fs::path dir =
      fs::temp_directory_path() / ("airtrack_stats_test_" + std::to_string(::getpid()));
  fs::create_directories(dir / "a");
  cv::imwrite((dir / "a" / "0.png").string(), cv::Mat(48, 64, CV_8UC1, cv::Scalar(100)));
  const Dataset d = small_dataset(dir);  // flight b's images are missing

  ImageLoader strict;
  EXPECT_THROW(render_preview(d, strict), Error);

  ReaderConfig skip;
  skip.missing_images = "skip";
  ImageLoader loader(skip);
  PreviewParams p;
  p.frames = 2;
  p.thumb_width = 64;
  const cv::Mat sheet = render_preview(d, loader, p);
  // Frames with objects spread evenly: flight a frame 0 and flight b frame 1 (image missing).
  EXPECT_EQ(loader.skipped(), 1);
  EXPECT_EQ(sheet.type(), CV_8UC3);
  // One row per frame: a 22 px title, the taller of thumbnail (48) and crop (192 + 20), a gap.
  EXPECT_EQ(sheet.rows, 8 + 2 * (22 + 212 + 8));
  EXPECT_EQ(sheet.cols, 8 + 64 + 4 * (8 + 192) + 8);

  const fs::path png = dir / "preview.png";
  write_preview(png, d, loader, p);
  const cv::Mat back = cv::imread(png.string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(back.size(), sheet.size());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace airtrack::data
