// The common trainer: LR schedule, checkpoint round trips, resume, run-folder outputs; and a
// FlowNet smoke training that lowers the loss on CPU.
#include "train/trainer.hpp"

#include <cmath>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>

#include <unistd.h>

#include <gtest/gtest.h>
#include <torch/torch.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "data/align_samples.hpp"
#include "losses/flow_loss.hpp"
#include "models/flownet.hpp"

namespace airtrack::train {
namespace {

namespace fs = std::filesystem;

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() /
                     ("airtrack_trainer_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

/// Linear regression y = x . (1, -2, 3) with a step-seeded batch, like the real jobs.
class ToyTask : public Task {
 public:
  ToyTask() {
    torch::manual_seed(0);
    model_ = torch::nn::Linear(3, 1);
  }
  std::shared_ptr<torch::nn::Module> model() override { return model_.ptr(); }
  std::map<std::string, torch::Tensor> losses(std::int64_t step) override {
    auto [x, y] = batch(step);
    const torch::Tensor l = torch::mse_loss(model_(x), y);
    return {{"loss", l}, {"twice", l * 2}};
  }
  std::map<std::string, double> evaluate() override {
    auto [x, y] = batch(-1);
    return {{"loss", torch::mse_loss(model_(x), y).item<double>()}};
  }
  std::int64_t batch_size() const override { return 8; }
  torch::nn::Linear model_{nullptr};

 private:
  static std::pair<torch::Tensor, torch::Tensor> batch(std::int64_t step) {
    std::mt19937_64 rng(std::uint64_t(step + 1000));
    std::normal_distribution<float> n;
    torch::Tensor x = torch::empty({8, 3});
    for (int i = 0; i < 24; ++i) x.data_ptr<float>()[i] = n(rng);
    const torch::Tensor w = torch::tensor({1.f, -2.f, 3.f}).view({3, 1});
    return {x, x.mm(w)};
  }
};

recipe::TrainerConfig toy_config(std::int64_t steps) {
  recipe::TrainerConfig c;
  c.steps = steps;
  c.steps_per_epoch = 3;
  c.log_every = 1;
  c.progress = false;
  c.optimizer.lr = 0.05;
  c.schedule.cycle_steps = 4;
  return c;
}

int count_lines(const fs::path& file, const std::string& needle) {
  std::ifstream in(file);
  int n = 0;
  for (std::string line; std::getline(in, line);) n += line.find(needle) != std::string::npos;
  return n;
}

TEST(Schedule, CosineWithWarmRestartsAndWarmup) {
  recipe::OptimizerConfig o;
  o.lr = 1.0;
  recipe::ScheduleConfig s;
  s.cycle_steps = 10, s.cycle_mult = 2, s.min_lr_factor = 0;
  EXPECT_NEAR(scheduled_lr(o, s, 0, 100), 1.0, 1e-12);
  EXPECT_NEAR(scheduled_lr(o, s, 5, 100), 0.5, 1e-12);   // half way down the first cycle
  EXPECT_NEAR(scheduled_lr(o, s, 10, 100), 1.0, 1e-12);  // restart
  EXPECT_NEAR(scheduled_lr(o, s, 20, 100), 0.5, 1e-12);  // second cycle is 20 steps long
  s.warmup_steps = 4;
  EXPECT_NEAR(scheduled_lr(o, s, 0, 100), 0.25, 1e-12);
  EXPECT_NEAR(scheduled_lr(o, s, 4, 100), 1.0, 1e-12);
  s.min_lr_factor = 0.1;
  s.warmup_steps = 0;
  s.cycle_steps = 0;  // one cycle over the run
  EXPECT_NEAR(scheduled_lr(o, s, 50, 100), 0.55, 1e-12);
}

TEST(LossScaler, UnscalesSkipsOnOverflowAndGrowsAfterGoodSteps) {
  // Hand-checked: gradients 4096 and -2048 scaled by 1024 come back as 4 and -2; an inf halves
  // the scale and reports a skipped step; two good steps in a row (growth_interval 2) double it.
  torch::Tensor w = torch::zeros({2}, torch::requires_grad());
  auto set_grad = [&](std::vector<float> g) { w.mutable_grad() = torch::tensor(g); };
  LossScaler s(1024.0, 2);
  set_grad({4096.f, -2048.f});
  EXPECT_TRUE(s.unscale({w}));
  EXPECT_EQ(w.grad()[0].item<float>(), 4.f);
  EXPECT_EQ(w.grad()[1].item<float>(), -2.f);
  EXPECT_EQ(s.scale(), 1024.0);  // one good step: not yet
  set_grad({1.f, std::numeric_limits<float>::infinity()});
  EXPECT_FALSE(s.unscale({w}));
  EXPECT_EQ(s.scale(), 512.0);
  set_grad({512.f, 0.f});
  EXPECT_TRUE(s.unscale({w}));
  EXPECT_EQ(w.grad()[0].item<float>(), 1.f);
  EXPECT_EQ(s.scale(), 512.0);  // the overflow reset the count
  set_grad({512.f, std::nanf("")});
  EXPECT_FALSE(s.unscale({w}));
  EXPECT_EQ(s.scale(), 256.0);
  set_grad({1.f, 1.f});
  EXPECT_TRUE(s.unscale({w}));
  set_grad({1.f, 1.f});
  EXPECT_TRUE(s.unscale({w}));
  EXPECT_EQ(s.scale(), 512.0);  // two good steps in a row
  // A parameter without a gradient is skipped, not an error.
  EXPECT_TRUE(s.unscale({torch::zeros({1}, torch::requires_grad())}));
}

TEST(Checkpoint, StringstreamRoundTripGivesIdenticalOutputs) {
  models::FlowNetOptions o;
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {4, 8, 8, 8};
  o.trunk.stem_channels = 4;
  o.head_channels = 8;
  torch::manual_seed(1);
  models::FlowNet a(o);
  // A few SGD steps so the BN running statistics and momentum buffers are not defaults.
  torch::optim::SGD opt(a->parameters(), torch::optim::SGDOptions(0.01).momentum(0.9));
  const torch::Tensor x = torch::rand({2, 2, 64, 64});
  for (int i = 0; i < 2; ++i) {
    opt.zero_grad();
    a->forward(x).flow.pow(2).mean().backward();
    opt.step();
  }
  models::CheckpointInfo info{"align", 1, Json{{"k", 3}}, 2, 0.5};
  std::stringstream s;
  models::save_checkpoint(s, *a, &opt, info);
  torch::manual_seed(2);
  models::FlowNet b(o);
  torch::optim::SGD opt_b(b->parameters(), torch::optim::SGDOptions(0.01).momentum(0.9));
  const models::CheckpointInfo back = models::load_checkpoint(s, *b, &opt_b, "test");
  EXPECT_EQ(back.kind, "align");
  EXPECT_EQ(back.step, 2);
  EXPECT_EQ(back.config["k"], 3);
  EXPECT_EQ(back.best_metric, 0.5);
  a->eval();
  b->eval();
  EXPECT_TRUE(torch::equal(a->forward(x).flow, b->forward(x).flow));
  EXPECT_TRUE(torch::equal(a->forward(x).confidence, b->forward(x).confidence));
  std::stringstream junk("not a checkpoint");
  EXPECT_THROW(models::load_checkpoint(junk, *b, nullptr, "junk"), Error);
}

TEST(Trainer, WritesRunFolderAndResumeContinuesExactly) {
  const fs::path straight = temp_dir("straight"), resumed = temp_dir("resumed");
  ToyTask ta;
  {
    Trainer t(toy_config(6), ta, straight, "toy", 1, Json{{"a", 1}});
    t.train();
    EXPECT_EQ(t.step(), 6);
  }
  for (const char* f : {"config.resolved.json", "metrics.jsonl", "loss.png", "checkpoints/last.pt",
                        "checkpoints/best.pt"})
    EXPECT_TRUE(fs::exists(straight / f)) << f;
  EXPECT_EQ(count_lines(straight / "metrics.jsonl", "\"train\""), 6);
  EXPECT_EQ(count_lines(straight / "metrics.jsonl", "\"val\""), 2);  // epochs end at 3 and 6
  EXPECT_FALSE(cv::imread((straight / "loss.png").string()).empty());
  EXPECT_EQ(models::read_checkpoint_info(models::last_checkpoint(straight)).step, 6);

  ToyTask tb;
  {
    Trainer t(toy_config(3), tb, resumed, "toy", 1, Json{{"a", 1}});
    t.train();
  }
  ToyTask tc;  // a fresh process: new model, new optimizer
  {
    Trainer t(toy_config(6), tc, resumed, "toy", 1, Json{{"a", 1}});
    t.resume();
    EXPECT_EQ(t.step(), 3);
    t.train();
    EXPECT_EQ(t.step(), 6);
  }
  EXPECT_EQ(count_lines(resumed / "metrics.jsonl", "\"train\""), 6);
  EXPECT_TRUE(torch::allclose(ta.model_->weight, tc.model_->weight, 1e-6, 1e-7));
  EXPECT_TRUE(torch::allclose(ta.model_->bias, tc.model_->bias, 1e-6, 1e-7));
  // A checkpoint of another kind is refused.
  ToyTask td;
  Trainer other(toy_config(6), td, resumed, "detect", 1, Json::object());
  EXPECT_THROW(other.resume(), Error);
  fs::remove_all(straight);
  fs::remove_all(resumed);
}

/// No validation data (data.val_fraction 0): evaluate() is empty.
class UnvalidatedTask : public ToyTask {
 public:
  std::map<std::string, double> evaluate() override { return {}; }
};

TEST(Trainer, WithoutValidationBestIsTheLastCheckpoint) {
  const fs::path dir = temp_dir("unvalidated");
  UnvalidatedTask task;
  Trainer t(toy_config(5), task, dir, "toy", 1, Json{{"a", 1}});
  t.train();
  EXPECT_EQ(count_lines(dir / "metrics.jsonl", "\"val\""), 0);
  ASSERT_TRUE(fs::exists(models::best_checkpoint(dir)));
  EXPECT_EQ(models::read_checkpoint_info(models::best_checkpoint(dir)).step, 5);
  EXPECT_EQ(models::read_checkpoint_info(models::last_checkpoint(dir)).step, 5);
  const TrainOutcome o = t.outcome();
  EXPECT_EQ(o.steps, 5);
  EXPECT_TRUE(std::isnan(o.best_val));
  EXPECT_TRUE(o.last_val.empty());
  fs::remove_all(dir);
}

TEST(Trainer, ResumeRefusesAnotherConfigButAllowsMoreSteps) {
  const fs::path dir = temp_dir("config");
  ToyTask ta;
  {
    Trainer t(toy_config(3), ta, dir, "toy", 1, Json{{"a", 1}, {"trainer", {{"steps", 3}}}});
    t.train();
  }
  ToyTask tb;
  Trainer longer(toy_config(6), tb, dir, "toy", 1, Json{{"a", 1}, {"trainer", {{"steps", 6}}}});
  EXPECT_NO_THROW(longer.resume());
  ToyTask tc;
  Trainer changed(toy_config(6), tc, dir, "toy", 1, Json{{"a", 2}, {"trainer", {{"steps", 6}}}});
  try {
    changed.resume();
    ADD_FAILURE() << "resume with a changed config must fail";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--resume: a differs"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(Trainer, FirstDifferenceNamesTheKeyPath) {
  const Json a{{"x", 1}, {"m", {{"blocks", {1, 2}}, {"w", 3}}}, {"trainer", {{"steps", 5}}}};
  Json b = a;
  EXPECT_EQ(first_difference(a, b, {}), "");
  b["trainer"]["steps"] = 9;
  EXPECT_EQ(first_difference(a, b, {}), "trainer.steps");
  EXPECT_EQ(first_difference(a, b, {"trainer.steps"}), "");
  b["m"]["blocks"] = {1, 3};
  EXPECT_EQ(first_difference(a, b, {"trainer.steps"}), "m.blocks");
  b = a;
  b["extra"] = true;
  EXPECT_EQ(first_difference(a, b, {}), "extra");
}

TEST(Trainer, KeysAddedAreThePathsOnlyTheNewConfigHas) {
  const Json before{{"x", 1}, {"m", {{"w", 3}}}, {"list", {1, 2}}};
  Json now = before;
  EXPECT_TRUE(keys_added(before, now).empty());
  now["m"]["lk"] = {{"retry", true}};
  now["y"] = 2;
  now["list"] = {1, 2, 3};  // a changed value, not an added key
  EXPECT_EQ(keys_added(before, now), (std::vector<std::string>{"m.lk", "y"}));
  EXPECT_TRUE(keys_added(now, before).empty());  // removed keys are first_difference's
}

/// A run saved by an airtrack whose config lacked a field resumes under one that has it (the
/// field at its default, with a warning); a changed value is still refused.
TEST(Trainer, ResumeAcceptsFieldsAddedSinceTheRun) {
  const fs::path dir = temp_dir("added");
  ToyTask ta;
  {
    Trainer t(toy_config(3), ta, dir, "toy", 1, Json{{"a", {{"b", 1}}}});
    t.train();
  }
  ToyTask tb;
  Trainer newer(toy_config(6), tb, dir, "toy", 1, Json{{"a", {{"b", 1}, {"c", true}}}});
  EXPECT_NO_THROW(newer.resume());
  ToyTask tc;
  Trainer changed(toy_config(6), tc, dir, "toy", 1, Json{{"a", {{"b", 2}, {"c", true}}}});
  EXPECT_THROW(changed.resume(), Error);
  fs::remove_all(dir);
}

TEST(Trainer, InitFromLoadsWeightsOnlyAndChecksTheKind) {
  const fs::path src = temp_dir("init_src"), dst = temp_dir("init_dst");
  ToyTask ta;
  {
    Trainer t(toy_config(3), ta, src, "toy", 1, Json::object());
    t.train();
  }
  ToyTask tb;
  Trainer t(toy_config(3), tb, dst, "toy", 1, Json::object());
  t.init_from(models::last_checkpoint(src));
  EXPECT_EQ(t.step(), 0);  // a new run
  EXPECT_TRUE(torch::equal(ta.model_->weight, tb.model_->weight));
  ToyTask tc;
  Trainer other(toy_config(3), tc, dst, "detect", 1, Json::object());
  EXPECT_THROW(other.init_from(models::last_checkpoint(src)), Error);
  fs::remove_all(src);
  fs::remove_all(dst);
}

/// Returns NaN from step `bad_step` on; keeps a counter in its checkpointed state.
class NanTask : public ToyTask {
 public:
  std::map<std::string, torch::Tensor> losses(std::int64_t step) override {
    auto l = ToyTask::losses(step);
    if (step >= 4) l["loss"] = l["loss"] * std::nan("");
    return l;
  }
  Json state() const override { return Json{{"seen", 7}}; }
  void restore(const Json& s) override { restored = s.value("seen", 0); }
  int restored = 0;
};

TEST(Trainer, NanLossStopsAndKeepsTheLastGoodCheckpoint) {
  const fs::path dir = temp_dir("nan");
  NanTask ta;
  Trainer t(toy_config(6), ta, dir, "toy", 1, Json::object());
  try {
    t.train();
    ADD_FAILURE() << "a NaN loss must stop the run";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("loss is nan at step 4"), std::string::npos) << what;
    EXPECT_NE(what.find("(step 3)"), std::string::npos) << what;
  }
  EXPECT_EQ(t.step(), 4);
  const models::CheckpointInfo info = models::read_checkpoint_info(models::last_checkpoint(dir));
  EXPECT_EQ(info.step, 3);  // the epoch-end checkpoint before the bad step
  EXPECT_EQ(info.task_state["seen"], 7);
  NanTask tb;
  Trainer r(toy_config(6), tb, dir, "toy", 1, Json::object());
  r.resume();
  EXPECT_EQ(tb.restored, 7);
  fs::remove_all(dir);
}

TEST(Trainer, AdamOptimizerLowersTheToyLoss) {
  const fs::path dir = temp_dir("adam");
  ToyTask ta;
  // Adam moves each weight by about lr a step; (1, -2, 3) is ~3 away from the init, so 60 steps
  // of one cosine cycle from 0.2 (mean lr ~0.1) reach it.
  recipe::TrainerConfig c = toy_config(60);
  c.schedule.cycle_steps = 0;
  c.optimizer.type = "adam";
  c.optimizer.lr = 0.2;
  c.optimizer.weight_decay = 0;
  Trainer t(c, ta, dir, "toy", 1, Json::object());
  t.train();
  EXPECT_LT(t.last_losses().at("loss"), 1.0);  // starts near 14 (|w|^2 of (1,-2,3))
  fs::remove_all(dir);
}

TEST(FlowNetSmoke, FewStepsOnCpuLowerTheLoss) {
  // Tiny FlowNet, 64x64 synthetic affine pairs of a textured image: the loss on the training
  // batch falls within a few SGD steps (paper III-A's loss), for either matching.
  cv::Mat frame(256, 320, CV_8UC1);
  cv::RNG r(4);
  r.fill(frame, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(frame, frame, cv::Size(0, 0), 3.0);
  cv::normalize(frame, frame, 0, 255, cv::NORM_MINMAX);
  data::AlignSampleParams sp;
  sp.patch_width = 64, sp.patch_height = 64;
  sp.translation_sigma_px = 4;
  data::AlignSampler sampler(sp);
  std::mt19937_64 rng(0);
  std::vector<torch::Tensor> in, fl, va;
  for (int i = 0; i < 8; ++i) {
    data::AlignSample s = sampler.synthetic(frame, rng);
    auto img = [](const cv::Mat& m) {
      return torch::from_blob(m.data, {m.rows, m.cols}, torch::kUInt8).to(torch::kFloat) / 255;
    };
    in.push_back(torch::stack({img(s.cur), img(s.prev)}));
    fl.push_back(
        torch::from_blob(s.flow.data, {2, 2, 2}, torch::kFloat).permute({2, 0, 1}).clone());
    va.push_back(torch::from_blob(s.valid.data, {1, 2, 2}, torch::kFloat).clone());
  }
  const torch::Tensor x = torch::stack(in), tf = torch::stack(fl), tv = torch::stack(va);
  // Both matchings: the paper's stack and the presets' correlation (smoke preset's shape).
  for (const std::string matching : {"stack", "correlation"}) {
    models::FlowNetOptions o;
    o.trunk.blocks = {1, 1, 1, 1};
    o.trunk.widths = {8, 16, 16, 32};
    o.trunk.stem_channels = 8;
    o.head_channels = 16;
    o.flow_scale = 4;
    o.matching = matching;
    if (matching == "correlation") {
      o.input_norm = "local";
      o.contrast_window = 15;
      o.max_displacement = 2;
      o.feature_channels = 16;
    }
    torch::manual_seed(0);
    models::FlowNet net(o);
    torch::optim::SGD opt(net->parameters(), torch::optim::SGDOptions(0.02).momentum(0.9));
    auto loss = [&] {
      const models::FlowNetOutput out = net->forward(x);
      return losses::flow_loss(out.flow, out.confidence, tf, tv).total;
    };
    const double first = loss().item<double>();
    for (int i = 0; i < 15; ++i) {
      opt.zero_grad();
      const torch::Tensor l = loss();
      l.backward();
      torch::nn::utils::clip_grad_norm_(net->parameters(), 10.0);
      opt.step();
    }
    const double last = loss().item<double>();
    EXPECT_LT(last, 0.7 * first) << matching << ": first " << first << " last " << last;
  }
}

}  // namespace
}  // namespace airtrack::train
