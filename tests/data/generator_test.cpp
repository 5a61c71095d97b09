// The synthetic generator: AOT schema, determinism, bad inputs, and that the sidecar
// homographies describe the rendered pixels.
#include <fstream>
#include <regex>
#include <set>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/aot_writer.hpp"
#include "data/sidecar.hpp"
#include "data/synth/generator.hpp"

namespace airtrack::data::synth {
namespace {

namespace fs = std::filesystem;

fs::path temp_dir(const std::string& name) {
  const fs::path p =
      fs::temp_directory_path() / ("airtrack_gen_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}

GenerateConfig tiny() {
  GenerateConfig c;
  c.flights = 2;
  c.frames_per_flight = 4;
  c.camera = {320, 256, 37.0};
  c.output.threads = 2;
  return c;
}

Json parse_python_json(std::string text) {
  // Python's json writes bare NaN; a strict parser needs null there.
  text = std::regex_replace(text, std::regex(R"(\bNaN\b)"), "null");
  return Json::parse(text);
}

std::map<std::string, std::string> read_tree(const fs::path& root) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file() && e.path().filename() != "config.resolved.json")
      files[fs::relative(e.path(), root).string()] = read_file(e.path());
  return files;
}

TEST(Generator, WritesExactAotSchema) {
  const fs::path out = temp_dir("schema");
  GenerateConfig c = tiny();
  c.intruders.min_per_flight = c.intruders.max_per_flight = 2;
  const GenerateSummary s = generate_dataset(c, out, false);
  EXPECT_EQ(s.flights, 2);
  EXPECT_EQ(s.frames, 8);
  ASSERT_TRUE(fs::exists(out / "ImageSets" / "groundtruth.json"));
  ASSERT_TRUE(fs::exists(out / "config.resolved.json"));
  const Json gt = parse_python_json(read_file(out / "ImageSets" / "groundtruth.json"));
  ASSERT_TRUE(gt.contains("metadata"));
  ASSERT_EQ(gt.at("samples").size(), 2u);
  const std::regex name("^[0-9]{19}([0-9a-f]{32})\\.png$");
  const std::regex id("^(Airplane|Helicopter|Drone|Bird)[1-9][0-9]*$");
  int boxes = 0;
  for (const auto& [flight_id, sample] : gt.at("samples").items()) {
    EXPECT_TRUE(std::regex_match(flight_id, std::regex("^[0-9a-f]{32}$")));
    const Json& m = sample.at("metadata");
    for (const char* k : {"data_path", "fps", "number_of_frames", "duration", "resolution"})
      EXPECT_TRUE(m.contains(k)) << k;
    EXPECT_EQ(m.at("fps").get<double>(), 10.0);
    EXPECT_EQ(m.at("number_of_frames").get<int>(), 4);
    EXPECT_EQ(m.at("resolution").at("width").get<int>(), 320);
    EXPECT_EQ(m.at("resolution").at("height").get<int>(), 256);
    std::set<int> frames;
    for (const Json& e : sample.at("entities")) {
      for (const char* k : {"time", "blob", "flight_id", "img_name"}) EXPECT_TRUE(e.contains(k));
      EXPECT_EQ(e.at("flight_id"), flight_id);
      const std::string img = e.at("img_name");
      std::smatch mm;
      ASSERT_TRUE(std::regex_match(img, mm, name)) << img;
      EXPECT_EQ(mm[1].str(), flight_id);
      EXPECT_EQ(img.substr(0, 19), std::to_string(e.at("time").get<std::int64_t>()));
      EXPECT_TRUE(fs::exists(out / "Images" / flight_id / img));
      const int frame = e.at("blob").at("frame");
      frames.insert(frame);
      EXPECT_EQ(e.contains("id"), e.contains("bb"));
      if (!e.contains("id")) continue;
      ++boxes;
      EXPECT_TRUE(std::regex_match(e.at("id").get<std::string>(), id)) << e.at("id");
      ASSERT_EQ(e.at("bb").size(), 4u);
      EXPECT_GT(e.at("bb")[2].get<double>(), 0);
      const int h = e.at("labels").at("is_above_horizon");
      EXPECT_TRUE(h == 1 || h == 0 || h == -1);
      const Json& range = e.at("blob").at("range_distance_m");
      const bool planned = e.at("id").get<std::string>().rfind("Airplane", 0) == 0 ||
                           e.at("id").get<std::string>().rfind("Helicopter", 0) == 0;
      EXPECT_EQ(range.is_number(), planned) << e.dump();
    }
    EXPECT_EQ(frames.size(), 4u);
  }
  EXPECT_GT(boxes, 0);
  // The sidecar reads back.
  const std::string fid = gt.at("samples").begin().key();
  const FlightTruth t = read_sidecar(sidecar_path(out, fid));
  EXPECT_EQ(t.frames.size(), 4u);
  EXPECT_EQ(t.width, 320);
  // At the centre: atan(1 / fx), fx = 160 / tan(18.5 deg) = 478.19.
  EXPECT_NEAR(t.deg_per_px, 0.119818, 1e-5);
  fs::remove_all(out);
}

TEST(Generator, NanTokensAndEmptyFrameEntities) {
  Flight f;
  f.id = "0123456789abcdef0123456789abcdef";
  f.fps = 10;
  f.width = 640, f.height = 512;
  Frame a;
  a.time_ns = 1500000000000000000;
  a.index = 0;
  a.img_name = aot_img_name(a.time_ns, f.id);
  Object bird;
  bird.id = "Bird1";
  bird.cls = ObjectClass::kBird;
  bird.box = {10.5, 20.25, 3, 4};
  bird.horizon = Horizon::kBelow;
  a.objects.push_back(bird);
  Frame b = a;
  b.index = 1;
  b.time_ns += 100000000;
  b.img_name = aot_img_name(b.time_ns, f.id);
  b.objects.clear();
  f.frames = {a, b};
  const std::string text = groundtruth_text({f}, Json::object());
  EXPECT_NE(text.find("\"range_distance_m\": NaN}, \"id\": \"Bird1\", \"bb\": [10.5, 20.25, 3, 4]"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("\"is_above_horizon\": -1"), std::string::npos);
  EXPECT_EQ(a.img_name, "15000000000000000000123456789abcdef0123456789abcdef.png");
  const Json j = parse_python_json(text);
  const Json& ents = j.at("samples").at(f.id).at("entities");
  ASSERT_EQ(ents.size(), 2u);
  EXPECT_FALSE(ents[1].contains("id"));
  EXPECT_FALSE(ents[1].contains("bb"));
  EXPECT_EQ(ents[1].at("blob").at("frame"), 1);
  EXPECT_TRUE(ents[0].at("blob").at("range_distance_m").is_null());
}

TEST(Generator, SameSeedGivesIdenticalBytesWhateverTheThreads) {
  const fs::path a = temp_dir("det_a"), b = temp_dir("det_b"), d = temp_dir("det_c");
  GenerateConfig c = tiny();
  c.output.threads = 1;
  generate_dataset(c, a, false);
  c.output.threads = 2;
  generate_dataset(c, b, false);
  const auto ta = read_tree(a), tb = read_tree(b);
  EXPECT_EQ(ta.size(), 1u + 2u + 8u);  // groundtruth, 2 sidecars, 2 x 4 images
  EXPECT_TRUE(ta == tb);
  c.seed = 2;
  generate_dataset(c, d, false);
  EXPECT_FALSE(read_tree(d) == ta);
  for (const auto& p : {a, b, d}) fs::remove_all(p);
}

TEST(Generator, BadInputsFailBeforeWriting) {
  const fs::path out = temp_dir("bad");
  auto expect_config_error = [&](GenerateConfig c, const std::string& what) {
    try {
      generate_dataset(c, out, false);
      FAIL() << "no error for " << what;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kConfig) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
    EXPECT_FALSE(fs::exists(out));
  };
  GenerateConfig c = tiny();
  c.camera.hfov_deg = -5;
  expect_config_error(c, "camera.hfov_deg");
  c = tiny();
  c.frames_per_flight = 0;
  expect_config_error(c, "frames_per_flight");
  c = tiny();
  c.intruders.min_range_m = 5000;
  expect_config_error(c, "intruders.min_range_m");
  // The strict JSON reader rejects the same nonsense with the key's path.
  try {
    config::from_json<GenerateConfig>(Json::parse(R"({"camera": {"hfov_deg": -1}})"), "x.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("camera.hfov_deg"), std::string::npos) << e.what();
  }
  try {
    config::from_json<GenerateConfig>(Json::parse(R"({"frames_per_flight": 0})"), "x.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("frames_per_flight"), std::string::npos) << e.what();
  }
  // A non-empty output folder without overwrite: usage error, nothing added.
  fs::create_directories(out);
  { std::ofstream(out / "keep.txt") << "x"; }
  try {
    generate_dataset(tiny(), out, false);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kUsage);
    EXPECT_NE(std::string(e.what()).find("--overwrite"), std::string::npos);
  }
  EXPECT_EQ(std::distance(fs::directory_iterator(out), fs::directory_iterator()), 1);
  fs::remove_all(out);
}

/// Sub-pixel shift between two patches by phase correlation.
cv::Point2d shift_between(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat fa, fb, win;
  a.convertTo(fa, CV_64F);
  b.convertTo(fb, CV_64F);
  cv::createHanningWindow(win, fa.size(), CV_64F);
  return cv::phaseCorrelate(fa, fb, win);
}

TEST(Generator, SidecarHomographyAlignsRenderedPixels) {
  const fs::path out = temp_dir("align");
  GenerateConfig c;
  c.flights = 1;
  c.frames_per_flight = 3;
  c.camera = {480, 384, 37.0};
  c.ownship.pitch_min_deg = c.ownship.pitch_max_deg = -6;  // horizon in the upper third
  c.ownship.altitude_min_m = c.ownship.altitude_max_m = 300;
  c.ownship.yaw_amplitude_deg = 8;
  c.ownship.period_min_s = c.ownship.period_max_s = 6;
  c.intruders.min_per_flight = c.intruders.max_per_flight = 0;
  c.distractors.birds_per_flight = 0;
  c.distractors.hot_pixels_per_mp = 0;
  c.distractors.ground_objects_per_flight = 0;  // a driving vehicle would bias the patch's shift
  c.scene.good_weight = 1, c.scene.medium_weight = c.scene.poor_weight = 0;
  c.output.threads = 2;
  generate_dataset(c, out, false);
  const Json gt = parse_python_json(read_file(out / "ImageSets" / "groundtruth.json"));
  const std::string fid = gt.at("samples").begin().key();
  const FlightTruth t = read_sidecar(sidecar_path(out, fid));
  const auto& ents = gt.at("samples").at(fid).at("entities");
  for (int k = 1; k < 3; ++k) {
    const cv::Mat prev =
        cv::imread((out / "Images" / fid / ents[k - 1].at("img_name").get<std::string>()).string(),
                   cv::IMREAD_GRAYSCALE);
    const cv::Mat cur =
        cv::imread((out / "Images" / fid / ents[k].at("img_name").get<std::string>()).string(),
                   cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(prev.empty());
    ASSERT_EQ(cur.type(), CV_8U);
    // A textured ground patch near the bottom (well below the horizon).
    const cv::Rect patch(112, 240, 256, 128);
    const cv::Vec3d& hor = t.frames[k].horizon;
    ASSERT_GT(hor.dot(cv::Vec3d(patch.x, patch.y, 1)), 20.0);
    cv::Mat warped;
    cv::warpPerspective(prev, warped, cv::Mat(t.frames[k].homography), prev.size(),
                        cv::INTER_LINEAR);
    const cv::Point2d residual = shift_between(warped(patch), cur(patch));
    const cv::Point2d raw = shift_between(prev(patch), cur(patch));
    EXPECT_LT(std::hypot(residual.x, residual.y), 0.5) << "frame " << k;
    // Alignment is needed: unaligned, the background moved by pixels.
    EXPECT_GT(std::hypot(raw.x, raw.y), 1.5) << "frame " << k;
    // The homography predicts that raw motion at the patch centre.
    const cv::Point2d centre(patch.x + patch.width / 2.0, patch.y + patch.height / 2.0);
    const cv::Point2d moved = apply_homography(t.frames[k].homography, centre) - centre;
    EXPECT_NEAR(raw.x, moved.x, 0.6);
    EXPECT_NEAR(raw.y, moved.y, 0.6);
  }
  fs::remove_all(out);
}

// The false-positive sources: each class the config asks for is drawn and named in the sidecar,
// none is in groundtruth.json, and lens dust darkens its box only (two runs that differ only
// in it: the dust is the stream's last draw but glare, off here).
TEST(Generator, DistractorsAreDrawnAndRecordedButNeverLabelled) {
  GenerateConfig c = tiny();
  c.flights = 1;
  c.frames_per_flight = 3;
  c.distractors.ground_objects_per_flight = 300;
  c.distractors.cloud_wisps_per_flight = 20;
  c.distractors.glare_probability = 0;
  c.distractors.hot_pixels_per_mp = 20, c.distractors.dead_pixels_per_mp = 20;
  c.distractors.lens_dust_per_flight = 0;
  const fs::path clean = temp_dir("nodust"), dusty = temp_dir("dust");
  generate_dataset(c, clean, false);
  c.distractors.lens_dust_per_flight = 6;
  generate_dataset(c, dusty, false);
  const Json gt = parse_python_json(read_file(dusty / "ImageSets" / "groundtruth.json"));
  const std::string fid = gt.at("samples").begin().key();
  for (const auto& e : gt.at("samples").at(fid).at("entities"))
    if (e.contains("id")) {
      const std::string id = e.at("id").get<std::string>();
      EXPECT_TRUE(id.rfind("Airplane", 0) == 0 || id.rfind("Helicopter", 0) == 0 ||
                  id.rfind("Drone", 0) == 0 || id.rfind("Bird", 0) == 0)
          << id;
    }
  const FlightTruth t = read_sidecar(sidecar_path(dusty, fid));
  std::map<std::string, int> classes;
  for (const FrameTruth& f : t.frames)
    for (const DistractorTruth& d : f.distractors) ++classes[d.cls];
  for (const char* k : {"vehicle", "building", "mast", "lens_dust", "hot_pixel", "dead_pixel"})
    EXPECT_GT(classes[k], 0) << k;
  // 320 x 256 = 0.082 MP: 20 per MP rounds to 2 hot and 2 dead pixels, in each of 3 frames.
  EXPECT_EQ(classes["hot_pixel"], 6);
  EXPECT_EQ(classes["dead_pixel"], 6);

  const auto& ents = gt.at("samples").at(fid).at("entities");
  const std::string name = ents[0].at("img_name").get<std::string>();
  const cv::Mat a = cv::imread((clean / "Images" / fid / name).string(), cv::IMREAD_GRAYSCALE);
  const cv::Mat b = cv::imread((dusty / "Images" / fid / name).string(), cv::IMREAD_GRAYSCALE);
  cv::Mat in_dust(a.size(), CV_8U, cv::Scalar(0));
  for (const DistractorTruth& d : t.frames[0].distractors)
    if (d.cls == "lens_dust")
      in_dust(cv::Rect(int(d.box.x), int(d.box.y), int(std::ceil(d.box.w)) + 1,
                       int(std::ceil(d.box.h)) + 1) &
              cv::Rect(0, 0, a.cols, a.rows)) = 255;
  int darker_in = 0, changed_out = 0;
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols; ++x) {
      const int da = a.at<std::uint8_t>(y, x), db = b.at<std::uint8_t>(y, x);
      if (in_dust.at<std::uint8_t>(y, x))
        darker_in += db < da - 2;
      else
        changed_out += db != da;
    }
  EXPECT_GT(darker_in, 0);
  EXPECT_EQ(changed_out, 0);
  fs::remove_all(clean);
  fs::remove_all(dusty);
}

}  // namespace
}  // namespace airtrack::data::synth
