// `train classify` on a tiny hand-made bank over real PNGs: aircraft = a bright 3x3 blob on
// noise, false positives = a dark elongated streak. The flight split, the batch composition,
// the input errors, the smoke config lowering the loss, an exact resume, the operating
// threshold stored with the checkpoint, and evaluate_classifier on a network of known output.
#include "train/classify_job.hpp"

#include <chrono>
#include <cmath>
#include <fstream>
#include <random>
#include <set>

#include <unistd.h>

#include <gtest/gtest.h>
#include <torch/torch.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "jobs/chain.hpp"
#include "jobs/eval_classify.hpp"
#include "pipeline/secondary_filter.hpp"
#include "tests/train/fixtures.hpp"

namespace airtrack::train {
namespace {

namespace fs = std::filesystem;

constexpr int kFlights = 4, kFrames = 6, kSide = 64;

using testing::read_lines;

std::string flight_id(int f) { return "flight" + std::to_string(f); }

/// The smoke preset, found from the working directory (ctest runs in the source root) or above.
recipe::ClassifyConfig smoke_config() {
  for (fs::path d = fs::current_path(); !d.empty(); d = d.parent_path()) {
    const fs::path f = d / "configs" / "classify" / "smoke.json";
    if (fs::exists(f)) {
      recipe::ClassifyConfig c = config::load<recipe::ClassifyConfig>(f, {});
      c.trainer.progress = false;
      return c;
    }
    if (d == d.parent_path()) break;
  }
  ADD_FAILURE() << "configs/classify/smoke.json not found from " << fs::current_path();
  return {};
}

class ClassifyJob : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ =
        fs::temp_directory_path() / ("airtrack_classify_job_test_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_ / "images");
    std::mt19937_64 rng(3);
    std::normal_distribution<double> noise(100, 8);
    std::uniform_int_distribution<int> pos(10, kSide - 14);
    for (int f = 0; f < kFlights; ++f)
      for (int k = 0; k < kFrames; ++k) {
        cv::Mat img(kSide, kSide, CV_8UC1);
        for (int y = 0; y < kSide; ++y)
          for (int x = 0; x < kSide; ++x)
            img.at<uchar>(y, x) = cv::saturate_cast<uchar>(noise(rng));
        // Aircraft: a bright 3x3 blob; false positive: a dark 9x2 streak.
        const int ax = pos(rng), ay = pos(rng);
        int fx = pos(rng), fy = pos(rng);
        while (std::abs(fx - ax) < 12 && std::abs(fy - ay) < 12) fx = pos(rng), fy = pos(rng);
        img(cv::Rect(ax, ay, 3, 3)).setTo(250);
        img(cv::Rect(fx - 3, fy, 9, 2)).setTo(20);
        const fs::path file = root_ / "images" / (flight_id(f) + "_" + std::to_string(k) + ".png");
        cv::imwrite(file.string(), img);
        if (k == 0) continue;  // frame 0 is only a previous frame
        data::MinedDetection tp, fp;
        tp.flight_id = fp.flight_id = flight_id(f);
        tp.frame = fp.frame = k;
        tp.box = {double(ax), double(ay), 3, 3};
        fp.box = {double(fx - 3), double(fy), 9, 2};
        tp.score = 0.6f, fp.score = 0.4f;
        tp.step = fp.step = -1;
        tp.label = data::MinedLabel::kTruePositive;
        fp.label = data::MinedLabel::kFalsePositive;
        tp.source = fp.source = "test";
        tp.image = fp.image = file.string();
        tp.prev_image = fp.prev_image =
            (root_ / "images" / (flight_id(f) + "_" + std::to_string(k - 1) + ".png")).string();
        entries_.push_back(tp);
        entries_.push_back(fp);
      }
    data::HardNegativeBank bank(bank_file());
    ASSERT_EQ(bank.add(entries_), entries_.size());
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  static fs::path bank_file() { return root_ / "mined.bank"; }

  static fs::path root_;
  static std::vector<data::MinedDetection> entries_;  ///< 4 flights x 5 frames x (TP, FP)
};

fs::path ClassifyJob::root_;
std::vector<data::MinedDetection> ClassifyJob::entries_;

TEST(ClassifyConfig, FramesMustMatchTheTrunkChannels) {
  recipe::ClassifyConfig c;
  EXPECT_NO_THROW(validate(c));  // frames 2, in_channels 2
  c.model.trunk.in_channels = 1;
  try {
    validate(c);
    FAIL() << "frames 2 with in_channels 1 passed";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kConfig);
    EXPECT_NE(std::string(e.what()).find("model.trunk.in_channels"), std::string::npos) << e.what();
  }
  c.frames = 1;
  EXPECT_NO_THROW(validate(c));
  // The preset files parse strictly and validate.
  for (const char* name : {"smoke", "default", "paper"}) {
    fs::path f;
    for (fs::path d = fs::current_path(); f.empty() && !d.empty(); d = d.parent_path()) {
      if (fs::exists(d / "configs" / "classify"))
        f = d / "configs" / "classify" / (std::string(name) + ".json");
      if (d == d.parent_path()) break;
    }
    ASSERT_FALSE(f.empty());
    EXPECT_NO_THROW(validate(config::load<recipe::ClassifyConfig>(f, {}))) << name;
  }
}

TEST(ClassifyConfig, BatchPositivesRoundHalfAway) {
  EXPECT_EQ(batch_positives(8, 0.5), 4);
  EXPECT_EQ(batch_positives(5, 0.5), 3);  // 2.5 -> 3
  EXPECT_EQ(batch_positives(16, 0.25), 4);
  EXPECT_EQ(batch_positives(7, 0.3), 2);  // 2.1
  EXPECT_EQ(batch_positives(3, 0.1), 0);  // 0.3
  EXPECT_EQ(batch_positives(64, 1.0), 64);
  EXPECT_EQ(batch_positives(64, 0.0), 0);
}

TEST_F(ClassifyJob, SplitHoldsOutWholeFlights) {
  const BankSplit s = split_bank(entries_, 0.5, 0.0, 0);
  ASSERT_EQ(s.val_flights.size(), 2u);  // round(0.5 * 4)
  ASSERT_EQ(s.train_flights.size(), 2u);
  const std::set<std::string> val(s.val_flights.begin(), s.val_flights.end());
  for (const std::string& f : s.train_flights) EXPECT_EQ(val.count(f), 0u) << f;
  for (const auto& e : s.val) EXPECT_EQ(val.count(e.flight_id), 1u);
  for (const auto& e : s.train) EXPECT_EQ(val.count(e.flight_id), 0u);
  EXPECT_EQ(s.val.size(), 20u);  // 2 flights x 5 frames x 2 entries, all of each flight
  EXPECT_EQ(s.train.size(), 20u);
  // Deterministic, and a function of the seed.
  EXPECT_EQ(split_bank(entries_, 0.5, 0.0, 0).val_flights, s.val_flights);
  bool differs = false;
  for (int seed = 1; seed < 10 && !differs; ++seed)
    differs = split_bank(entries_, 0.5, 0.0, seed).val_flights != s.val_flights;
  EXPECT_TRUE(differs);
  // Two flights or more: at least one held out; never all.
  EXPECT_EQ(split_bank(entries_, 0.1, 0.0, 0).val_flights.size(), 1u);
  EXPECT_EQ(split_bank(entries_, 0.0, 0.0, 0).val.size(), 0u);
  // min_score drops the false positives (0.4) everywhere.
  const BankSplit tp_only = split_bank(entries_, 0.5, 0.5, 0);
  for (const auto& e : tp_only.train) EXPECT_EQ(e.label, data::MinedLabel::kTruePositive);
  EXPECT_EQ(tp_only.train.size() + tp_only.val.size(), 20u);
  // Given flights are held out exactly.
  const BankSplit given = split_bank(entries_, 0.5, 0.0, 0, std::vector<std::string>{"flight3"});
  EXPECT_EQ(given.val_flights, std::vector<std::string>{"flight3"});
  EXPECT_EQ(given.val.size(), 10u);
  EXPECT_EQ(given.train_flights.size(), 3u);
}

TEST_F(ClassifyJob, BatchesHoldThePositiveShareAndArePureFunctionsOfTheStep) {
  recipe::ClassifyConfig c = smoke_config();
  c.batch_size = 8;
  c.data.positive_fraction = 0.5;
  auto images = std::make_shared<data::ImageFileCache>(16, bank_file().string());
  ClsSampleSource source(entries_, c, images, bank_file().string());
  EXPECT_EQ(source.positives(), 20u);
  EXPECT_EQ(source.negatives(), 20u);
  for (std::int64_t step = 0; step < 5; ++step) {
    const ClsBatch b = source.train_batch(step);
    ASSERT_EQ(b.input.sizes(), (std::vector<std::int64_t>{8, 2, 32, 32}));
    ASSERT_EQ(b.target.sizes(), (std::vector<std::int64_t>{8}));
    EXPECT_EQ(b.target.sum().item<float>(), 4.f);
    for (int i = 0; i < 8; ++i) {
      EXPECT_EQ(b.target[i].item<float>(), i < 4 ? 1.f : 0.f);  // positives first
      EXPECT_EQ(source.entries()[b.entries[std::size_t(i)]].label,
                i < 4 ? data::MinedLabel::kTruePositive : data::MinedLabel::kFalsePositive);
    }
    EXPECT_GE(b.input.min().item<float>(), 0.f);
    EXPECT_LE(b.input.max().item<float>(), 1.f);
    EXPECT_TRUE(torch::equal(b.input, source.train_batch(step).input)) << step;
  }
  EXPECT_FALSE(torch::equal(source.train_batch(0).input, source.train_batch(1).input));
  c.data.positive_fraction = 0.25;
  EXPECT_EQ(source.train_batch(0).target.sum().item<float>(), 2.f);
  // A fixed batch is the plain crops: the TP's bright blob sits at the crop's centre.
  const ClsBatch v = source.batch(0, 3);
  ASSERT_EQ(v.entries, (std::vector<std::size_t>{0, 1, 2}));
  EXPECT_GT(v.input[0][0][16][16].item<float>(), 0.8f);  // entry 0 is a TP
  // One class missing: an input error naming the bank.
  std::vector<data::MinedDetection> tps;
  for (const auto& e : entries_)
    if (e.label == data::MinedLabel::kTruePositive) tps.push_back(e);
  ClsSampleSource only_tp(tps, c, images, bank_file().string());
  try {
    only_tp.train_batch(0);
    FAIL() << "a batch without false positives to draw";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find(bank_file().string()), std::string::npos);
  }
  // frames 1: one channel.
  c.frames = 1, c.model.trunk.in_channels = 1;
  ClsSampleSource single(entries_, c, images, bank_file().string());
  EXPECT_EQ(single.batch(0, 2).input.sizes(), (std::vector<std::int64_t>{2, 1, 32, 32}));
}

TEST_F(ClassifyJob, MissingImageIsAnInputErrorNamingPathAndBank) {
  const fs::path bank = root_ / "missing.bank";
  const std::string missing = (root_ / "images" / "nope.png").string();
  {
    data::HardNegativeBank b(bank);
    std::vector<data::MinedDetection> e = entries_;
    e[5].image = missing;
    b.add(e);
  }
  const fs::path out = root_ / "missing_run";
  try {
    train_classify(smoke_config(), bank, out, false);
    FAIL() << "trained with a missing image";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    const std::string m = e.what();
    EXPECT_NE(m.find(missing), std::string::npos) << m;
    EXPECT_NE(m.find(bank.string()), std::string::npos) << m;
  }
  EXPECT_FALSE(fs::exists(out));  // nothing made
  // A bank that does not exist is not created.
  EXPECT_THROW(train_classify(smoke_config(), root_ / "no.bank", out, false), Error);
  EXPECT_FALSE(fs::exists(root_ / "no.bank"));
  // frames 2 with a one-channel trunk: a config error.
  recipe::ClassifyConfig c = smoke_config();
  c.model.trunk.in_channels = 1;
  try {
    train_classify(c, bank_file(), out, false);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kConfig);
  }
}

TEST_F(ClassifyJob, ATruncatedImageStopsTrainingBeforeItStarts) {
  const fs::path truncated = root_ / "images" / "truncated.png";
  fs::copy_file(entries_[2].image, truncated, fs::copy_options::overwrite_existing);
  fs::resize_file(truncated, fs::file_size(truncated) - 5);
  const fs::path bank = root_ / "truncated.bank";
  {
    data::HardNegativeBank b(bank);
    std::vector<data::MinedDetection> e = entries_;
    e[3].image = truncated.string();
    b.add(e);
  }
  const fs::path out = root_ / "truncated_run";
  try {
    train_classify(smoke_config(), bank, out, false);
    FAIL() << "trained with a truncated image";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_EQ(std::string(e.what()), bank.string() + ": image " + truncated.string() +
                                         ": truncated PNG: it does not end with the IEND chunk: " +
                                         std::to_string(fs::file_size(truncated)) + " bytes");
  }
  EXPECT_FALSE(fs::exists(out));  // nothing made
}

TEST_F(ClassifyJob, SmokeTrainingLowersTheLossAndStoresTheOperatingThreshold) {
  recipe::ClassifyConfig c = smoke_config();
  // The preset's one cosine cycle over the run, fixed, so that a half run (below) sees the
  // same learning rates.
  c.trainer.schedule.cycle_steps = c.trainer.steps;
  const fs::path out = root_ / "smoke";
  const auto t0 = std::chrono::steady_clock::now();
  const ClassifyTrainSummary s = train_classify(c, bank_file(), out, false);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(s.steps, 30);
  for (const char* f : {"config.resolved.json", "metrics.jsonl", "loss.png", "checkpoints/last.pt",
                        "checkpoints/best.pt", "log.txt"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  const auto train_lines = read_lines(out / "metrics.jsonl", "train");
  const auto val_lines = read_lines(out / "metrics.jsonl", "val");
  ASSERT_EQ(train_lines.size(), 6u);  // log_every 5
  ASSERT_EQ(val_lines.size(), 3u);    // epochs end at 10, 20, 30
  std::string losses;
  for (const Json& l : train_lines) losses += " " + l["loss"].dump();
  std::string val_losses;
  for (const Json& l : val_lines) val_losses += " " + l["loss"].dump();
  std::printf(
      "smoke: %.2f s; train losses%s; val losses%s; val P %.3f R %.3f at 0.5, "
      "operating threshold %.4f (P %.3f R %.3f)\n",
      seconds, losses.c_str(), val_losses.c_str(), s.val.at.precision(), s.val.at.recall(),
      s.val.operating.threshold, s.val.operating.precision(), s.val.operating.recall());
  EXPECT_LT(train_lines.back()["loss"].get<double>(),
            0.5 * train_lines.front()["loss"].get<double>())
      << losses;
  EXPECT_LT(val_lines.back()["loss"].get<double>(), val_lines.front()["loss"].get<double>())
      << val_losses;
  for (const char* k : {"loss", "precision", "recall", "threshold", "op_threshold", "op_precision",
                        "op_recall", "entries", "positives"})
    EXPECT_TRUE(val_lines[0].contains(k)) << k;
  EXPECT_EQ(val_lines[0]["entries"], 20);
  EXPECT_EQ(val_lines[0]["positives"], 10);

  EXPECT_EQ(s.train_entries, 20);
  EXPECT_EQ(s.train_positives, 10);
  EXPECT_EQ(s.train_flights, 2);
  EXPECT_EQ(s.val_flights, 2);
  EXPECT_EQ(s.val.entries, 20);
  EXPECT_GE(s.val.operating.recall(), c.validation.target_recall);
  EXPECT_NEAR(s.val.loss, s.best_val, 1e-6);  // the summary evaluates best.pt

  // The checkpoints carry the operating threshold of their own step's validation.
  for (const fs::path& ckpt : {models::best_checkpoint(out), models::last_checkpoint(out)}) {
    const models::CheckpointInfo info = models::read_checkpoint_info(ckpt);
    EXPECT_EQ(info.task_state["operating"]["step"], info.step) << ckpt;
    EXPECT_EQ(info.task_state["bank_entries"], 40);
    EXPECT_EQ(info.task_state["val_flights"].size(), 2u);
  }
  EXPECT_EQ(models::read_checkpoint_info(models::last_checkpoint(out)).step, 30);
  const double stored = models::read_checkpoint_info(models::best_checkpoint(out))
                            .task_state["operating"]["threshold"];
  EXPECT_NEAR(stored, s.val.operating.threshold, 1e-6);
  pipeline::SecondaryFilter filter = jobs::load_secondary_filter(models::best_checkpoint(out));
  EXPECT_NEAR(filter.threshold(), stored, 1e-6);
  EXPECT_EQ(filter.frames(), 2);
  EXPECT_EQ(filter.crops().size, 32);
  EXPECT_EQ(jobs::load_secondary_filter(models::best_checkpoint(out), {}, 0.25).threshold(), 0.25);

  // evaluate_classifier: the held-out flights again, and everything.
  const ClassifyEvalResult e =
      jobs::evaluate_classifier(models::best_checkpoint(out), bank_file(), "val");
  EXPECT_EQ(e.entries, 20);
  EXPECT_EQ(e.at.tp, s.val.at.tp);
  EXPECT_EQ(e.at.fp, s.val.at.fp);
  EXPECT_NEAR(e.operating.threshold, s.val.operating.threshold, 1e-6);
  EXPECT_EQ(jobs::evaluate_classifier(models::best_checkpoint(out), bank_file(), "all").entries,
            40);
  EXPECT_THROW(jobs::evaluate_classifier(models::best_checkpoint(out), bank_file(), "train"),
               Error);

  // Half the run, then a resume: the same losses; a resume with another config is refused.
  recipe::ClassifyConfig half = c;
  half.trainer.steps = 15;
  train_classify(half, bank_file(), root_ / "resumed", false);
  train_classify(c, bank_file(), root_ / "resumed", true);
  const auto resumed = read_lines(root_ / "resumed" / "metrics.jsonl", "train");
  ASSERT_EQ(resumed.size(), train_lines.size());
  for (std::size_t i = 0; i < resumed.size(); ++i)
    EXPECT_DOUBLE_EQ(resumed[i]["loss"].get<double>(), train_lines[i]["loss"].get<double>()) << i;
  recipe::ClassifyConfig other = c;
  other.loss.gamma = 1.0;
  EXPECT_THROW(train_classify(other, bank_file(), root_ / "resumed", true), Error);
  // --init: a new run from the weights.
  recipe::ClassifyConfig more = c;
  more.trainer.steps = 2;
  EXPECT_EQ(
      train_classify(more, bank_file(), root_ / "init", false, models::last_checkpoint(out)).steps,
      2);
}

TEST_F(ClassifyJob, EvaluateClassifierOnAKnownNetwork) {
  // fc weights 0, bias +5 / -5: every crop scores sigmoid(+-5), whatever it shows.
  recipe::ClassifyConfig c = smoke_config();
  const std::vector<std::string> held = {"flight0", "flight2"};
  auto write = [&](double bias, const fs::path& file) {
    models::SecondaryClassifier net(c.model);
    torch::NoGradGuard no_grad;
    net->fc->weight.zero_();
    net->fc->bias.fill_(bias);
    models::CheckpointInfo info{"classify", recipe::ClassifyConfig::kVersion, config::to_json(c), 0,
                                1e300,      Json{{"val_flights", held}}};
    models::save_checkpoint_file(file, *net, nullptr, info);
  };
  write(5.0, root_ / "plus.pt");
  write(-5.0, root_ / "minus.pt");
  const float p5 = 1.f / (1.f + std::exp(-5.f));

  const ClassifyEvalResult plus = jobs::evaluate_classifier(root_ / "plus.pt", bank_file(), "val");
  EXPECT_EQ(plus.entries, 20);  // 2 flights x 5 frames x 2
  EXPECT_EQ(plus.flights, 2);
  EXPECT_EQ(plus.positives, 10);
  EXPECT_EQ(plus.negatives, 10);
  EXPECT_EQ(plus.at.tp, 10);  // all predicted aircraft
  EXPECT_EQ(plus.at.fp, 10);
  EXPECT_DOUBLE_EQ(plus.at.precision(), 0.5);
  EXPECT_DOUBLE_EQ(plus.at.recall(), 1.0);
  EXPECT_FLOAT_EQ(float(plus.operating.threshold), p5);
  for (const float s : plus.scores) EXPECT_FLOAT_EQ(s, p5);
  // Focal loss, alpha 0.5, gamma 2: TP -0.5 (1 - p)^2 log p, FP -0.5 p^2 log(1 - p); the mean.
  const double p = 1.0 / (1.0 + std::exp(-5.0));
  const double expected =
      0.5 * (-0.5 * std::pow(1 - p, 2) * std::log(p) - 0.5 * p * p * std::log(1 - p));
  EXPECT_NEAR(plus.loss, expected, 1e-5);

  const ClassifyEvalResult minus =
      jobs::evaluate_classifier(root_ / "minus.pt", bank_file(), "val");
  EXPECT_EQ(minus.at.tp, 0);
  EXPECT_EQ(minus.at.fn, 10);
  EXPECT_EQ(minus.at.tn, 10);
  EXPECT_TRUE(std::isnan(minus.at.precision()));
  EXPECT_DOUBLE_EQ(minus.at.recall(), 0.0);
  EXPECT_NEAR(minus.operating.threshold, 1.0 - p, 1e-6);  // sigmoid(-5): recall 1 there
  EXPECT_DOUBLE_EQ(minus.operating.recall(), 1.0);
  EXPECT_TRUE(to_json(minus)["at_threshold"]["precision"].is_null());

  // No stored operating threshold: the filter falls back to validation.threshold.
  EXPECT_EQ(jobs::load_secondary_filter(root_ / "plus.pt").threshold(), c.validation.threshold);
  EXPECT_EQ(jobs::evaluate_classifier(root_ / "plus.pt", bank_file(), "all").entries, 40);
}

}  // namespace
}  // namespace airtrack::train
