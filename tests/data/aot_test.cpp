// The AOT reader on a hand-written groundtruth.json with every quirk of the real files, and its
// errors on bad input.
#include "data/aot.hpp"

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "data/image.hpp"

namespace airtrack::data {
namespace {

namespace fs = std::filesystem;

fs::path fresh_dir(const std::string& name) {
  static std::atomic<int> counter{0};
  const fs::path d =
      fs::temp_directory_path() /
      ("airtrack_" + name + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
  fs::remove_all(d);
  fs::create_directories(d / "ImageSets");
  return d;
}

void write_text(const fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

// Two flights, written the way Python's json.dump writes them (", " and ": " separators, bare
// NaN / Infinity), entities deliberately out of time order.
const char* kGroundtruth = R"({"metadata": {"description": "hand-written"}, "samples": {
"f1": {"metadata": {"data_path": "train1/f1/", "fps": 10.0, "number_of_frames": 5, "duration": 500.0,
  "resolution": {"height": 20, "width": 30}}, "entities": [
 {"time": 1200000000, "blob": {"frame": 2, "range_distance_m": NaN}, "id": "BIrd1", "bb": [3.5, 4.0, 2.0, 1.5], "labels": {"is_above_horizon": -1}, "flight_id": "f1", "img_name": "1200000000f1.png"},
 {"time": 1000000000, "blob": {"frame": 0, "range_distance_m": 812.5}, "id": "Airplane1", "bb": [10, 11, 5, 4], "labels": {"is_above_horizon": 1}, "flight_id": "f1", "img_name": "1000000000f1.png"},
 {"time": 1100000000, "blob": {"frame": 1}, "flight_id": "f1", "img_name": "1100000000f1.png"},
 {"time": 1200000000, "blob": {"frame": 2, "range_distance_m": 790.25}, "id": "Airplane1", "bb": [9.0, 10.0, 6.0, 5.0], "labels": {"is_above_horizon": 0}, "flight_id": "f1", "img_name": "1200000000f1.png"},
 {"time": 1500000000, "blob": {"frame": 5}, "id": "Helicopter2", "bb": [0, 0, 1, 1], "labels": {"is_above_horizon": 1}, "flight_id": "f1", "img_name": "1500000000f1.png"},
 {"time": 1300000000, "blob": {"frame": 3, "range_distance_m": NaN}, "flight_id": "f1", "img_name": "1300000000f1.png"}
]},
"f2": {"entities": [
 {"time": 5200000000, "blob": {"frame": 8, "range_distance_m": Infinity, "extra": -Infinity}, "id": "Drone3", "bb": [1e1, 2.5E0, 0, 3], "labels": {"is_above_horizon": 1, "other": [1, {"a": null}]}, "flight_id": "f2", "img_name": "a\u00e9.png"},
 {"time": 5000000000, "blob": {"frame": 7}, "id": "Flock1", "bb": [1, 2, 3, 4], "flight_id": "f2"}
], "metadata": {"fps": 5, "resolution": {"height": 10, "width": 12}}}
}}
)";

class AotReader : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fresh_dir("aot_test");
    write_text(groundtruth_path(root_), kGroundtruth);
    fs::create_directories(root_ / "Images" / "f1");
    // Real 8-bit PNGs for frames 0 and 1 of f1 only; frame 2's image is missing.
    cv::Mat img(20, 30, CV_8UC1, cv::Scalar(90));
    img.at<uchar>(12, 11) = 255;
    cv::imwrite((root_ / "Images" / "f1" / "1000000000f1.png").string(), img);
    cv::imwrite((root_ / "Images" / "f1" / "1100000000f1.png").string(), img);
  }
  void TearDown() override { fs::remove_all(root_); }
  fs::path root_;
};

TEST_F(AotReader, ParsesEveryQuirk) {
  const Dataset d = read_aot(root_);
  ASSERT_EQ(d.flights.size(), 2u);
  ASSERT_EQ(d.roots.size(), 1u);
  EXPECT_EQ(d.num_frames(), 7u);
  EXPECT_EQ(d.num_objects(), 6u);

  const Flight& f1 = d.flights[0];
  EXPECT_EQ(f1.id, "f1");
  EXPECT_EQ(f1.image_dir, root_ / "Images" / "f1");
  EXPECT_DOUBLE_EQ(f1.fps, 10.0);
  EXPECT_EQ(f1.width, 30);
  EXPECT_EQ(f1.height, 20);
  // Sorted by time, one frame per blob.frame.
  ASSERT_EQ(f1.frames.size(), 5u);
  const std::vector<int> indices = {f1.frames[0].index, f1.frames[1].index, f1.frames[2].index,
                                    f1.frames[3].index, f1.frames[4].index};
  EXPECT_EQ(indices, (std::vector<int>{0, 1, 2, 3, 5}));
  EXPECT_EQ(f1.frames[0].time_ns, 1000000000);
  EXPECT_EQ(f1.frames[4].time_ns, 1500000000);
  EXPECT_EQ(f1.frames[0].img_name, "1000000000f1.png");
  EXPECT_EQ(f1.image_path(f1.frames[0]), root_ / "Images" / "f1" / "1000000000f1.png");

  const Object& plane = f1.frames[0].objects.at(0);
  EXPECT_EQ(plane.id, "Airplane1");
  EXPECT_EQ(plane.cls, ObjectClass::kAirplane);
  EXPECT_EQ(plane.box, (Box{10, 11, 5, 4}));
  EXPECT_FLOAT_EQ(plane.range_m, 812.5f);
  EXPECT_TRUE(plane.planned());
  EXPECT_EQ(plane.horizon, Horizon::kAbove);

  // Frames without objects: an entity without id and bb.
  EXPECT_TRUE(f1.frames[1].objects.empty());
  EXPECT_TRUE(f1.frames[3].objects.empty());

  // Two objects in frame 2, in file order.
  ASSERT_EQ(f1.frames[2].objects.size(), 2u);
  const Object& bird = f1.frames[2].objects[0];
  EXPECT_EQ(bird.id, "BIrd1");
  EXPECT_EQ(bird.cls, ObjectClass::kBird);
  EXPECT_EQ(bird.box, (Box{3.5, 4.0, 2.0, 1.5}));
  EXPECT_FALSE(bird.has_range());  // NaN
  EXPECT_EQ(bird.horizon, Horizon::kBelow);
  const Object& plane2 = f1.frames[2].objects[1];
  EXPECT_FLOAT_EQ(plane2.range_m, 790.25f);
  EXPECT_EQ(plane2.horizon, Horizon::kUnclear);
  EXPECT_EQ(plane2.box, (Box{9, 10, 6, 5}));

  const Object& heli = f1.frames[4].objects.at(0);
  EXPECT_EQ(heli.cls, ObjectClass::kHelicopter);
  EXPECT_FALSE(heli.has_range());  // range_distance_m missing

  const Flight& f2 = d.flights[1];
  EXPECT_EQ(f2.id, "f2");
  EXPECT_DOUBLE_EQ(f2.fps, 5.0);  // metadata after the entities
  EXPECT_EQ(f2.width, 12);
  EXPECT_EQ(f2.height, 10);
  ASSERT_EQ(f2.frames.size(), 2u);
  EXPECT_EQ(f2.frames[0].index, 7);
  EXPECT_EQ(f2.frames[0].img_name, "5000000000f2.png");  // derived when missing
  EXPECT_EQ(f2.frames[0].objects.at(0).cls, ObjectClass::kFlock);
  EXPECT_EQ(f2.frames[0].objects.at(0).horizon, Horizon::kUnclear);  // labels missing
  const Object& drone = f2.frames[1].objects.at(0);
  EXPECT_EQ(drone.cls, ObjectClass::kDrone);
  EXPECT_EQ(drone.box, (Box{10, 2.5, 0, 3}));
  EXPECT_FALSE(drone.has_range());                    // Infinity is no range
  EXPECT_EQ(f2.frames[1].img_name, "a\xc3\xa9.png");  // \u escape as UTF-8
}

TEST_F(AotReader, ReadsSeveralPartsAndTheFileItself) {
  const fs::path other = fresh_dir("aot_test_b");
  write_text(groundtruth_path(other),
             R"({"samples": {"g1": {"entities": [{"time": 1, "blob": {"frame": 0}}]}}})");
  const Dataset d = read_aot(std::vector<fs::path>{root_, other});
  ASSERT_EQ(d.flights.size(), 3u);
  EXPECT_EQ(d.flights[2].id, "g1");
  EXPECT_EQ(d.flights[2].image_dir, other / "Images" / "g1");
  EXPECT_EQ(d.roots.size(), 2u);

  const Dataset direct = read_aot(groundtruth_path(other));
  EXPECT_EQ(direct.flights.at(0).image_dir, other / "Images" / "g1");

  // The same flight in two parts is an error, not a silent duplicate.
  try {
    read_aot(std::vector<fs::path>{root_, root_});
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("samples/f1: flight also in an earlier part"),
              std::string::npos)
        << e.what();
  }
  fs::remove_all(other);
}

TEST_F(AotReader, ImagePolicyErrorNamesFlightFrameAndPath) {
  const Dataset d = read_aot(root_);
  const Flight& f1 = d.flights[0];
  ImageLoader loader;  // default "error"
  const cv::Mat img = loader.load(f1, f1.frames[0]);
  ASSERT_EQ(img.type(), CV_8UC1);
  EXPECT_EQ(img.cols, 30);
  EXPECT_EQ(img.rows, 20);
  EXPECT_EQ(img.at<uchar>(12, 11), 255);
  try {
    loader.load(f1, f1.frames[2]);
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(m.find("flight f1, frame 2"), std::string::npos) << m;
    EXPECT_NE(m.find("1200000000f1.png"), std::string::npos) << m;
    EXPECT_NE(m.find("missing"), std::string::npos) << m;
  }
}

TEST_F(AotReader, ImagePolicySkipCountsAndReturnsEmpty) {
  // An unreadable file and a wrong-size image are skipped like a missing one.
  write_text(root_ / "Images" / "f1" / "1300000000f1.png", "not a png");
  cv::imwrite((root_ / "Images" / "f1" / "1500000000f1.png").string(),
              cv::Mat(5, 5, CV_8UC1, cv::Scalar(1)));
  const Dataset d = read_aot(root_);
  const Flight& f1 = d.flights[0];
  ReaderConfig config;
  config.missing_images = "skip";
  ImageLoader loader(config);
  EXPECT_FALSE(loader.load(f1, f1.frames[0]).empty());
  EXPECT_TRUE(loader.load(f1, f1.frames[2]).empty());  // missing
  EXPECT_TRUE(loader.load(f1, f1.frames[3]).empty());  // unreadable
  EXPECT_TRUE(loader.load(f1, f1.frames[4]).empty());  // 5x5, metadata says 30x20
  EXPECT_EQ(loader.skipped(), 3);

  ImageLoader strict;
  try {
    strict.load(f1, f1.frames[4]);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("image is 5x5"), std::string::npos) << e.what();
  }
  config.missing_images = "maybe";
  EXPECT_THROW(ImageLoader{config}, Error);
}

TEST(AotConfig, ReaderConfigParsesStrictly) {
  // A section of a larger config, so it is read with read_struct.
  ReaderConfig c;
  config::Reader::read_struct(Json{{"missing_images", "skip"}}, "test.json", "data", c);
  EXPECT_EQ(c.missing_images, "skip");
  EXPECT_THROW(
      config::Reader::read_struct(Json{{"missing_images", "ignore"}}, "test.json", "data", c),
      Error);
}

// ---- Bad input ---------------------------------------------------------------------------

// A file with flight "abc" whose entity 2 is `bad`.
std::string with_entity(const std::string& bad) {
  const std::string ok =
      R"({"time": 100, "blob": {"frame": 0}, "id": "Airplane1", "bb": [1, 2, 3, 4]})";
  const std::string ok2 =
      R"({"time": 200, "blob": {"frame": 1}, "id": "Airplane1", "bb": [1, 2, 3, 4]})";
  return R"({"samples": {"abc": {"entities": [)" + ok + ", " + ok2 + ", " + bad + "]}}}";
}

// The message of the Error reading `text` as groundtruth.json, or "" when it reads fine.
std::string error_of(const std::string& text) {
  const fs::path root = fresh_dir("aot_bad");
  write_text(groundtruth_path(root), text);
  std::string message;
  try {
    read_aot(root);
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    message = e.what();
  }
  fs::remove_all(root);
  EXPECT_EQ(message.find('\n'), std::string::npos) << "not one line: " << message;
  return message;
}

#define EXPECT_HAS(message, part) \
  EXPECT_NE((message).find(part), std::string::npos) << "'" << (part) << "' not in: " << (message)

TEST(AotErrors, BoxWithThreeNumbers) {
  const std::string m = error_of(
      with_entity(R"({"time": 300, "blob": {"frame": 2}, "id": "Bird1", "bb": [1, 2, 3]})"));
  EXPECT_HAS(m, "groundtruth.json: samples/abc/entities/2/bb: expected 4 numbers");
  EXPECT_HAS(m, "got 3: [1, 2, 3]");
}

TEST(AotErrors, NegativeWidth) {
  const std::string m = error_of(
      with_entity(R"({"time": 300, "blob": {"frame": 2}, "id": "Bird1", "bb": [1, 2, -3.5, 4]})"));
  EXPECT_HAS(m, "samples/abc/entities/2/bb: negative width or height: [1, 2, -3.5, 4]");
}

TEST(AotErrors, NonFiniteOrNonNumberBox) {
  EXPECT_HAS(error_of(with_entity(
                 R"({"time": 300, "blob": {"frame": 2}, "id": "B1", "bb": [1, NaN, 3, 4]})")),
             "entities/2/bb: expected 4 finite numbers [x_left, y_top, w, h], got [1, NaN, 3, 4]");
  EXPECT_HAS(
      error_of(
          with_entity(R"({"time": 300, "blob": {"frame": 2}, "id": "B1", "bb": [1, "2", 3, 4]})")),
      R"(entities/2/bb: expected 4 finite numbers [x_left, y_top, w, h], got [1, "2", 3, 4])");
  EXPECT_HAS(
      error_of(with_entity(R"({"time": 300, "blob": {"frame": 2}, "id": "B1", "bb": "1,2,3,4"})")),
      R"(entities/2/bb: expected a list of 4 numbers [x_left, y_top, w, h], got a string "1,2,3,4")");
}

TEST(AotErrors, WrongTypes) {
  EXPECT_HAS(error_of(with_entity(R"({"time": "soon", "blob": {"frame": 2}})")),
             R"(samples/abc/entities/2/time: expected an integer, got a string "soon")");
  EXPECT_HAS(error_of(with_entity(R"({"time": 300, "blob": {"frame": 2.5}})")),
             "samples/abc/entities/2/blob/frame: expected an integer, got 2.5");
  EXPECT_HAS(
      error_of(with_entity(R"({"time": 300, "blob": {"frame": 2}, "id": 7, "bb": [1, 2, 3, 4]})")),
      "samples/abc/entities/2/id: expected a string, got a number 7");
  EXPECT_HAS(
      error_of(with_entity(R"({"time": 3, "blob": {"frame": 2, "range_distance_m": "far"}})")),
      R"(entities/2/blob/range_distance_m: expected a number, got a string "far")");
  EXPECT_HAS(
      error_of(
          with_entity(R"({"time": 3, "blob": {"frame": 2}, "labels": {"is_above_horizon": 2}})")),
      "entities/2/labels/is_above_horizon: expected 1 (above), 0 (unclear) or -1 (below), got 2");
  EXPECT_HAS(error_of(with_entity(R"([1, 2])")),
             "samples/abc/entities/2: expected an object, got a list [1, 2]");
  EXPECT_HAS(error_of(R"({"samples": {"abc": {"entities": {"time": 1}}}})"),
             R"(samples/abc/entities: expected a list, got an object {"time": 1})");
  EXPECT_HAS(error_of(R"({"samples": {"abc": {"metadata": {"fps": 0}, "entities": []}}})"),
             "samples/abc/metadata/fps: expected a positive frame rate, got 0");
  EXPECT_HAS(error_of(R"({"samples": []})"), "samples: expected an object, got a list []");
  EXPECT_HAS(error_of(R"({"metadata": {}})"), "samples: missing");
}

TEST(AotErrors, InconsistentEntities) {
  EXPECT_HAS(error_of(with_entity(R"({"time": 300, "blob": {"frame": 2}, "id": "Bird1"})")),
             R"(samples/abc/entities/2: has an id ("Bird1") but no bb)");
  EXPECT_HAS(error_of(with_entity(R"({"blob": {"frame": 2}})")),
             "samples/abc/entities/2: missing time");
  EXPECT_HAS(error_of(with_entity(R"({"time": 300})")),
             "samples/abc/entities/2: missing blob/frame");
  EXPECT_HAS(error_of(with_entity(R"({"time": 300, "blob": {"frame": 1}})")),
             "frame 1 has two times: 200");
  EXPECT_HAS(error_of(with_entity(R"({"time": 300, "blob": {"frame": 2}, "flight_id": "xyz"})")),
             R"(samples/abc/entities/2/flight_id: "xyz" differs from the flight it is in)");
  // Found by fuzz/groundtruth.cpp: one id twice in a frame made two objects of one.
  EXPECT_HAS(error_of(with_entity(
                 R"({"time": 200, "blob": {"frame": 1}, "id": "Airplane1", "bb": [9, 2, 3, 4]})")),
             R"(samples/abc/entities/2/id: "Airplane1" is in frame 1 twice, with two boxes)");
}

TEST(AotErrors, AnEntityRepeatedExactlyIsReadOnce) {
  const fs::path root = fresh_dir("aot_repeat");
  write_text(
      groundtruth_path(root),
      with_entity(R"({"time": 200, "blob": {"frame": 1}, "id": "Airplane1", "bb": [1, 2, 3, 4]})"));
  const Dataset d = read_aot(root);
  ASSERT_EQ(d.flights.size(), 1u);
  ASSERT_EQ(d.flights[0].frames.size(), 2u);
  EXPECT_EQ(d.flights[0].frames[1].objects.size(), 1u);
  fs::remove_all(root);
}

TEST(AotErrors, MalformedFileNamesLineColumnAndByte) {
  // Line 3 misses a comma: line 1 is bytes 0-34, line 2 bytes 35-71, the '"' after `2 ` is
  // byte 72 + 13.
  const std::string m = error_of(
      "{\"samples\": {\"abc\": {\"entities\": [\n"
      "  {\"time\": 1, \"blob\": {\"frame\": 0}},\n"
      "  {\"time\": 2 \"blob\": {\"frame\": 1}}]}}}\n");
  EXPECT_HAS(m, "groundtruth.json: line 3, column 14 (byte 85): expected ',' or '}', got '\"'");
  EXPECT_HAS(m, "(in samples/abc/entities/1)");
  EXPECT_HAS(error_of(with_entity(R"({"time": nan, "blob": {"frame": 2}})")), "line 1");
  EXPECT_HAS(error_of(with_entity(R"({"time": 300, "blob": {"frame": 2}, "bb": [1, 2 3, 4]})")),
             "expected ',' or ']'");
  EXPECT_HAS(error_of(R"({"samples": {"abc": {"entities": [{"time": 1)"), "got end of file");
  EXPECT_HAS(error_of(R"({"samples": {}} x)"), "after the top-level value");
  EXPECT_HAS(error_of(R"({"samples": {"abc": {"entities": [{"time": 01.}]}}})"), "invalid number");
  EXPECT_HAS(error_of(""), "unexpected end of file, expected a value");
}

TEST(AotErrors, MissingGroundtruth) {
  const fs::path root = fresh_dir("aot_missing");
  try {
    read_aot(root);
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_HAS(m, (root / "ImageSets" / "groundtruth.json").string());
    EXPECT_HAS(m, "missing");
  }
  EXPECT_THROW(read_aot(root / "nowhere"), Error);
  fs::remove_all(root);
}

}  // namespace
}  // namespace airtrack::data
