// `train align` end to end on a tiny generated dataset: run folder, metrics, resume, and the
// FlowNet reloaded from its checkpoint.
#include "train/align_job.hpp"

#include <fstream>

#include <unistd.h>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "data/synth/generator.hpp"

namespace airtrack::train {
namespace {

namespace fs = std::filesystem;

int count_lines(const fs::path& file, const std::string& needle) {
  std::ifstream in(file);
  int n = 0;
  for (std::string line; std::getline(in, line);) n += line.find(needle) != std::string::npos;
  return n;
}

recipe::AlignConfig tiny_config() {
  recipe::AlignConfig c;
  c.batch_size = 2;
  c.data.val_fraction = 0.5;
  c.data.val_samples = 4;
  c.sample.patch_width = 64, c.sample.patch_height = 64;
  c.sample.real_fraction = 0.5;
  c.sample.lk.min_inliers = 10;
  c.model.trunk.blocks = {1, 1, 1, 1};
  c.model.trunk.widths = {4, 8, 8, 8};
  c.model.trunk.stem_channels = 4;
  c.model.head_channels = 8;
  c.trainer.steps = 4;
  c.trainer.steps_per_epoch = 2;
  c.trainer.log_every = 1;
  c.trainer.progress = false;
  c.reader.progress = false;
  return c;
}

TEST(AlignJob, TrainsWritesRunFolderAndResumes) {
  const fs::path root =
      fs::temp_directory_path() / ("airtrack_align_job_test_" + std::to_string(::getpid()));
  fs::remove_all(root);
  data::synth::GenerateConfig g;
  g.seed = 3;
  g.flights = 2;
  g.frames_per_flight = 4;
  g.camera.width = 320, g.camera.height = 256;
  g.output.threads = 1;
  data::synth::generate_dataset(g, root / "data", false);

  recipe::AlignConfig c = tiny_config();
  c.trainer.steps = 2;
  const AlignTrainSummary first = train_align(c, root / "data", root / "run", false);
  EXPECT_EQ(first.steps, 2);
  EXPECT_GT(first.synthetic + first.real, 0);
  for (const char* f : {"config.resolved.json", "metrics.jsonl", "loss.png", "checkpoints/last.pt",
                        "checkpoints/best.pt"})
    EXPECT_TRUE(fs::exists(root / "run" / f)) << f;
  // Without --resume a used run folder is refused.
  EXPECT_THROW(train_align(c, root / "data", root / "run", false), Error);

  c.trainer.steps = 4;
  const AlignTrainSummary second = train_align(c, root / "data", root / "run", true);
  EXPECT_EQ(second.steps, 4);
  EXPECT_EQ(count_lines(root / "run" / "metrics.jsonl", "\"train\""), 4);
  EXPECT_EQ(count_lines(root / "run" / "metrics.jsonl", "\"val\""), 2);
  EXPECT_EQ(count_lines(root / "run" / "metrics.jsonl", "fit_failed"), 2);  // val lines

  const auto back = recipe::read_config<recipe::AlignConfig>(models::last_checkpoint(root / "run"));
  models::FlowNet net = models::load_flownet(models::last_checkpoint(root / "run"), torch::kCPU);
  EXPECT_EQ(back.model.trunk.widths, c.model.trunk.widths);
  torch::NoGradGuard g2;
  EXPECT_EQ(net->forward(torch::rand({1, 2, 64, 96})).flow.sizes(),
            (std::vector<std::int64_t>{1, 2, 2, 3}));
  fs::remove_all(root);
}

}  // namespace
}  // namespace airtrack::train
