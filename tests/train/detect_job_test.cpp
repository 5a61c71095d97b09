// `train detect` end to end on a tiny generated dataset: the run folder, the loss falling, the
// bank, validation metrics, an exact resume and the detector reloaded from its checkpoint.
#include "train/detect_job.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <tuple>

#include <unistd.h>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "data/aot.hpp"
#include "data/hard_negative_bank.hpp"
#include "data/split.hpp"
#include "data/synth/generator.hpp"
#include "jobs/eval_detect.hpp"
#include "pipeline/aligner.hpp"
#include "pipeline/frame_detector.hpp"
#include "tests/train/fixtures.hpp"
#include "train/classify_job.hpp"
#include "train/detect_source.hpp"

namespace airtrack::train {
namespace {

namespace fs = std::filesystem;

using testing::read_lines;

class DetectJob : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("airtrack_detect_job_test_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    data::synth::GenerateConfig g;
    g.seed = 5;
    g.flights = 2;
    g.frames_per_flight = 6;
    g.camera.width = 256, g.camera.height = 192;
    g.intruders.min_per_flight = 2, g.intruders.max_per_flight = 2;
    g.output.threads = 1;
    data::synth::generate_dataset(g, root_ / "data", false);
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  static recipe::DetectConfig tiny() {
    recipe::DetectConfig c;
    c.batch_size = 4;
    c.data.val_fraction = 0.5;
    c.data.val_crops = 2;
    c.data.val_frames = 2;
    c.data.prefetch_batches = 2;
    c.crops.width = 64, c.crops.height = 64;
    c.model.backbone.preset = "tiny";
    c.model.head.head_channels = 8;
    c.validation.metrics.score_threshold = 0.3;
    c.trainer.steps = 6;
    c.trainer.steps_per_epoch = 3;
    c.trainer.log_every = 1;
    c.trainer.progress = false;
    c.trainer.optimizer.lr = 0.01;
    c.trainer.optimizer.grad_clip_norm = 10;
    // A fixed cycle, so the schedule of the first steps does not depend on the run's length
    // (the half run below must see the same learning rates as the whole one).
    c.trainer.schedule.cycle_steps = 4;
    c.reader.progress = false;
    return c;
  }

  /// The fixture's train split as the trainer's DetSource sees it, with its aligner.
  struct TrainSource {
    explicit TrainSource(const recipe::DetectConfig& c, const fs::path& root = root_ / "data")
        : train(data::select_split(data::read_aot(root, c.reader), "train", c.split(), "data")),
          aligner(pipeline::make_aligner(c.alignment, c10::Device(c10::kCPU))),
          source(train, c, aligner.get()) {}
    data::Dataset train;
    std::unique_ptr<pipeline::Aligner> aligner;
    DetSource source;
  };

  static fs::path root_;
};

fs::path DetectJob::root_;

TEST_F(DetectJob, TrainsWritesRunFolderAndResumesExactly) {
  const recipe::DetectConfig c = tiny();
  const DetectTrainSummary s = train_detect(c, root_ / "data", root_ / "straight", false);
  EXPECT_EQ(s.steps, 6);
  for (const char* f : {"config.resolved.json", "metrics.jsonl", "loss.png", "checkpoints/last.pt",
                        "checkpoints/best.pt", "hard_negatives.bank", "log.txt"})
    EXPECT_TRUE(fs::exists(root_ / "straight" / f)) << f;
  const auto train_lines = read_lines(root_ / "straight" / "metrics.jsonl", "train");
  ASSERT_EQ(train_lines.size(), 6u);
  for (const char* k : {"loss", "heatmap", "size", "offset", "track", "distance", "lr"})
    EXPECT_TRUE(train_lines[0].contains(k)) << k;
  const auto val_lines = read_lines(root_ / "straight" / "metrics.jsonl", "val");
  ASSERT_EQ(val_lines.size(), 2u);  // epochs end at 3 and 6
  for (const char* k : {"loss", "precision", "recall", "fppi", "bank_size"})
    EXPECT_TRUE(val_lines[0].contains(k)) << k;
  EXPECT_EQ(val_lines[0]["val_frames"], 2);

  // Half the run, then a new process resumes it: the next steps' losses are identical.
  recipe::DetectConfig half = c;
  half.trainer.steps = 3;
  train_detect(half, root_ / "data", root_ / "resumed", false);
  train_detect(c, root_ / "data", root_ / "resumed", true);
  const auto resumed = read_lines(root_ / "resumed" / "metrics.jsonl", "train");
  ASSERT_EQ(resumed.size(), 6u);
  for (std::size_t i = 0; i < 6; ++i)
    EXPECT_DOUBLE_EQ(resumed[i]["loss"].get<double>(), train_lines[i]["loss"].get<double>())
        << "step " << i + 1;

  // A resume with another config is refused; --init starts a new run from the weights.
  recipe::DetectConfig other = c;
  other.loss.size = 0.5;
  EXPECT_THROW(train_detect(other, root_ / "data", root_ / "resumed", true), Error);
  recipe::DetectConfig more = c;
  more.trainer.steps = 2;
  const auto init = train_detect(more, root_ / "data", root_ / "init", false,
                                 models::last_checkpoint(root_ / "straight"));
  EXPECT_EQ(init.steps, 2);

  // eval detect on the run's held-out flight: every (t-1, t) pair of its 6 frames is a frame.
  jobs::DetectEvalOptions eo;
  eo.max_frames = 0;
  const jobs::DetectEvalResult e =
      jobs::evaluate_detector(models::last_checkpoint(root_ / "straight"), root_ / "data", eo);
  EXPECT_EQ(e.flights, 1);
  EXPECT_EQ(e.metrics.frames, 5);
  EXPECT_EQ(e.metrics.flights, 1);  // its frames grouped by flight for the flight intervals
  EXPECT_EQ(e.metrics.score_threshold, 0.3);  // the config's validation threshold
  ASSERT_EQ(e.sweep.size(), 9u);              // 0.1 .. 0.9 (decode threshold 0.1)
  for (std::size_t i = 1; i < e.sweep.size(); ++i) {
    EXPECT_GT(e.sweep[i].score_threshold, e.sweep[i - 1].score_threshold);
    EXPECT_EQ(e.sweep[i].truth, e.metrics.truth);  // the same objects at every threshold
    EXPECT_LE(e.sweep[i].true_positives, e.sweep[i - 1].true_positives);  // never finds more
    EXPECT_LE(e.sweep[i].false_positives, e.sweep[i - 1].false_positives);
  }
  EXPECT_EQ(to_json(e)["sweep"].size(), 9u);
  EXPECT_FALSE(e.has_sc);
  EXPECT_FALSE(to_json(e).contains("sc_on"));

  // SC on with classifiers of known output (fc 0, bias +-5; no stored operating threshold, so
  // validation.threshold 0.5): +5 keeps every detection, -5 rejects every one.
  auto classifier = [&](double bias, const std::string& name) {
    testing::write_constant_classifier(root_ / name, bias);
    return (root_ / name).string();
  };
  eo.classifier = classifier(5.0, "keep.pt");
  const jobs::DetectEvalResult keep =
      jobs::evaluate_detector(models::last_checkpoint(root_ / "straight"), root_ / "data", eo);
  ASSERT_TRUE(keep.has_sc);
  EXPECT_EQ(keep.classifier_threshold, 0.5);
  ASSERT_EQ(keep.sc_on_sweep.size(), keep.sweep.size());
  for (std::size_t i = 0; i < keep.sweep.size(); ++i) {
    EXPECT_EQ(keep.sc_on_sweep[i].detections, keep.sweep[i].detections);
    EXPECT_EQ(keep.sc_on_sweep[i].true_positives, keep.sweep[i].true_positives);
  }
  EXPECT_EQ(to_json(keep)["sc_on"]["sweep"].size(), 9u);
  eo.classifier = classifier(-5.0, "reject.pt");
  const jobs::DetectEvalResult reject =
      jobs::evaluate_detector(models::last_checkpoint(root_ / "straight"), root_ / "data", eo);
  EXPECT_GT(reject.sweep.front().detections, 0);
  EXPECT_EQ(reject.sc_on_sweep.front().detections, 0);
  EXPECT_EQ(reject.sc_on.true_positives, 0);
  EXPECT_EQ(reject.sc_on.truth, reject.metrics.truth);
  EXPECT_NE(jobs::format_sweep(reject.sweep, reject.sc_on_sweep).find("SC on"), std::string::npos);
  eo.classifier.clear();

  // The cascade (--secondary), the primary as its own secondary on 2 crops of 64 px around its
  // top peaks: the same objects, detections only from those crops (each decoded to at most the
  // config's top_k); with primary_threshold 1 no peak gets a crop, so nothing is found.
  const fs::path straight = models::last_checkpoint(root_ / "straight");
  eo.secondary = straight.string();
  eo.cascade.crop_size = 64;
  eo.cascade.top_k = 2;
  const jobs::DetectEvalResult cascade = jobs::evaluate_detector(straight, root_ / "data", eo);
  EXPECT_EQ(cascade.metrics.truth, e.metrics.truth);
  EXPECT_EQ(cascade.metrics.frames, 5);
  ASSERT_EQ(cascade.sweep.size(), 9u);
  EXPECT_GT(cascade.sweep.front().detections, 0);
  EXPECT_LE(cascade.sweep.front().detections, 5 * 2 * tiny().validation.decode.top_k);
  EXPECT_EQ(to_json(cascade)["secondary"], straight.string());
  EXPECT_EQ(to_json(cascade)["cascade"]["crop_size"], 64);
  EXPECT_EQ(to_json(cascade)["cascade"]["top_k"], 2);
  EXPECT_FALSE(to_json(e).contains("cascade"));
  eo.cascade.primary_threshold = 1.0;
  const jobs::DetectEvalResult none = jobs::evaluate_detector(straight, root_ / "data", eo);
  EXPECT_EQ(none.metrics.truth, e.metrics.truth);
  for (const eval::DetectionMetrics& m : none.sweep) EXPECT_EQ(m.detections, 0);
  eo.secondary.clear();
  eo.split = "all";
  EXPECT_EQ(jobs::evaluate_detector(models::last_checkpoint(root_ / "straight"), root_ / "data", eo)
                .flights,
            2);

  const fs::path last = models::last_checkpoint(root_ / "straight");
  const auto back = recipe::read_config<recipe::DetectConfig>(last);
  models::Detector net = models::load_detector(last, torch::kCPU);
  EXPECT_EQ(back.model.backbone.preset, "tiny");
  const models::DetectorOutput out = net->forward(torch::rand({1, 2, 64, 96}));
  EXPECT_EQ(out.heatmap.sizes(), (std::vector<std::int64_t>{1, 1, 8, 12}));
}

TEST_F(DetectJob, SmokeTrainingLowersTheLoss) {
  recipe::DetectConfig c = tiny();
  c.crops.width = 96, c.crops.height = 96;
  c.crops.random = 0.25, c.crops.hard_negative = 0.25, c.crops.positive = 0.5;
  c.data.val_crops = 0, c.data.val_frames = 0;
  c.trainer.steps = 40;
  c.trainer.steps_per_epoch = 10;
  c.trainer.log_every = 5;
  c.trainer.schedule.cycle_steps = 0;  // one cosine cycle over the run
  const DetectTrainSummary s = train_detect(c, root_ / "data", root_ / "smoke", false);
  const auto lines = read_lines(root_ / "smoke" / "metrics.jsonl", "train");
  ASSERT_EQ(lines.size(), 8u);
  // Each line averages 5 steps; compare the first 10 steps with the last 10.
  const double first = (lines[0]["loss"].get<double>() + lines[1]["loss"].get<double>()) / 2;
  const double last = (lines[6]["loss"].get<double>() + lines[7]["loss"].get<double>()) / 2;
  EXPECT_LT(last, 0.7 * first) << "first " << first << " last " << last;
  EXPECT_EQ(data::HardNegativeBank(root_ / "smoke" / "hard_negatives.bank").size(), s.bank_size);
}

TEST_F(DetectJob, AMinedBanksFalsePositivesJoinTheHardNegatives) {
  recipe::DetectConfig c = tiny();
  c.trainer.steps = 3;
  const data::Dataset ds = data::read_aot(root_ / "data");
  data::SplitParams sp;
  sp.val_fraction = c.data.val_fraction;
  sp.seed = std::uint64_t(c.seed);
  const data::Split split = data::split_flights(ds, sp);
  const std::string train_id = ds.flights[std::size_t(split.train.at(0))].id;
  const std::string val_id = ds.flights[std::size_t(split.val.at(0))].id;
  auto entry = [](const std::string& flight, int frame, data::MinedLabel label) {
    data::MinedDetection e;
    e.flight_id = flight;
    e.frame = frame;
    e.box = {40, 30, 6, 6};
    e.label = label;
    return e;
  };
  const fs::path mined = root_ / "mined.bank";
  {
    data::HardNegativeBank bank(mined);
    // Kept: the train flight's false positives. Left out: a true positive, a false positive of
    // the held-out flight.
    bank.add({entry(train_id, 1, data::MinedLabel::kFalsePositive),
              entry(train_id, 2, data::MinedLabel::kTruePositive),
              entry(val_id, 1, data::MinedLabel::kFalsePositive),
              entry(train_id, 3, data::MinedLabel::kFalsePositive)});
  }
  const DetectTrainSummary s =
      train_detect(c, root_ / "data", root_ / "mined_run", false, std::nullopt, torch::kCPU, mined);
  EXPECT_EQ(s.mined_size, 2u);
  // A resume reads the bank named in the checkpoint, only the entries the run saw.
  {
    data::HardNegativeBank bank(mined);
    bank.add({entry(train_id, 4, data::MinedLabel::kFalsePositive)});
  }
  c.trainer.steps = 4;
  EXPECT_EQ(train_detect(c, root_ / "data", root_ / "mined_run", true).mined_size, 2u);
  EXPECT_THROW(train_detect(c, root_ / "data", root_ / "x", false, std::nullopt, torch::kCPU,
                            root_ / "missing.bank"),
               Error);
}

TEST_F(DetectJob, LoaderBatchesDoNotDependOnTheNumberOfWorkers) {
  // Each step's batch is a function of (seed, step): 1 worker and 3 workers racing each other
  // hand the trainer the same inputs and targets, in step order.
  recipe::DetectConfig c = tiny();
  c.crops.random = 0.5, c.crops.hard_negative = 0, c.crops.positive = 0.5;
  c.data.loader_threads = 1;
  const LoaderProbe one = probe_detect_loader(c, root_ / "data", 5, true);
  c.data.loader_threads = 3;
  c.data.prefetch_batches = 5;
  const LoaderProbe three = probe_detect_loader(c, root_ / "data", 5, true);
  ASSERT_EQ(one.inputs.size(), 5u);
  ASSERT_EQ(three.inputs.size(), 5u);
  EXPECT_EQ(one.samples, 5 * c.batch_size);
  EXPECT_GT(one.samples_per_s, 0);
  for (std::size_t s = 0; s < 5; ++s) {
    EXPECT_EQ(one.inputs[s].sizes(), torch::IntArrayRef({4, 2, 64, 64}));
    EXPECT_TRUE(torch::equal(one.inputs[s], three.inputs[s])) << "step " << s;
    EXPECT_TRUE(torch::equal(one.heatmaps[s], three.heatmaps[s])) << "step " << s;
  }
  // Not one batch repeated: the steps draw different crops, some of them with an object.
  EXPECT_FALSE(torch::equal(one.inputs[0], one.inputs[1]));
  double peak = 0;
  for (const auto& h : one.heatmaps) peak = std::max(peak, h.max().item<double>());
  EXPECT_EQ(peak, 1.0);
}

TEST_F(DetectJob, ScaledCropsCarryTheirScaleAndTargetsOfTheResizedFrame) {
  // crops.scale_*: every crop zoomed in by 2, so each object in it is twice its frame size, in
  // the truth the miner matches against and in the size target the loss regresses.
  recipe::DetectConfig c = tiny();
  c.crops.random = 0, c.crops.hard_negative = 0, c.crops.positive = 1;
  c.crops.scale_probability = 1, c.crops.scale_min = 2, c.crops.scale_max = 2;
  TrainSource train(c);
  DetSource& source = train.source;
  const DetBatch b = source.batch(0, {}, Shard{0, c.batch_size});
  ASSERT_EQ(b.crops.size(), std::size_t(c.batch_size));
  int checked = 0;
  for (std::size_t i = 0; i < b.crops.size(); ++i) {
    const CropInfo& crop = b.crops[i];
    EXPECT_EQ(crop.window.scale, 2.0);
    std::vector<data::Object> objects;
    for (const data::Object& o : source.frame(crop.flight, crop.frame).objects)
      if (o.box.area() > 0) objects.push_back(o);
    ASSERT_EQ(crop.truth.size(), objects.size());
    for (std::size_t k = 0; k < objects.size(); ++k) {
      EXPECT_DOUBLE_EQ(crop.truth[k].w, 2 * objects[k].box.w);
      EXPECT_DOUBLE_EQ(crop.truth[k].x, 2 * objects[k].box.x - crop.window.rect.x);
    }
    // A positive crop holds its object: its size target (cells of 8 px) is the doubled box.
    ASSERT_GT(b.targets.reg_mask[std::int64_t(i)][0].item<float>(), 0);
    const float w = b.targets.size[std::int64_t(i)][0][0].item<float>();
    bool found = false;
    for (const Box& t : crop.truth)
      found = found || std::abs(w - std::max(t.w, c.targets.min_box_px) / 8) < 1e-4;
    EXPECT_TRUE(found) << "crop " << i << ": size target " << w;
    ++checked;
  }
  EXPECT_EQ(checked, c.batch_size);
}

TEST_F(DetectJob, PositiveOnlyScalingZoomsThePositiveCropsAlone) {
  // crops.scale_crops "positive": half the batch around aircraft, zoomed by 2; the random half
  // at the frame's own scale, as the chain sees its background.
  recipe::DetectConfig c = tiny();
  c.crops.random = 0.5, c.crops.hard_negative = 0, c.crops.positive = 0.5;
  c.crops.scale_probability = 1, c.crops.scale_min = 2, c.crops.scale_max = 2;
  c.crops.scale_crops = "positive";
  TrainSource train(c);
  DetSource& source = train.source;
  const DetBatch b = source.batch(0, {}, Shard{0, c.batch_size});
  int positives = 0;
  for (const CropInfo& crop : b.crops) {
    const bool positive = crop.kind == data::CropKind::kPositive;
    positives += positive;
    EXPECT_EQ(crop.window.scale, positive ? 2.0 : 1.0);
  }
  EXPECT_EQ(positives, c.batch_size / 2);
}

TEST_F(DetectJob, PositiveCropsPickTheirAircraftBySizeToThePower) {
  // crops.positive_size_power p: a positive crop is cut around aircraft i with probability
  // side_i^p / sum (side: the box's longer side, px). Each aircraft of the train split (frame,
  // index among the frame's boxes) is counted over 512 positive crops, at p 0 and 8.
  recipe::DetectConfig c = tiny();
  c.batch_size = 64;
  c.crops.random = 0, c.crops.hard_negative = 0, c.crops.positive = 1;
  // Four aircraft a flight from 80 m to 2.5 km: a few px to tens of px.
  data::synth::GenerateConfig g = testing::tiny_flights();
  g.intruders.min_per_flight = 4, g.intruders.max_per_flight = 4;
  g.intruders.min_range_m = 80, g.intruders.max_range_m = 2500;
  g.intruders.drone_weight = 0;
  const fs::path root = root_ / "sizes";
  data::synth::generate_dataset(g, root, false);
  using Key = std::tuple<int, int, int>;  // flight, frame, index among its boxes
  auto shares = [&](double power, std::map<Key, double>& expected) {
    c.crops.positive_size_power = power;
    TrainSource train(c, root);
    DetSource& source = train.source;
    double total = 0;
    for (const data::FramePair& fp : source.pairs()) {
      int k = 0;
      for (const data::Object& o : source.frame(fp.flight, fp.cur).objects)
        if (o.box.area() > 0) {
          const double w = std::pow(std::max({o.box.w, o.box.h, 1.0}), power);
          expected[{fp.flight, fp.cur, k++}] = w;
          total += w;
        }
    }
    for (auto& [key, w] : expected) w /= total;
    std::map<Key, double> observed;
    int n = 0;
    for (std::int64_t step = 0; step < 8; ++step)
      for (const CropInfo& crop : source.batch(step, {}, Shard{0, c.batch_size}).crops) {
        EXPECT_EQ(crop.kind, data::CropKind::kPositive);
        EXPECT_TRUE(crop.target >= 0 && std::size_t(crop.target) < crop.truth.size());
        observed[{crop.flight, crop.frame, crop.target}] += 1;
        ++n;
      }
    for (auto& [key, count] : observed) count /= n;
    return observed;
  };
  std::map<Key, double> uniform, weighted;
  const std::map<Key, double> uniform_seen = shares(0, uniform);
  const std::map<Key, double> weighted_seen = shares(8, weighted);
  ASSERT_GE(uniform.size(), 4u);
  double largest_change = 0;
  for (const auto& [key, p] : uniform) {
    // Every pick is one of the positives, at its share within 4 binomial deviations.
    for (const auto& [expected, seen] :
         {std::pair{&uniform, &uniform_seen}, std::pair{&weighted, &weighted_seen}}) {
      const double q = expected->at(key), f = seen->count(key) ? seen->at(key) : 0.0;
      EXPECT_NEAR(f, q, 4 * std::sqrt(q * (1 - q) / 512) + 1e-9)
          << "flight " << std::get<0>(key) << " frame " << std::get<1>(key);
    }
    largest_change = std::max(largest_change, std::abs(weighted.at(key) - p));
  }
  EXPECT_LE(uniform_seen.size(), uniform.size());
  EXPECT_LE(weighted_seen.size(), weighted.size());
  // The set's aircraft differ in size: size^8 moves a share of over 0.2.
  EXPECT_GT(largest_change, 0.2);
}

TEST_F(DetectJob, ATrainingLogsTheShareOfTimeSpentWaitingForData) {
  recipe::DetectConfig c = tiny();
  c.data.val_crops = 0, c.data.val_frames = 0;
  c.trainer.steps = 4;
  c.trainer.log_every = 2;
  train_detect(c, root_ / "data", root_ / "wait", false);
  const auto lines = read_lines(root_ / "wait" / "metrics.jsonl", "train");
  ASSERT_EQ(lines.size(), 2u);
  for (const auto& l : lines) {
    ASSERT_TRUE(l.contains("data_wait_fraction")) << l.dump();
    EXPECT_GE(l["data_wait_fraction"].get<double>(), 0.0);
    EXPECT_LE(l["data_wait_fraction"].get<double>(), 1.0);
  }
  // The first window includes the wait for the very first batch, which nothing prefetched.
  EXPECT_GT(lines[0]["data_wait_fraction"].get<double>(), 0.0);
}

TEST_F(DetectJob, SplitSeedHoldsOutTheSameFlightsWhateverTheRunSeed) {
  const data::Dataset all = data::read_aot(root_ / "data", tiny().reader);
  auto val_flight = [&](std::int64_t seed, std::int64_t split_seed) {
    recipe::DetectConfig c = tiny();
    c.seed = seed;
    c.data.split_seed = split_seed;
    const data::Dataset v = data::select_split(all, "val", c.split(), "test");
    EXPECT_EQ(v.flights.size(), 1u);
    return v.flights.at(0).id;
  };
  bool seed_moves_it = false;
  for (std::int64_t seed = 0; seed < 10; ++seed) {
    EXPECT_EQ(val_flight(seed, 7), val_flight(7, -1)) << "seed " << seed;
    seed_moves_it |= val_flight(seed, -1) != val_flight(7, -1);
  }
  EXPECT_TRUE(seed_moves_it) << "without split_seed the run seed picks the held-out flight";
}

TEST_F(DetectJob, ValidateRejectsInconsistentConfigs) {
  recipe::DetectConfig c = tiny();
  c.alignment.mode = "flownet";  // without a checkpoint
  EXPECT_THROW(validate(c), Error);
  c = tiny();
  c.targets.stride = 4;
  EXPECT_THROW(validate(c), Error);
  c = tiny();
  c.crops.random = 0.9;  // shares no longer sum to 1
  EXPECT_THROW(validate(c), Error);
}

TEST(DetectPresets, TheSecondaryIsThePrimaryOnWhatTheCascadeFeedsIt) {
  // bench/quality.sh trains the cascade's secondary from the last primary (--init) on crops around
  // aircraft and the primary's mined false positives: the same network, the same held-out
  // flights (the bank holds the primary's train flights only) and no random crops.
  const auto primary = config::load<recipe::DetectConfig>(fs::path("configs/detect/default.json"));
  const auto secondary =
      config::load<recipe::DetectConfig>(fs::path("configs/detect/secondary.json"));
  EXPECT_EQ(config::to_json(secondary.model), config::to_json(primary.model));
  EXPECT_EQ(secondary.split().seed, primary.split().seed);
  EXPECT_EQ(secondary.split().val_fraction, primary.split().val_fraction);
  EXPECT_EQ(secondary.crops.random, 0.0);
  EXPECT_EQ(secondary.crops.hard_negative, 0.5);
  EXPECT_EQ(secondary.crops.positive, 0.5);
  EXPECT_EQ(secondary.crops.width, primary.crops.width);
  EXPECT_NO_THROW(data::validate(secondary.crops));
  EXPECT_NO_THROW(validate(secondary));
}

}  // namespace
}  // namespace airtrack::train
