#include "core/fs.hpp"

#include <sys/resource.h>
#include <sys/stat.h>

#include <csignal>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack {
namespace {

class FsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("airtrack_fs_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    ::chmod(dir_.c_str(), 0755);
    fs::remove_all(dir_);
  }
  std::size_t entries() const {
    return std::size_t(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()));
  }
  fs::path dir_;
};

TEST_F(FsTest, WritesAndReplaces) {
  const fs::path f = dir_ / "a.json";
  write_file_atomic(f, "first");
  EXPECT_EQ(read_file(f), "first");
  write_file_atomic(f, "second");
  EXPECT_EQ(read_file(f), "second");
  EXPECT_EQ(entries(), 1u);  // no temporary left behind
}

TEST_F(FsTest, FailedWriteLeavesOldFileIntact) {
  const fs::path f = dir_ / "model.pt";
  write_file_atomic(f, "precious");
  // A file-size limit makes the write itself fail part-way (EFBIG), even for root.
  rlimit old{};
  ::getrlimit(RLIMIT_FSIZE, &old);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  rlimit small = old;
  small.rlim_cur = 4;
  ::setrlimit(RLIMIT_FSIZE, &small);
  EXPECT_THROW(write_file_atomic(f, "a much longer replacement"), Error);
  ::setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, old_handler);
  EXPECT_EQ(read_file(f), "precious");
  EXPECT_EQ(entries(), 1u);  // the temporary was removed
}

TEST_F(FsTest, FailedReplaceKeepsOldFileAndRemovesTemporary) {
  // A regular file whose replacement cannot be renamed into place (the target became a
  // non-empty folder) must leave no temporary next to it.
  const fs::path f = dir_ / "bank";
  fs::create_directories(f / "x");
  try {
    write_file_atomic(f, "data");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(f.string()), std::string::npos) << e.what();
    EXPECT_EQ(e.exit_code(), 1);
  }
  EXPECT_EQ(entries(), 1u);
}

TEST_F(FsTest, ReadMissingFileNamesIt) {
  try {
    read_file(dir_ / "nope.json");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("nope.json: cannot open"), std::string::npos);
  }
}

// A run killed before finish_output_dir leaves its mark; the same command takes the folder back
// (its killed writes' temporaries removed), any other command is refused and told why.
TEST_F(FsTest, AnUnfinishedRunsFolderIsTakenBackByTheSameCommandOnly) {
  const fs::path out = dir_ / "data";
  prepare_output_dir(out, false, "generate");
  EXPECT_EQ(unfinished_command(out), "generate");
  write_file_atomic(out / "a.png", "png");
  fs::create_directories(out / "Images");
  write_file_atomic(out / "Images" / ".f.png.tmp123-4", "torn");  // what a kill -9 leaves
  // Names that only look alike are a user's, and stay.
  for (const char* keep : {".notes.tmp", ".f.tmp12-", ".f.tmp-3", ".tmp1-2", ".a.tmp1-2x"})
    write_file_atomic(out / keep, "mine");
  prepare_output_dir(out, false, "generate");  // the rerun: no --overwrite needed
  EXPECT_FALSE(fs::exists(out / "Images" / ".f.png.tmp123-4"));
  for (const char* keep : {".notes.tmp", ".f.tmp12-", ".f.tmp-3", ".tmp1-2", ".a.tmp1-2x"})
    EXPECT_EQ(read_file(out / keep), "mine") << keep;
  EXPECT_EQ(read_file(out / "a.png"), "png");
  try {
    prepare_output_dir(out, false, "export");
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()),
              out.string() +
                  ": folder exists and is not empty (an unfinished 'generate' run; "
                  "rerun it to complete it) (pass --overwrite)");
  }
  finish_output_dir(out);
  EXPECT_EQ(unfinished_command(out), "");
  EXPECT_THROW(prepare_output_dir(out, false, "generate"), Error);  // finished: not reused
}

TEST_F(FsTest, OutputDirRefusesNonEmptyWithoutOverwrite) {
  const fs::path out = dir_ / "run";
  prepare_output_dir(out, false);  // created
  EXPECT_TRUE(fs::is_directory(out));
  prepare_output_dir(out, false);  // empty: fine
  write_file_atomic(out / "x", "1");
  EXPECT_THROW(prepare_output_dir(out, false), Error);
  prepare_output_dir(out, true);
  EXPECT_EQ(read_file(out / "x"), "1");
  write_resolved_config(out, Json{{"version", 1}});
  EXPECT_EQ(Json::parse(read_file(out / "config.resolved.json"))["version"], 1);
}

}  // namespace
}  // namespace airtrack
