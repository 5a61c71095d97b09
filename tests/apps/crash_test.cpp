// Crash safety beyond training: `generate`, `mine`, `export` and `eval` killed with SIGKILL at a
// chosen point (core/failpoint.hpp: a real kill -9, no destructor or flush runs) leave either
// the finished output or nothing a later run takes for finished, and the same command rerun
// completes (or resumes) to what an uninterrupted run writes. A file-size limit (a full disk)
// is a one-line error with nothing half-written.
#include <sys/wait.h>

#include <cstdlib>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "core/fs.hpp"
#include "data/hard_negative_bank.hpp"

namespace airtrack {
namespace {

struct Result {
  bool killed = false;  ///< ended by SIGKILL
  int code = -1;        ///< exit code when it exited
  std::string err;
};

class Crash : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const char* bin = std::getenv("AIRTRACK_BIN");
    bin_ = bin ? bin : "build/airtrack";
    root_ = fs::temp_directory_path() / ("airtrack_crash_test_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    // One small dataset and a 20-step detector, shared by every test.
    ASSERT_EQ(run("", "generate --config configs/generate/smoke.json --out " + data().string() +
                          " --set flights=3 --set frames_per_flight=8")
                  .code,
              0);
    const Result t = run("", "train detect --config configs/detect/smoke.json --data " +
                                 data().string() + " --out " + (root_ / "det").string() +
                                 " --set data.val_fraction=0.34 --set trainer.steps=10");
    ASSERT_EQ(t.code, 0) << t.err;
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  /// Runs `airtrack args` with AIRTRACK_FAILPOINT=`failpoint` ("" for none), after `prefix`
  /// (shell commands such as `ulimit -f 64;`).
  static Result run(const std::string& failpoint, const std::string& args,
                    const std::string& prefix = "") {
    const std::string err = (root_ / "stderr").string();
    const std::string env = failpoint.empty() ? "" : "AIRTRACK_FAILPOINT=" + failpoint + " ";
    const std::string cmd = "sh -c '" + prefix + env + bin_ + " " + args +
                            " --threads 2 >/dev/null 2>" + err + " </dev/null; echo $? >" + err +
                            ".rc'";
    std::system(cmd.c_str());
    Result r;
    r.code = std::stoi(slurp(err + ".rc"));
    r.killed = r.code == 128 + SIGKILL;  // the shell's status of a child killed by a signal
    r.err = slurp(err);
    return r;
  }
  static std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
  static fs::path data() { return root_ / "data"; }
  static std::string detector() { return (root_ / "det" / "checkpoints" / "best.pt").string(); }
  /// Files under `dir` whose name marks a temporary of write_file_atomic.
  static int temporaries(const fs::path& dir) {
    int n = 0;
    for (const auto& e : fs::recursive_directory_iterator(dir))
      n += e.path().filename().string().find(".tmp") != std::string::npos;
    return n;
  }

  static std::string bin_;
  static fs::path root_;
};

std::string Crash::bin_;
fs::path Crash::root_;

TEST_F(Crash, GenerateKilledAfterAFlightLeavesNoGroundtruthAndARerunCompletesIt) {
  const std::string args =
      "generate --config configs/generate/smoke.json --set flights=2 "
      "--set frames_per_flight=4 --out ";
  const fs::path whole = root_ / "gen_whole", killed = root_ / "gen_killed";
  ASSERT_EQ(run("", args + whole.string()).code, 0);

  const Result k = run("generate.frames", args + killed.string());
  ASSERT_TRUE(k.killed) << k.code << " " << k.err;
  EXPECT_TRUE(fs::exists(killed / "Images"));  // the first flight's frames were written
  EXPECT_FALSE(fs::exists(killed / "ImageSets" / "groundtruth.json"));
  EXPECT_EQ(unfinished_command(killed), "generate");
  EXPECT_EQ(run("", "data check " + killed.string()).code, 1);  // not a dataset

  const Result again = run("", args + killed.string());  // no --overwrite needed
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_EQ(slurp(killed / "ImageSets" / "groundtruth.json"),
            slurp(whole / "ImageSets" / "groundtruth.json"));
  EXPECT_EQ(unfinished_command(killed), "");
  EXPECT_EQ(temporaries(killed), 0);
  // Finished, the folder is an output like any other: a third run needs --overwrite.
  EXPECT_EQ(run("", args + killed.string()).code, 2);
}

TEST_F(Crash, MineKilledAfterTwoFramesResumesToTheBankOfAnUninterruptedRun) {
  const std::string args = "mine --detector " + detector() + " --data " + data().string() +
                           " --set split=train --set threshold=0.01 --out ";
  const fs::path whole = root_ / "whole.bank", killed = root_ / "killed.bank";
  ASSERT_EQ(run("", args + whole.string()).code, 0);

  const Result k = run("mine.frame:2", args + killed.string());
  ASSERT_TRUE(k.killed) << k.code << " " << k.err;
  {
    data::HardNegativeBank bank(killed);
    EXPECT_EQ(bank.marks(), 2u);  // the two frames appended before the kill
  }
  const Result again = run("", args + killed.string());
  ASSERT_EQ(again.code, 0) << again.err;
  const auto a = data::read_bank(whole), b = data::read_bank(killed);
  EXPECT_GT(a.size(), 0u);
  EXPECT_EQ(a, b);
}

TEST_F(Crash, ExportKilledBeforeTheManifestLeavesNoBundleAndARerunCompletesIt) {
  const fs::path out = root_ / "bundle";
  const std::string args = "export --checkpoint " + detector() + " --out " + out.string();
  const Result k = run("export.model", args);
  ASSERT_TRUE(k.killed) << k.code << " " << k.err;
  EXPECT_FALSE(fs::exists(out / "manifest.json"));
  EXPECT_EQ(unfinished_command(out), "export");

  const Result again = run("", args);
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_TRUE(fs::exists(out / "manifest.json"));
  EXPECT_EQ(unfinished_command(out), "");
  EXPECT_EQ(temporaries(out), 0);
}

TEST_F(Crash, EvalKilledBeforeItsMetricsLeavesNoneAndARerunWritesAnUninterruptedRunsMetrics) {
  const std::string args = "eval --detector " + detector() + " --data " + data().string() +
                           " --split val --set alignment=lk --out ";
  const fs::path whole = root_ / "eval_whole", killed = root_ / "eval_killed";
  ASSERT_EQ(run("", args + whole.string()).code, 0);

  const Result k = run("eval.tracked", args + killed.string());
  ASSERT_TRUE(k.killed) << k.code << " " << k.err;
  EXPECT_FALSE(fs::exists(killed / "metrics.json"));
  EXPECT_EQ(unfinished_command(killed), "track");

  const Result again = run("", args + killed.string());
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_EQ(slurp(killed / "metrics.json"), slurp(whole / "metrics.json"));
}

TEST_F(Crash, AFullDiskIsAOneLineErrorWithNothingHalfWritten) {
  const fs::path out = root_ / "gen_full";
  // 64 KiB per file: the first 640 x 512 frame does not fit.
  const Result r = run("", "generate --config configs/generate/smoke.json --out " + out.string(),
                       "ulimit -f 64; ");
  EXPECT_EQ(r.code, 1);
  // One error line, the last (a progress line may come before it), naming the file.
  const std::string last = r.err.substr(r.err.rfind('\n', r.err.size() - 2) + 1);
  EXPECT_EQ(last.rfind("airtrack: error: " + out.string() + "/Images/", 0), 0u) << r.err;
  EXPECT_NE(last.find(".png: write failed: File too large"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("error"), r.err.rfind("error")) << r.err;
  EXPECT_FALSE(fs::exists(out / "ImageSets" / "groundtruth.json"));
  EXPECT_EQ(temporaries(out), 0);

  // export: the TorchScript file does not fit either; no model file and no manifest are left.
  const fs::path bundle = root_ / "bundle_full";
  const Result e =
      run("", "export --checkpoint " + detector() + " --out " + bundle.string(), "ulimit -f 64; ");
  EXPECT_EQ(e.code, 1);
  EXPECT_EQ(e.err.rfind("airtrack: error: " + bundle.string() + "/", 0), 0u) << e.err;
  EXPECT_NE(e.err.find("write failed: File too large"), std::string::npos) << e.err;
  EXPECT_TRUE(fs::is_empty(bundle));  // a failure (not a crash) takes its mark away too
}

}  // namespace
}  // namespace airtrack
