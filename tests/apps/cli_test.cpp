// The command's contract: exit codes, one-line errors, --help everywhere, resolved configs.
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "core/fs.hpp"

namespace airtrack {
namespace {

struct Result {
  int code;
  std::string out, err;
};

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    const char* bin = std::getenv("AIRTRACK_BIN");
    bin_ = bin ? bin : "build/airtrack";
    dir_ = fs::temp_directory_path() / ("airtrack_cli_test_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Result run(const std::string& args) {
    const std::string out = (dir_ / "stdout").string(), err = (dir_ / "stderr").string();
    const int status =
        std::system((bin_ + " " + args + " >" + out + " 2>" + err + " </dev/null").c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(out), slurp(err)};
  }
  static std::string slurp(const std::string& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
  static int lines(const std::string& s) { return int(std::count(s.begin(), s.end(), '\n')); }

  std::string bin_;
  fs::path dir_;
};

TEST_F(Cli, HelpListsEverySubcommand) {
  const Result r = run("--help");
  EXPECT_EQ(r.code, 0);
  for (const char* sub :
       {"generate", "data", "train", "mine", "export", "track", "eval", "config", "demo"})
    EXPECT_NE(r.out.find(std::string("\n  ") + sub + " "), std::string::npos) << sub;
}

TEST_F(Cli, EverySubcommandHasHelp) {
  for (const char* sub :
       {"generate", "data", "data stats", "data check", "train", "train align", "train detect",
        "train classify", "mine", "export", "track", "eval", "eval align", "eval detect",
        "eval results", "config", "config show", "demo"}) {
    const Result r = run(std::string(sub) + " --help");
    EXPECT_EQ(r.code, 0) << sub;
    EXPECT_NE(r.out.find("Usage: airtrack " + std::string(sub)), std::string::npos) << sub;
  }
}

TEST_F(Cli, UsageErrorsExitTwoWithOneLine) {
  for (const char* args :
       {"--threads nope generate", "frobnicate", "--device tpu config show generate",
        "--device cuda:x config show generate", "eval --data /tmp/d",
        "eval --data /tmp/d --out /tmp/o", "track --models /tmp/r --detector d --data x --out o",
        "eval --split test --data /tmp/d --out /tmp/o --detector d",
        "eval thresholds --inputs /tmp/i.json --data /tmp/d --out /tmp/o --detector d",
        "eval thresholds --inputs /tmp/i.json --data /tmp/d --out /tmp/o --split train",
        "eval thresholds --inputs /tmp/i.json --data /tmp/d --out /tmp/o --flight f"}) {
    const Result r = run(args);
    EXPECT_EQ(r.code, 2) << args;
    EXPECT_EQ(lines(r.err), 1) << args << ": " << r.err;
    EXPECT_EQ(r.err.rfind("airtrack: error: ", 0), 0u) << r.err;
  }
}

TEST_F(Cli, MisspelledConfigKeyExitsTwoNamingIt) {
  const fs::path cfg = dir_ / "bad.json";
  write_file_atomic(cfg, R"({"version": 1, "trian": {}})");
  const Result r = run("config show generate --config " + cfg.string());
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("trian: unknown key"), std::string::npos) << r.err;
  EXPECT_TRUE(r.out.empty());
}

TEST_F(Cli, WrongTypeNamesPathAndType) {
  const fs::path cfg = dir_ / "bad.json";
  write_file_atomic(cfg, R"({"version": 1, "frames_per_flight": "many"})");
  const Result r = run("config show generate --config " + cfg.string());
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("frames_per_flight: expected an integer, got \"many\""), std::string::npos)
      << r.err;
}

TEST_F(Cli, ConfigShowAppliesOverrides) {
  const Result r = run("config show generate --set frames_per_flight=7");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Json::parse(r.out)["frames_per_flight"], 7);
  const Result bad = run("config show generate --set frames_per_fligt=7");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("did you mean 'frames_per_flight'"), std::string::npos) << bad.err;
}

TEST_F(Cli, GenerateWritesResolvedConfigWithOverridesAndStatsReadsItBack) {
  const fs::path out = dir_ / "gen";
  const Result r = run("generate --config configs/generate/smoke.json --out " + out.string() +
                       " --set flights=1 --set frames_per_flight=3 --threads 2");
  ASSERT_EQ(r.code, 0) << r.err;
  const Json resolved = Json::parse(read_file(out / "config.resolved.json"));
  EXPECT_EQ(resolved["flights"], 1);
  EXPECT_EQ(resolved["frames_per_flight"], 3);
  EXPECT_TRUE(fs::exists(out / "ImageSets" / "groundtruth.json"));

  const fs::path stats = dir_ / "stats.json";
  const Result s = run("data stats " + out.string() + " --json " + stats.string());
  ASSERT_EQ(s.code, 0) << s.err;
  const Json j = Json::parse(read_file(stats));
  EXPECT_EQ(j["flights"], 1);
  EXPECT_EQ(j["frames"], 3);

  // A second run into the same, now non-empty, folder needs --overwrite.
  const Result again = run("generate --config configs/generate/smoke.json --out " + out.string());
  EXPECT_EQ(again.code, 2);
  EXPECT_NE(again.err.find("--overwrite"), std::string::npos) << again.err;
}

TEST_F(Cli, AValFractionThatHoldsOutNoFlightIsAConfigError) {
  const fs::path data = dir_ / "one";
  ASSERT_EQ(run("generate --config configs/generate/smoke.json --out " + data.string() +
                " --set flights=1 --set frames_per_flight=3")
                .code,
            0);
  const fs::path out = dir_ / "det";
  const Result r = run("train detect --config configs/detect/smoke.json --data " + data.string() +
                       " --out " + out.string() + " --set data.val_fraction=0.2");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("data.val_fraction 0.2 holds out no flight of its 1 flight"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(out));  // refused before the run folder is made
}

TEST_F(Cli, RuntimeFailuresExitOne) {
  const fs::path out = fs::temp_directory_path() / "airtrack_cli_test_no_run";
  fs::remove_all(out);
  const Result r = run("train detect --data /nonexistent/aot --out " + out.string());
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("/nonexistent/aot"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));  // nothing half-made

  const Result e = run("eval --models /nonexistent/run --data /tmp --out " + out.string());
  EXPECT_EQ(e.code, 1);
  EXPECT_EQ(lines(e.err), 1) << e.err;
  EXPECT_NE(e.err.find("/nonexistent/run"), std::string::npos) << e.err;
  EXPECT_FALSE(fs::exists(out));
}

// One truncated PNG: `data check` exits 1 naming it; `train detect` stops before its first step
// with the same words and makes no run folder; with reader.missing_images=skip it trains.
TEST_F(Cli, ATruncatedFrameFailsDataCheckAndStopsTrainingBeforeItStarts) {
  const fs::path data = dir_ / "trunc";
  ASSERT_EQ(run("generate --config configs/generate/smoke.json --out " + data.string() +
                " --set flights=2 --set frames_per_flight=3")
                .code,
            0);
  ASSERT_EQ(run("data check " + data.string()).code, 0);
  fs::path victim;
  for (const auto& e : fs::recursive_directory_iterator(data / "Images"))
    if (e.path().extension() == ".png") victim = e.path();
  fs::resize_file(victim, fs::file_size(victim) / 3);
  const std::string words = victim.string() + ": truncated PNG";

  const fs::path report = dir_ / "check.json";
  const Result c = run("data check " + data.string() + " --json " + report.string());
  EXPECT_EQ(c.code, 1);
  EXPECT_NE(c.out.find("1 problem(s)"), std::string::npos) << c.out;
  EXPECT_NE(c.out.find(words), std::string::npos) << c.out;
  EXPECT_EQ(Json::parse(read_file(report))["problems"][0]["file"], victim.string());

  const fs::path out = dir_ / "det";
  const std::string train = "train detect --config configs/detect/smoke.json --data " +
                            data.string() + " --out " + out.string();
  const Result t = run(train);
  EXPECT_EQ(t.code, 1);
  EXPECT_EQ(lines(t.err), 1) << t.err;
  EXPECT_NE(t.err.find(words), std::string::npos) << t.err;
  EXPECT_FALSE(fs::exists(out));
  const Result skip = run(train + " --set reader.missing_images=skip --set trainer.steps=2");
  EXPECT_EQ(skip.code, 0) << skip.err;
  EXPECT_NE(skip.err.find("1 frame(s) fail the preflight and are left out"), std::string::npos)
      << skip.err;
}

// A frame whose header and end are whole but whose pixels do not decode passes the preflight
// and fails mid-run: under reader.missing_images=error (the default) `train detect` ends with one
// line naming the file; under skip every job goes on and counts it: metrics.jsonl and the summary
// of `train detect`, metrics.json of `eval`.
TEST_F(Cli, AFrameThatFailsToDecodeMidRunStopsTheRunOrIsSkippedAndCounted) {
  const fs::path data = dir_ / "corrupt";
  ASSERT_EQ(run("generate --config configs/generate/smoke.json --out " + data.string() +
                " --set flights=2 --set frames_per_flight=6")
                .code,
            0);
  // Frame 2 of each flight: bytes in the middle of the image data flipped (a CRC error for
  // libpng); pairs (1, 2) and (2, 3) of its flight lose a frame.
  std::vector<fs::path> victims;
  for (const auto& flight : fs::directory_iterator(data / "Images")) {
    std::vector<fs::path> frames;  // AOT names start with the timestamp: name order is time order
    for (const auto& e : fs::directory_iterator(flight.path())) frames.push_back(e.path());
    std::sort(frames.begin(), frames.end());
    ASSERT_EQ(frames.size(), 6u);
    victims.push_back(frames[2]);
  }
  ASSERT_EQ(victims.size(), 2u);
  for (const fs::path& v : victims) {
    std::string bytes = read_file(v);
    for (std::size_t i = bytes.size() / 2; i < bytes.size() / 2 + 16; ++i)
      bytes[i] = char(~bytes[i]);
    std::ofstream(v, std::ios::binary) << bytes;
  }
  ASSERT_EQ(run("data check " + data.string()).code, 1);  // the full decode finds them

  const fs::path out = dir_ / "det";
  const std::string train = "train detect --config configs/detect/smoke.json --data " +
                            data.string() + " --set trainer.steps=10 --out " + out.string();
  const Result t = run(train);
  EXPECT_EQ(t.code, 1);
  // The log's lines, libpng's own complaint, then the one error line naming the file.
  const std::string error_line = t.err.substr(t.err.rfind("airtrack: error: "));
  EXPECT_EQ(lines(error_line), 1) << t.err;
  EXPECT_TRUE(error_line.find(victims[0].string() + ": unreadable") != std::string::npos ||
              error_line.find(victims[1].string() + ": unreadable") != std::string::npos)
      << t.err;

  // Both are reached: the val flight's by validation (val_frames 2 of its 5 pairs: pairs 0 and
  // 2, and pair 2 is (2, 3)), the train flight's by its 40 crops (2 of 5 pairs hold frame 2).
  fs::remove_all(out);
  const Result skip = run(train + " --set reader.missing_images=skip");
  ASSERT_EQ(skip.code, 0) << skip.err;
  EXPECT_NE(skip.out.find(", 2 unreadable frame(s) skipped"), std::string::npos) << skip.out;
  std::int64_t last = -1;
  std::istringstream metrics(read_file(out / "metrics.jsonl"));
  for (std::string line; std::getline(metrics, line);) {
    const Json j = Json::parse(line);
    if (j["split"] != "train") continue;
    EXPECT_GE(j["skipped_frames"].get<std::int64_t>(), last);  // a running count
    last = j["skipped_frames"].get<std::int64_t>();
  }
  EXPECT_GE(last, 1);

  // eval reads every frame once with the detector run's reader: both skipped, no detections there.
  const fs::path ev = dir_ / "ev";
  const Result e =
      run("eval --detector " + (out / "checkpoints" / "best.pt").string() + " --data " +
          data.string() + " --split all --set alignment=lk --out " + ev.string());
  ASSERT_EQ(e.code, 0) << e.err;
  EXPECT_EQ(Json::parse(read_file(ev / "metrics.json"))["skipped_frames"], 2);
  EXPECT_NE(e.out.find("2 unreadable frame(s) skipped"), std::string::npos) << e.out;
}

TEST_F(Cli, DemoDefaultIsTheRealRunAndQuickTheSmokeRun) {
  const Json full = Json::parse(run("config show demo").out);
  EXPECT_EQ(full["generate"]["flights"], 50);
  EXPECT_EQ(full["generate"]["intruders"]["max_range_m"], 1000.0);
  EXPECT_EQ(full["track"]["alignment"], "lk");
  const Json quick = Json::parse(run("config show demo_quick").out);
  EXPECT_EQ(quick["generate"]["flights"], 3);
  EXPECT_EQ(quick["detect"]["trainer"]["steps"], 300);
}

// Every stage of `airtrack demo --quick` on its 3 x 40 frames: the chain evaluated from the
// exported bundle on the one held-out flight, the outputs the README points at, the verdict line.
TEST_F(Cli, QuickDemoRunsEveryStageIntoItsLayout) {
  const fs::path out = dir_ / "demo";
  const Result r = run("demo --quick --threads 2 --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const Json m = Json::parse(read_file(out / "eval" / "metrics.json"));
  EXPECT_EQ(m["sc_off"]["frames"], 40);
  EXPECT_EQ(m["sc_on"]["frames"], 40);
  const Json manifest = Json::parse(read_file(out / "bundle" / "manifest.json"));
  EXPECT_EQ(manifest["models"].size(), 3u);  // flownet, primary, classifier
  for (const char* f : {"stats.json", "preview.png", "mined.bank", "mine.json", "detect/eval.json",
                        "detect/loss.png", "eval/report.md", "eval/p_track_vs_range.png"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  bool video = false;
  for (const auto& e : fs::directory_iterator(out / "eval" / "annotated"))
    video = video || e.path().extension() == ".avi";
  EXPECT_TRUE(video);
  const std::string last = r.out.substr(r.out.rfind('\n', r.out.size() - 2) + 1);
  EXPECT_EQ(last.rfind("demo: on its 1 held-out flight the chain", 0), 0u) << last;
  EXPECT_NE(last.find("Quick mode"), std::string::npos) << last;
}

}  // namespace
}  // namespace airtrack
