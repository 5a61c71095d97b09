// `airtrack mine` end to end on a tiny generated dataset: labels against the ground truth, the
// recorded images and alignment, a rerun that adds nothing, and a killed run that resumes.
#include "jobs/mine.hpp"

#include <set>

#include <unistd.h>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "data/hard_negative_bank.hpp"
#include "data/sidecar.hpp"
#include "tests/train/fixtures.hpp"

namespace airtrack::jobs {
namespace {

namespace fs = std::filesystem;

class MineJob : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("airtrack_mine_job_test_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    train::testing::generate_tiny_flights(root_ / "data");
    train::testing::train_two_step_detector(root_ / "data", root_ / "det");
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  static jobs::MineConfig config() {
    jobs::MineConfig c;
    c.threshold = 0;
    c.top_k = 5;
    return c;
  }
  static jobs::MineInputs inputs(const std::string& bank) {
    jobs::MineInputs in;
    in.detector = root_ / "det" / "checkpoints" / "last.pt";
    in.data = root_ / "data";
    in.bank = root_ / bank;
    return in;
  }

  static fs::path root_;
};

fs::path MineJob::root_;

TEST_F(MineJob, BanksLabelledDetectionsWithTheirImagesAndAlignment) {
  // The default aligns as onboard (LK here: the detector trained on truth); asked for the
  // generator's truth, the recorded warps can be checked against the sidecar exactly.
  EXPECT_EQ(config().alignment, "onboard");
  jobs::MineConfig truth = config();
  truth.alignment = "truth";
  const jobs::MineSummary s = jobs::mine(truth, inputs("a.bank"));
  // 2 flights x 3 pairs, 5 peaks each.
  EXPECT_EQ(s.frames, 6);
  EXPECT_EQ(s.resumed, 0);
  EXPECT_EQ(s.true_positives + s.false_positives + s.ambiguous, 30);
  EXPECT_GT(s.false_positives, 0);
  EXPECT_EQ(s.sweep.front().false_positives, s.false_positives);
  EXPECT_DOUBLE_EQ(s.sweep.front().fppi, double(s.false_positives) / 6);

  data::HardNegativeBank bank(root_ / "a.bank");
  EXPECT_EQ(std::int64_t(bank.size()), s.bank_size);
  EXPECT_EQ(bank.marks(), 6u);
  const data::Dataset ds = data::read_aot(root_ / "data");
  std::int64_t tp = 0;
  for (const data::MinedDetection& e : bank.entries()) {
    EXPECT_EQ(e.source, s.source);
    EXPECT_EQ(e.step, -1);
    EXPECT_TRUE(fs::exists(e.image)) << e.image;
    EXPECT_TRUE(fs::exists(e.prev_image)) << e.prev_image;
    const data::Flight* f = nullptr;
    for (const auto& fl : ds.flights)
      if (fl.id == e.flight_id) f = &fl;
    ASSERT_NE(f, nullptr);
    const data::Frame& frame = f->frames[std::size_t(e.frame)];
    EXPECT_EQ(fs::path(e.image).filename(), frame.img_name);
    double best = 0;
    for (const data::Object& o : frame.objects)
      best = std::max(best, eval::extended_iou(o.box, e.box));
    if (e.label == data::MinedLabel::kTruePositive) {
      EXPECT_GE(best, 0.2);
      ++tp;
    } else {
      EXPECT_LT(best, 0.02);
    }
    // Aligned with the generator's truth: the recorded warp is the sidecar's homography of
    // frame t (pairs are consecutive frames).
    const data::FlightTruth side = data::read_sidecar(data::sidecar_path(root_ / "data", f->id));
    for (const data::FrameTruth& ft : side.frames) {
      if (ft.frame != frame.index) continue;
      for (int k = 0; k < 9; ++k)
        EXPECT_NEAR(e.prev_to_cur[std::size_t(k)], ft.homography.val[k], 1e-9);
    }
  }
  EXPECT_LE(tp, s.true_positives);  // duplicates of one object collapse in the bank
}

TEST_F(MineJob, ARerunAddsNothingAndAKilledRunResumes) {
  const jobs::MineSummary full = jobs::mine(config(), inputs("b.bank"));
  const jobs::MineSummary again = jobs::mine(config(), inputs("b.bank"));
  EXPECT_EQ(again.frames, 0);
  EXPECT_EQ(again.resumed, 6);
  EXPECT_EQ(again.added, 0);
  EXPECT_EQ(again.bank_size, full.bank_size);

  // Mine two frames, then cut the file inside the second frame's append: the first frame's
  // records and mark survive, the torn ones go, and the rerun mines the other five.
  jobs::MineConfig two = config();
  two.max_frames = 2;
  jobs::mine(two, inputs("c.bank"));
  const std::uintmax_t size = fs::file_size(root_ / "c.bank");
  fs::resize_file(root_ / "c.bank", size - 10);
  const jobs::MineSummary resumed = jobs::mine(config(), inputs("c.bank"));
  EXPECT_EQ(resumed.resumed, 1);
  EXPECT_EQ(resumed.frames, 5);
  EXPECT_EQ(resumed.bank_size, full.bank_size);
  data::HardNegativeBank b(root_ / "b.bank");
  const std::vector<data::MinedDetection> expected = b.snapshot();
  data::HardNegativeBank c(root_ / "c.bank");
  EXPECT_EQ(c.marks(), 6u);
  std::set<std::tuple<std::string, int, double, double>> want, got;
  for (const auto& e : expected) want.insert({e.flight_id, e.frame, e.box.x, e.box.y});
  for (const auto& e : c.entries()) got.insert({e.flight_id, e.frame, e.box.x, e.box.y});
  EXPECT_EQ(got, want);
}

TEST_F(MineJob, AnotherThresholdIsANewPassAndUnknownFlightsAreAnError) {
  jobs::mine(config(), inputs("d.bank"));
  jobs::MineConfig higher = config();
  higher.threshold = 0.01;
  EXPECT_EQ(jobs::mine(higher, inputs("d.bank")).resumed, 0);
  jobs::MineConfig c = config();
  c.flights = {"no-such-flight"};
  try {
    jobs::mine(c, inputs("e.bank"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-flight"), std::string::npos) << e.what();
  }
  EXPECT_NE(jobs::model_source(inputs("x").detector, std::nullopt).find("last.pt#"),
            std::string::npos);
}

}  // namespace
}  // namespace airtrack::jobs
