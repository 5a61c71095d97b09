// `data check` and the preflight: each kind of damage a user's dataset can have is found, named
// by its file with the hand-known value, and a clean dataset passes.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/aot.hpp"
#include "data/check.hpp"
#include "data/sidecar.hpp"
#include "data/synth/generator.hpp"

namespace airtrack::data {
namespace {

namespace fs = std::filesystem;

class Check : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("airtrack_check_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    synth::GenerateConfig c;
    c.flights = 1;
    c.frames_per_flight = 3;
    c.camera = {96, 64, 37.0};
    c.output.threads = 1;
    synth::generate_dataset(c, root_, false);
    ReaderConfig r;
    r.progress = false;
    dataset_ = read_aot(root_, r);
  }
  void TearDown() override { fs::remove_all(root_); }

  fs::path frame_path(int k) const {
    return dataset_.flights[0].image_path(dataset_.flights[0].frames[k]);
  }
  static CheckReport check(const Dataset& d) {
    CheckOptions o;
    o.threads = 2;
    o.progress = false;
    return check_dataset(d, o);
  }

  fs::path root_;
  Dataset dataset_;
};

TEST_F(Check, ACleanDatasetHasNoProblem) {
  const CheckReport r = check(dataset_);
  EXPECT_TRUE(r.ok()) << format_report(r);
  EXPECT_EQ(r.flights, 1);
  EXPECT_EQ(r.frames, 3);
  EXPECT_EQ(r.sidecars, 1);
  EXPECT_EQ(to_json(r)["ok"], true);
}

TEST_F(Check, ATruncatedPngIsNamedWithItsSize) {
  const fs::path p = frame_path(1);
  const std::uintmax_t size = fs::file_size(p);
  fs::resize_file(p, size / 2);
  const CheckReport r = check(dataset_);
  ASSERT_EQ(r.problems.size(), 1u) << format_report(r);
  EXPECT_EQ(r.problems[0].file, p.string());
  EXPECT_EQ(r.problems[0].what, "truncated PNG: it does not end with the IEND chunk");
  EXPECT_EQ(r.problems[0].value, std::to_string(size / 2) + " bytes");
}

TEST_F(Check, OneImageFileIsCheckedWithOrWithoutAnExpectedSize) {
  EXPECT_TRUE(check_image_file(frame_path(0)).empty());
  EXPECT_TRUE(check_image_file(frame_path(0), 96, 64).empty());
  const std::vector<Problem> p = check_image_file(frame_path(0), 97, 64);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].value, "96x64, metadata 97x64");
  fs::resize_file(frame_path(0), fs::file_size(frame_path(0)) - 1);
  EXPECT_EQ(check_image_file(frame_path(0)).at(0).what,
            "truncated PNG: it does not end with the IEND chunk");
}

TEST_F(Check, WrongSizeColourMissingAndNotPngAreEachNamed) {
  cv::imwrite(frame_path(0).string(), cv::Mat(40, 50, CV_8UC1, cv::Scalar(7)));
  cv::imwrite(frame_path(1).string(), cv::Mat(64, 96, CV_8UC3, cv::Scalar(7, 8, 9)));
  fs::remove(frame_path(2));
  CheckReport r = check(dataset_);
  ASSERT_EQ(r.problems.size(), 3u) << format_report(r);
  // Sorted by file: frame 0, 1, 2 have increasing timestamps in their names.
  EXPECT_EQ(r.problems[0].what, "image size differs from the groundtruth's metadata");
  EXPECT_EQ(r.problems[0].value, "50x40, metadata 96x64");
  EXPECT_EQ(r.problems[1].what, "not 8-bit grayscale");
  EXPECT_EQ(r.problems[1].value, "bit depth 8, colour type 2");
  EXPECT_EQ(r.problems[2].what, "missing image");
  EXPECT_EQ(r.problems[2].file, frame_path(2).string());

  write_file_atomic(frame_path(2), std::string(64, 'x'));
  r = check(dataset_);
  ASSERT_EQ(r.problems.size(), 3u);
  EXPECT_EQ(describe(r.problems[2]),
            frame_path(2).string() + ": not a PNG: no PNG signature and IHDR chunk");
}

TEST_F(Check, ABoxOutsideItsFrameAndASidecarOfOtherTimesAreFound) {
  Dataset d = dataset_;
  Frame& f = d.flights[0].frames[1];
  Object o;
  o.id = "Airplane9";
  o.box = {90, 10, 20, 5};  // right edge 110 > 96 + 1
  f.objects.push_back(o);
  f.time_ns += 1;  // the sidecar still holds the generator's time
  const CheckReport r = check(d);
  ASSERT_EQ(r.problems.size(), 2u) << format_report(r);
  EXPECT_EQ(r.problems[0].file, (root_ / "ImageSets" / "groundtruth.json").string());
  EXPECT_EQ(r.problems[0].what, "flight " + d.flights[0].id + ", frame " + std::to_string(f.index) +
                                    ", Airplane9: box outside its frame");
  EXPECT_EQ(r.problems[0].value, "[90, 10, 20, 5] in a 96x64 frame");
  EXPECT_EQ(r.problems[1].file, sidecar_path(d.flights[0]).string());
  EXPECT_EQ(r.problems[1].what, "sidecar frame time differs from the groundtruth's");
}

TEST_F(Check, PreflightStopsUnderErrorAndLeavesTheFramesOutUnderSkip) {
  fs::resize_file(frame_path(2), 100);
  ReaderConfig reader;
  try {
    preflight(dataset_, reader, "train detect");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    const std::string m = e.what();
    EXPECT_EQ(m.rfind("train detect: " + frame_path(2).string() +
                          ": truncated PNG: it does not end with the IEND chunk: 100 bytes",
                      0),
              0u)
        << m;
    EXPECT_NE(m.find("reader.missing_images=skip"), std::string::npos) << m;
  }
  reader.missing_images = "skip";
  const std::string kept = frame_path(1).string();
  fs::remove(frame_path(0));
  Dataset d = dataset_;
  EXPECT_EQ(preflight(d, reader, "train detect"), 2);
  ASSERT_EQ(d.flights[0].frames.size(), 1u);
  EXPECT_EQ(d.flights[0].image_path(d.flights[0].frames[0]).string(), kept);
  EXPECT_EQ(preflight(d, reader, "train detect"), 0);  // what is left is clean
}

}  // namespace
}  // namespace airtrack::data
