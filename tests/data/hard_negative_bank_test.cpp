// The hard-negative bank (paper IV): durable append-only file, duplicate skipping, recovery from
// a torn tail, rewinding for resumed runs.
#include "data/hard_negative_bank.hpp"

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

namespace fs = std::filesystem;

// Bytes of a file: header 8 magic + 4 version = 12; a detection record for a 2-character flight
// id and empty strings is 8 (length, CRC) + payload 1 (kind) + 4 + 2 (flight) + 4 (frame) + 32
// (box) + 4 (score) + 8 (step) + 1 (label) + 1 (class) + 4 (range) + 3 * 4 (source, image,
// prev_image) + 72 (homography) = 153.
constexpr std::uintmax_t kHeader = 12, kRecord = 153;

MinedDetection neg(const std::string& flight, int frame, double x, float score = 0.5f,
                   std::int64_t step = 7) {
  MinedDetection e;
  e.flight_id = flight;
  e.frame = frame;
  e.box = {x, 20.5, 10, 10};
  e.score = score;
  e.step = step;
  return e;
}

/// A version-1 record (no kind byte, fields up to step) as session-2 builds wrote them.
std::string v1_record(const std::string& flight, int frame, double x, float score,
                      std::int64_t step) {
  std::string p;
  auto u32 = [&p](std::uint32_t v) {
    for (int i = 0; i < 4; ++i) p.push_back(char((v >> (8 * i)) & 0xFF));
  };
  auto u64 = [&p](std::uint64_t v) {
    for (int i = 0; i < 8; ++i) p.push_back(char((v >> (8 * i)) & 0xFF));
  };
  auto f64 = [&](double v) {
    std::uint64_t b;
    std::memcpy(&b, &v, 8);
    u64(b);
  };
  u32(std::uint32_t(flight.size()));
  p += flight;
  u32(std::uint32_t(frame));
  for (const double v : {x, 20.5, 10.0, 10.0}) f64(v);
  std::uint32_t sb;
  std::memcpy(&sb, &score, 4);
  u32(sb);
  u64(std::uint64_t(step));
  std::string length;
  for (int i = 0; i < 4; ++i) length.push_back(char((p.size() >> (8 * i)) & 0xFF));
  const std::uint32_t crc = crc32(p.data(), p.size(), crc32(length.data(), 4));
  std::string rec = length;
  for (int i = 0; i < 4; ++i) rec.push_back(char((crc >> (8 * i)) & 0xFF));
  return rec + p;
}

class HardNegativeBankTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("airtrack_bank_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    file_ = dir_ / "runs" / "a" / "hard_negatives.bin";
  }
  void TearDown() override { fs::remove_all(dir_); }

  void write_bytes(const std::string& bytes) {
    fs::create_directories(file_.parent_path());
    std::ofstream(file_, std::ios::binary) << bytes;
  }

  fs::path dir_, file_;
};

TEST(Crc32, CheckValue) {
  // The standard CRC-32 check value, also computed in two pieces.
  EXPECT_EQ(crc32("123456789", 9), 0xCBF43926u);
  EXPECT_EQ(crc32("6789", 4, crc32("12345", 5)), 0xCBF43926u);
  EXPECT_EQ(crc32("", 0), 0u);
}

TEST_F(HardNegativeBankTest, RoundTripThroughReopen) {
  const std::vector<MinedDetection> in = {neg("f1", 3, 100, 0.25f, 123456789012), neg("f1", 4, 100),
                                          neg("f2", 3, -7.125)};
  {
    HardNegativeBank bank(file_);  // creates the folders and the file
    EXPECT_EQ(bank.size(), 0u);
    EXPECT_EQ(fs::file_size(file_), kHeader);
    EXPECT_EQ(bank.add(in), 3u);
    EXPECT_EQ(bank.file(), file_);
  }
  EXPECT_EQ(fs::file_size(file_), kHeader + 3 * kRecord);
  HardNegativeBank bank(file_);
  ASSERT_EQ(bank.size(), 3u);
  EXPECT_EQ(bank.entries(), in);
  EXPECT_EQ(bank.snapshot(), in);
  EXPECT_EQ(bank[0].step, 123456789012);
  EXPECT_EQ(bank[2].box.x, -7.125);
}

TEST_F(HardNegativeBankTest, SkipsDuplicates) {
  HardNegativeBank bank(file_);
  ASSERT_EQ(bank.add({neg("f1", 3, 100)}), 1u);
  // Shifted by 1: IoU 90 / 110 = 0.82 >= 0.5, a duplicate. Shifted by 6: 40 / 160 = 0.25, new.
  // Same box in another frame or flight: new. Two equal new entries in one batch: one added.
  EXPECT_EQ(bank.add({neg("f1", 3, 101), neg("f1", 3, 106), neg("f1", 5, 100), neg("f2", 3, 100),
                      neg("f3", 0, 0), neg("f3", 0, 0)}),
            4u);
  EXPECT_EQ(bank.size(), 5u);
  EXPECT_EQ(bank[1].box.x, 106);
  EXPECT_EQ(bank.add({neg("f1", 3, 100)}), 0u);
  EXPECT_EQ(fs::file_size(file_), kHeader + 5 * kRecord);
}

TEST_F(HardNegativeBankTest, SmallAndDegenerateBoxesAreGrownBeforeTheDuplicateTest) {
  HardNegativeBank bank(file_);
  auto at = [](double x, double y, double w, double h) {
    MinedDetection e = neg("f", 0, 0);
    e.box = {x, y, w, h};
    return e;
  };
  ASSERT_EQ(bank.add({at(100, 100, 3, 3)}), 1u);
  // A 3x3 box shifted by 1 px: plain IoU 6 / 12 = 0.5 would pass anyway; by 2 px, 3 / 15 =
  // 0.2, but grown to 10x10 (same centres, 2 px apart) it is 80 / 120 = 0.67: a duplicate.
  EXPECT_EQ(bank.add({at(102, 100, 3, 3)}), 0u);
  // Grown to 10x10 and 6 px apart: 40 / 160 = 0.25, a new detection.
  EXPECT_EQ(bank.add({at(106, 100, 3, 3)}), 1u);
  // A zero-width box (IoU 0 with itself) is a 10x10 square at its centre: the same one again
  // is a duplicate.
  ASSERT_EQ(bank.add({at(300, 300, 0, 4)}), 1u);
  EXPECT_EQ(bank.add({at(300, 300, 0, 4)}), 0u);
  // A 2x8 box grows to 5x20 keeping its aspect: 1.5 px to the side is 3.5 * 20 / (2 * 100 -
  // 70) = 70 / 130 = 0.54, a duplicate.
  ASSERT_EQ(bank.add({at(500, 500, 2, 8)}), 1u);
  EXPECT_EQ(bank.add({at(501.5, 500, 2, 8)}), 0u);
  EXPECT_EQ(bank.size(), 4u);
}

TEST_F(HardNegativeBankTest, TornLastRecordIsDroppedAndTheNextAddWorks) {
  {
    HardNegativeBank bank(file_);
    bank.add({neg("f1", 1, 0), neg("f1", 2, 0)});
  }
  // A crash in the middle of the second record: 5 of its 153 bytes missing.
  fs::resize_file(file_, kHeader + 2 * kRecord - 5);
  std::ostringstream log;
  auto previous = spdlog::default_logger();
  spdlog::set_default_logger(std::make_shared<spdlog::logger>(
      "test", std::make_shared<spdlog::sinks::ostream_sink_st>(log)));
  {
    HardNegativeBank bank(file_);
    EXPECT_EQ(bank.size(), 1u);
    EXPECT_EQ(fs::file_size(file_), kHeader + kRecord);
    bank.add({neg("f1", 9, 0)});
  }
  spdlog::set_default_logger(previous);
  // 153 - 5 = 148 bytes of the torn record remained and were dropped.
  EXPECT_NE(log.str().find(file_.string() + ": dropped 148 bytes"), std::string::npos) << log.str();
  HardNegativeBank bank(file_);
  ASSERT_EQ(bank.size(), 2u);
  EXPECT_EQ(bank[0].frame, 1);
  EXPECT_EQ(bank[1].frame, 9);
}

TEST_F(HardNegativeBankTest, CorruptRecordDropsItAndEverythingAfter) {
  {
    HardNegativeBank bank(file_);
    bank.add({neg("f1", 1, 0), neg("f1", 2, 0), neg("f1", 3, 0)});
  }
  {
    // Flip one byte of the second record's payload (the frame field, at byte 8 + 1 + 4 + 2).
    std::fstream f(file_, std::ios::binary | std::ios::in | std::ios::out);
    f.seekp(std::streamoff(kHeader + kRecord + 15));
    f.put(char(0x7F));
  }
  HardNegativeBank bank(file_);
  EXPECT_EQ(bank.size(), 1u);
  EXPECT_EQ(fs::file_size(file_), kHeader + kRecord);
}

TEST_F(HardNegativeBankTest, TruncatePersists) {
  {
    HardNegativeBank bank(file_);
    bank.add({neg("f1", 1, 0), neg("f1", 2, 0), neg("f1", 3, 0)});
    bank.truncate(3);  // no-op
    EXPECT_EQ(bank.size(), 3u);
    bank.truncate(1);
    EXPECT_EQ(bank.size(), 1u);
    EXPECT_EQ(fs::file_size(file_), kHeader + kRecord);
    // The dropped entries are gone from the duplicate index too.
    EXPECT_EQ(bank.add({neg("f1", 2, 0)}), 1u);
    EXPECT_THROW(bank.truncate(5), Error);
  }
  HardNegativeBank reopened(file_);
  ASSERT_EQ(reopened.size(), 2u);
  EXPECT_EQ(reopened[0].frame, 1);
  EXPECT_EQ(reopened[1].frame, 2);
}

TEST_F(HardNegativeBankTest, WrongMagicOrVersionIsAnInputError) {
  write_bytes(std::string("NOTABANK\x01\x00\x00\x00", 12));
  try {
    HardNegativeBank bank(file_);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find(file_.string()), std::string::npos) << e.what();
  }
  write_bytes(std::string("ATHNBANK\x03\x00\x00\x00", 12));
  try {
    HardNegativeBank bank(file_);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("version 3"), std::string::npos) << e.what();
  }
  write_bytes("ATHN");  // shorter than a header
  EXPECT_THROW(HardNegativeBank{file_}, Error);
}

TEST_F(HardNegativeBankTest, EveryFieldOfAMinedDetectionRoundTrips) {
  MinedDetection tp = neg("flight", 12, 640.25, 0.875f, -1);
  tp.label = MinedLabel::kTruePositive;
  tp.object_class = 1;
  tp.range_m = 812.5f;
  tp.source = "runs/d/checkpoints/best.pt#1a2b3c4d";
  tp.image = "/data/Images/flight/12.png";
  tp.prev_image = "/data/Images/flight/11.png";
  tp.prev_to_cur = {1.01, 0.02, -3.5, -0.02, 0.99, 7.25, 1e-6, -2e-6, 1};
  const MinedDetection fp = neg("flight", 12, 900);  // NaN range, empty strings, identity
  {
    HardNegativeBank bank(file_);
    ASSERT_EQ(bank.add({tp, fp}), 2u);
  }
  HardNegativeBank bank(file_);
  ASSERT_EQ(bank.size(), 2u);
  EXPECT_EQ(bank[0], tp);
  EXPECT_EQ(bank[1], fp);
  EXPECT_TRUE(std::isnan(bank[1].range_m));
  EXPECT_EQ(bank[1].label, MinedLabel::kFalsePositive);
  EXPECT_STREQ(mined_label_name(bank[0].label), "true_positive");
}

TEST_F(HardNegativeBankTest, FrameMarksPersistAndATornMarkIsForgotten) {
  {
    HardNegativeBank bank(file_);
    EXPECT_EQ(bank.add({neg("f1", 1, 0)}, {{"det#1", "f1", 1}}), 1u);
    EXPECT_EQ(bank.add({}, {{"det#1", "f1", 2}, {"det#1", "f1", 2}}), 0u);  // no detections
    EXPECT_EQ(bank.marks(), 2u);
  }
  {
    HardNegativeBank bank(file_);
    EXPECT_TRUE(bank.is_marked("det#1", "f1", 1));
    EXPECT_TRUE(bank.is_marked("det#1", "f1", 2));
    EXPECT_FALSE(bank.is_marked("det#2", "f1", 1));  // another model has not mined it
    EXPECT_FALSE(bank.is_marked("det#1", "f1", 3));
  }
  // The last mark record is 8 + 1 + (4 + 5) + (4 + 2) + 4 = 28 bytes; tear it.
  fs::resize_file(file_, fs::file_size(file_) - 3);
  HardNegativeBank bank(file_);
  EXPECT_TRUE(bank.is_marked("det#1", "f1", 1));
  EXPECT_FALSE(bank.is_marked("det#1", "f1", 2));
  EXPECT_EQ(bank.size(), 1u);
  EXPECT_EQ(fs::file_size(file_), kHeader + kRecord + 28);
}

TEST_F(HardNegativeBankTest, TruncateDropsTheMarksAfterTheKeptEntries) {
  HardNegativeBank bank(file_);
  bank.add({neg("f1", 1, 0)}, {{"d", "f1", 1}});
  bank.add({neg("f1", 2, 0)}, {{"d", "f1", 2}});
  bank.truncate(1);
  EXPECT_TRUE(bank.is_marked("d", "f1", 1));
  EXPECT_FALSE(bank.is_marked("d", "f1", 2));
  // The kept mark: 8 + 1 + (4 + 1) + (4 + 2) + 4 = 24 bytes.
  EXPECT_EQ(fs::file_size(file_), kHeader + kRecord + 24);
}

TEST_F(HardNegativeBankTest, AVersion1FileIsUpgradedWithEveryEntry) {
  write_bytes(std::string("ATHNBANK\x01\x00\x00\x00", 12) + v1_record("f1", 3, 100, 0.25f, 42) +
              v1_record("f2", 4, -7.5, 0.75f, 9));
  {
    HardNegativeBank bank(file_);
    ASSERT_EQ(bank.size(), 2u);
    EXPECT_EQ(bank[0], [] {
      MinedDetection e = neg("f1", 3, 100, 0.25f, 42);
      e.source = "train detect";
      return e;
    }());
    EXPECT_EQ(bank[1].box.x, -7.5);
    EXPECT_EQ(bank.add({neg("f1", 3, 100)}), 0u);  // still a duplicate after the upgrade
    EXPECT_EQ(bank.add({neg("f3", 0, 0)}), 1u);
  }
  std::ifstream in(file_, std::ios::binary);
  std::string header(12, '\0');
  in.read(header.data(), 12);
  EXPECT_EQ(header, std::string("ATHNBANK\x02\x00\x00\x00", 12));
  HardNegativeBank bank(file_);
  EXPECT_EQ(bank.size(), 3u);
  EXPECT_EQ(bank[1].flight_id, "f2");
}

TEST_F(HardNegativeBankTest, OneOpenerAtATime) {
  HardNegativeBank bank(file_);
  try {
    HardNegativeBank second(file_);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kRuntime);
  }
}

}  // namespace
}  // namespace airtrack::data
