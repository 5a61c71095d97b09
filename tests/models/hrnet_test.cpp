// HRNet backbone and the Detector (paper III-B): shapes on odd sizes, official parameter count
// and keys, preset checks, save/load, head initialisation.
#include "models/hrnet.hpp"

#include <sstream>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "models/detector.hpp"

namespace airtrack::models {
namespace {

using Shape = std::vector<std::int64_t>;

HRNetOptions preset(const std::string& name) {
  HRNetOptions o;
  o.preset = name;
  return o;
}

std::int64_t count(torch::nn::Module& m) {
  std::int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

/// The config error `o` raises, or "" when it raises none.
std::string config_problem(const HRNetOptions& o) {
  try {
    hrnet_stages(o);
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kConfig);
    return e.what();
  }
  return "";
}

TEST(HRNet, TinyBranchesOnOddSizesAreCeilOfStrides) {
  torch::manual_seed(0);
  HRNet net(preset("tiny"));
  EXPECT_EQ(net->out_channels(), (Shape{8, 16, 32}));
  // 100x75: ceil(100/4) = 25, ceil(75/4) = 19; then ceil(/2): 13x10, 7x5.
  auto b = net->forward(torch::rand({1, 2, 100, 75}));
  ASSERT_EQ(b.size(), 3u);
  EXPECT_EQ(b[0].sizes(), (Shape{1, 8, 25, 19}));
  EXPECT_EQ(b[1].sizes(), (Shape{1, 16, 13, 10}));
  EXPECT_EQ(b[2].sizes(), (Shape{1, 32, 7, 5}));
  // 67x129: 17x33, 9x17, 5x9.
  b = net->forward(torch::rand({2, 2, 67, 129}));
  EXPECT_EQ(b[0].sizes(), (Shape{2, 8, 17, 33}));
  EXPECT_EQ(b[1].sizes(), (Shape{2, 16, 9, 17}));
  EXPECT_EQ(b[2].sizes(), (Shape{2, 32, 5, 9}));
  EXPECT_THROW(net->forward(torch::rand({1, 3, 32, 32})), c10::Error);
}

TEST(HRNet, W18SmallV2BranchesOnOddSize) {
  torch::manual_seed(0);
  HRNet net;  // w18_small_v2 is the default
  torch::NoGradGuard g;
  // 67x129: 17x33, 9x17, 5x9, 3x5.
  const auto b = net->forward(torch::rand({1, 2, 67, 129}));
  ASSERT_EQ(b.size(), 4u);
  EXPECT_EQ(b[0].sizes(), (Shape{1, 18, 17, 33}));
  EXPECT_EQ(b[1].sizes(), (Shape{1, 36, 9, 17}));
  EXPECT_EQ(b[2].sizes(), (Shape{1, 72, 5, 9}));
  EXPECT_EQ(b[3].sizes(), (Shape{1, 144, 3, 5}));
}

TEST(HRNet, W18SmallV2HasOfficialParameterCountAndKeys) {
  // 3,860,144 parameters and 864 state entries (parameters + BN buffers): counted with
  // /usr/bin/python3 (torch 1.13) on an independent nn.Module re-statement of the official
  // cls_hrnet.py backbone (stem, layer1, transitions, stages; no incre/final/classifier layers)
  // with 2 input channels.
  HRNet net;
  EXPECT_EQ(count(*net), 3860144);
  EXPECT_EQ(net->named_parameters().size() + net->named_buffers().size(), 864u);
  const auto named = net->named_parameters();
  for (const char* key :
       {"conv1.weight", "bn2.bias", "layer1.0.downsample.0.weight", "layer1.1.conv3.weight",
        "transition1.0.0.weight", "transition1.1.0.0.weight", "transition3.3.0.1.weight",
        "stage2.0.branches.1.1.conv2.weight", "stage3.2.fuse_layers.0.2.1.bias",
        "stage4.1.fuse_layers.3.0.2.0.weight", "stage4.1.fuse_layers.3.2.0.0.weight"})
    EXPECT_TRUE(named.contains(key)) << key;
  // No module on the fuse diagonal; the existing branches of transition2 keep their width.
  EXPECT_FALSE(named.contains("stage2.0.fuse_layers.0.0.0.weight"));
  EXPECT_FALSE(named.contains("transition2.0.0.weight"));
  EXPECT_FALSE(named.contains("stage4.2.branches.0.0.conv1.weight"));
}

TEST(HRNet, PresetsResolveAndCustomStagesAreChecked) {
  EXPECT_EQ(hrnet_stages(preset("w32")).back().channels, (Shape{32, 64, 128, 256}));
  EXPECT_EQ(hrnet_stages(preset("w18"))[2].modules, 4);
  EXPECT_EQ(hrnet_stem_channels(preset("tiny")), 16);
  EXPECT_EQ(hrnet_stem_channels(preset("w18")), 64);

  HRNetOptions custom = preset("custom");
  EXPECT_NE(config_problem(custom).find("backbone.stages: preset \"custom\" needs"),
            std::string::npos);
  custom.stages = {{1, "bottleneck", {1}, {4}}, {1, "basic", {1, 1}, {18}}};
  EXPECT_NE(config_problem(custom).find("backbone.stages[1].channels: stage 2 has 2 branches, "
                                        "expected 2 values, got [18]"),
            std::string::npos)
      << config_problem(custom);
  custom.stages[1].channels = {4, 8};
  EXPECT_EQ(config_problem(custom), "");
  custom.stages[0].modules = 2;
  EXPECT_NE(config_problem(custom).find("backbone.stages[0].modules"), std::string::npos);
  custom.stages[0].modules = 1;
  custom.stages[1].blocks = {1, 0};
  EXPECT_NE(config_problem(custom).find("backbone.stages[1].blocks: expected values >= 1"),
            std::string::npos);
  HRNetOptions w18 = preset("w18");
  w18.stages = custom.stages;
  EXPECT_NE(config_problem(w18).find("explicit stages need preset \"custom\""), std::string::npos);
  EXPECT_THROW(HRNet{w18}, Error);
}

TEST(HRNet, CustomStagesReadFromJsonBuildTheNet) {
  HRNetOptions o;
  config::Reader::read_struct(Json::parse(R"({"preset": "custom", "stem_channels": 4, "stages": [
        {"block": "bottleneck", "blocks": [1], "channels": [2]},
        {"modules": 2, "block": "basic", "blocks": [1, 2], "channels": [3, 5]}]})"),
                              "test", "backbone", o);
  torch::manual_seed(0);
  HRNet net(o);
  EXPECT_EQ(net->out_channels(), (Shape{3, 5}));
  const auto b = net->forward(torch::rand({1, 2, 9, 9}));  // ceil(9/4) = 3, ceil(3/2) = 2
  EXPECT_EQ(b[0].sizes(), (Shape{1, 3, 3, 3}));
  EXPECT_EQ(b[1].sizes(), (Shape{1, 5, 2, 2}));
  EXPECT_TRUE(net->named_parameters().contains("stage2.1.branches.1.1.conv1.weight"));
}

TEST(HRNet, UpsampleNearestToRepeatsThenSlices) {
  // [[1, 2], [3, 4]] x2 -> 4x4 blocks, sliced to 3x4.
  const torch::Tensor x = torch::tensor({1.f, 2.f, 3.f, 4.f}).reshape({1, 1, 2, 2});
  const torch::Tensor y = upsample_nearest_to(x, 2, 3, 4);
  const torch::Tensor expected =
      torch::tensor({1.f, 1.f, 2.f, 2.f, 1.f, 1.f, 2.f, 2.f, 3.f, 3.f, 4.f, 4.f})
          .reshape({1, 1, 3, 4});
  EXPECT_TRUE(torch::equal(y, expected)) << y;
  EXPECT_THROW(upsample_nearest_to(x, 2, 5, 4), c10::Error);
}

TEST(HRNet, SaveLoadRoundTripGivesIdenticalOutputs) {
  torch::manual_seed(0);
  HRNet a(preset("tiny"));
  a->forward(torch::rand({2, 2, 32, 32}));  // train mode: moves the BN running statistics
  std::stringstream stream;
  torch::save(a, stream);
  torch::manual_seed(1);
  HRNet b(preset("tiny"));
  a->eval();
  b->eval();
  const torch::Tensor x = torch::rand({1, 2, 37, 45});
  EXPECT_FALSE(torch::equal(a->forward(x)[0], b->forward(x)[0]));  // other seed, other weights
  torch::load(b, stream);
  const auto ya = a->forward(x), yb = b->forward(x);
  for (std::size_t i = 0; i < ya.size(); ++i) EXPECT_TRUE(torch::equal(ya[i], yb[i])) << i;
}

DetectorOptions tiny_detector() {
  DetectorOptions o;
  o.backbone.preset = "tiny";
  o.head.head_channels = 8;
  return o;
}

TEST(Detector, FiveMapsAtCeilOfOneEighth) {
  torch::manual_seed(0);
  Detector net(tiny_detector());
  // 67x129 -> ceil(67/8) = 9, ceil(129/8) = 17.
  const DetectorOutput out = net->forward(torch::rand({2, 2, 67, 129}));
  EXPECT_EQ(out.heatmap.sizes(), (Shape{2, 1, 9, 17}));
  EXPECT_EQ(out.size.sizes(), (Shape{2, 2, 9, 17}));
  EXPECT_EQ(out.offset.sizes(), (Shape{2, 2, 9, 17}));
  EXPECT_EQ(out.track.sizes(), (Shape{2, 2, 9, 17}));
  EXPECT_EQ(out.log_distance.sizes(), (Shape{2, 1, 9, 17}));
  // Tiny branches 8 + 16 + 32 = 56 channels enter each head's 3x3 conv.
  EXPECT_EQ(net->head->heatmap->ptr(0)->as<torch::nn::Conv2d>()->weight.size(1), 56);
  // The w18_small_v2 detector on the same odd size: 4 branches, 18 + 36 + 72 + 144 = 270.
  Detector w18s;
  EXPECT_EQ(w18s->head->size->ptr(0)->as<torch::nn::Conv2d>()->weight.size(1), 270);
  torch::NoGradGuard g;
  EXPECT_EQ(w18s->forward(torch::rand({1, 2, 67, 129})).track.sizes(), (Shape{1, 2, 9, 17}));
}

TEST(Detector, HeatmapBiasGivesAboutOneTenthAtInit) {
  torch::manual_seed(0);
  Detector net(tiny_detector());
  const auto bias = net->head->heatmap->ptr(2)->as<torch::nn::Conv2d>()->bias;
  EXPECT_FLOAT_EQ(bias.item<float>(), -2.19f);
  EXPECT_EQ(net->head->offset->ptr(2)->as<torch::nn::Conv2d>()->bias.abs().sum().item<float>(), 0);
  EXPECT_FLOAT_EQ(net->head->log_distance->ptr(2)->as<torch::nn::Conv2d>()->bias.item<float>(),
                  6.9f);  // log(1000 m)
  net->eval();
  torch::NoGradGuard g;
  // sigmoid(-2.19) = 0.1007; the N(0, 0.01) final weights move the logits by about
  // 0.01 * sqrt(8 channels) * O(1) features: mean 0.1025, max 0.1097 here. (PyTorch's default
  // init of those weights gave a mean of 0.074.)
  const torch::Tensor p = torch::sigmoid(net->forward(torch::rand({1, 2, 64, 64})).heatmap);
  const double mean = p.mean().item<double>(), max = p.max().item<double>();
  EXPECT_NEAR(mean, 0.1007, 0.005);
  EXPECT_LT(max, 0.125);
}

TEST(Detector, GradientsReachEveryParameter) {
  torch::manual_seed(0);
  Detector net(tiny_detector());
  const DetectorOutput out = net->forward(torch::rand({2, 2, 40, 40}));
  (out.heatmap.sum() + out.size.sum() + out.offset.sum() + out.track.sum() + out.log_distance.sum())
      .backward();
  for (const auto& p : net->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0) << p.key();
  }
  EXPECT_TRUE(net->named_parameters().contains("backbone.stage3.0.fuse_layers.2.0.1.0.weight"));
  EXPECT_TRUE(net->named_parameters().contains("head.log_distance.2.bias"));
}

}  // namespace
}  // namespace airtrack::models
