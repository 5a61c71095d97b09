// The hard-negative bank (paper IV): durable append-only file, duplicate skipping, recovery from
// a torn tail, rewinding for resumed runs.
#include "data/hard_negative_bank.hpp"

#include <unistd.h>

#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

namespace fs = std::filesystem;

// Bytes of a file: header 8 magic + 4 version = 12; a record for a 2-character flight id is
// 8 (length, CRC) + payload 4 + 2 + 4 (frame) + 32 (box) + 4 (score) + 8 (step) = 62.
constexpr std::uintmax_t kHeader = 12, kRecord = 62;

HardNegative neg(const std::string& flight, int frame, double x, float score = 0.5f,
                 std::int64_t step = 7) {
  return {flight, frame, {x, 20.5, 10, 10}, score, step};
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
  const std::vector<HardNegative> in = {neg("f1", 3, 100, 0.25f, 123456789012), neg("f1", 4, 100),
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

TEST_F(HardNegativeBankTest, TornLastRecordIsDroppedAndTheNextAddWorks) {
  {
    HardNegativeBank bank(file_);
    bank.add({neg("f1", 1, 0), neg("f1", 2, 0)});
  }
  // A crash in the middle of the second record: 5 of its 62 bytes missing.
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
  // 62 - 5 = 57 bytes of the torn record remained and were dropped.
  EXPECT_NE(log.str().find(file_.string() + ": dropped 57 bytes"), std::string::npos) << log.str();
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
    // Flip one byte of the second record's payload (the frame field, at byte 8 + 4 + 2).
    std::fstream f(file_, std::ios::binary | std::ios::in | std::ios::out);
    f.seekp(std::streamoff(kHeader + kRecord + 14));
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
  write_bytes(std::string("ATHNBANK\x02\x00\x00\x00", 12));
  try {
    HardNegativeBank bank(file_);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("version 2"), std::string::npos) << e.what();
  }
  write_bytes("ATHN");  // shorter than a header
  EXPECT_THROW(HardNegativeBank{file_}, Error);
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
