// The chain's inference settings (models/inference.hpp) on the three networks: a bf16 forward
// matches fp32 to bf16's precision, channels-last gives the contiguous outputs, and the outputs
// come back fp32 in the default layout whatever the settings.
#include "models/inference.hpp"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"

namespace airtrack::models {
namespace {

/// ||a - b|| / ||b||.
double relative_l2(const torch::Tensor& a, const torch::Tensor& b) {
  return ((a - b).norm() / b.norm().clamp_min(1e-12)).item<double>();
}

std::vector<torch::Tensor> maps(const DetectorOutput& o) {
  return {o.heatmap, o.size, o.offset, o.track, o.log_distance};
}
std::vector<torch::Tensor> maps(const FlowNetOutput& o) { return {o.flow, o.confidence}; }
std::vector<torch::Tensor> maps(const torch::Tensor& t) { return {t}; }

/// Runs `make()`'s network on `x` under fp32 NCHW, fp32 channels-last and bf16 channels-last
/// (a fresh network each, the same weights) and checks the outputs against the first.
template <class Make>
void check_settings(Make make, const torch::Tensor& x, double bf16_tolerance) {
  auto run = [&](const Inference& inference) {
    torch::manual_seed(3);
    auto net = make();
    prepare(*net, inference);
    return maps(infer(
        inference, [&](const torch::Tensor& in) { return net->forward(in); }, x));
  };
  const auto ref = run(Inference(torch::kCPU, Precision::kFp32, false));
  const auto cl = run(Inference(torch::kCPU, Precision::kFp32, true));
  const auto bf = run(Inference(torch::kCPU, Precision::kBf16, true));
  ASSERT_EQ(ref.size(), cl.size());
  for (std::size_t i = 0; i < ref.size(); ++i) {
    for (const auto* t : {&cl[i], &bf[i]}) {
      EXPECT_EQ(t->scalar_type(), torch::kFloat) << "output " << i;
      EXPECT_TRUE(t->is_contiguous()) << "output " << i;
      EXPECT_EQ(t->sizes(), ref[i].sizes()) << "output " << i;
    }
    EXPECT_LT(relative_l2(cl[i], ref[i]), 1e-5) << "channels-last, output " << i;
    // Measured here: 0.7 % to 1.3 % on the detector's and FlowNet's maps, 0.2 % on the
    // classifier's logits (bf16 keeps 8 significant bits: 0.4 % per rounding).
    const double e = relative_l2(bf[i], ref[i]);
    EXPECT_LT(e, bf16_tolerance) << "bf16, output " << i;
    // bf16 really ran: an fp32 forward would agree to 1e-6.
    EXPECT_GT(e, 1e-5) << "bf16, output " << i;
  }
}

TEST(Inference, DetectorInBf16MatchesFp32AndChannelsLastMatchesContiguous) {
  torch::manual_seed(0);
  const torch::Tensor x = torch::rand({2, 2, 96, 128});
  check_settings(
      [] {
        DetectorOptions o;
        o.backbone.preset = "w18_small_v2";
        o.head.head_channels = 32;
        return Detector(o).ptr();
      },
      x, 2e-2);
}

TEST(Inference, FlowNetInBf16MatchesFp32AndChannelsLastMatchesContiguous) {
  torch::manual_seed(1);
  const torch::Tensor x = torch::rand({1, 2, 128, 160});
  check_settings(
      [] {
        FlowNetOptions o;
        o.head_channels = 32;
        return FlowNet(o).ptr();
      },
      x, 2e-2);
}

TEST(Inference, ClassifierInBf16MatchesFp32AndChannelsLastMatchesContiguous) {
  torch::manual_seed(2);
  const torch::Tensor x = torch::rand({6, 2, 64, 64});
  check_settings([] { return SecondaryClassifier(ClassifierOptions{}).ptr(); }, x, 2e-2);
}

TEST(Inference, ChannelsLastSurvivesToTheHeads) {
  // No op between the input and the heads silently converts back to NCHW: the raw outputs of a
  // channels-last forward are still channels-last (checked on maps with C > 1, where the two
  // layouts differ).
  const Inference cl(torch::kCPU, Precision::kBf16, true);
  torch::NoGradGuard no_grad;
  AutocastGuard autocast(torch::kCPU, Precision::kBf16);
  {
    DetectorOptions o;
    o.backbone.preset = "w18_small_v2";
    o.head.head_channels = 16;
    Detector net(o);
    prepare(*net, cl);
    const DetectorOutput out = net->forward(prepare_input(torch::rand({1, 2, 64, 96}), cl));
    EXPECT_TRUE(out.size.is_contiguous(at::MemoryFormat::ChannelsLast));
    EXPECT_TRUE(out.track.is_contiguous(at::MemoryFormat::ChannelsLast));
  }
  {
    FlowNetOptions o;
    o.head_channels = 16;
    FlowNet net(o);
    prepare(*net, cl);
    const FlowNetOutput out = net->forward(prepare_input(torch::rand({1, 2, 64, 96}), cl));
    EXPECT_TRUE(out.flow.is_contiguous(at::MemoryFormat::ChannelsLast));
  }
}

TEST(Inference, OneChannelTensorsGetChannelsLastStrides) {
  // [2, 1, 3, 4]: contiguous(ChannelsLast) keeps the NCHW strides {12, 12, 4, 1} (both layouts
  // are contiguous); channels_last gives N, H, W, C strides {12, 1, 4, 1}, the same values.
  const torch::Tensor t = torch::arange(24, torch::kFloat).reshape({2, 1, 3, 4});
  EXPECT_EQ(t.contiguous(at::MemoryFormat::ChannelsLast).strides().vec(),
            (std::vector<std::int64_t>{12, 12, 4, 1}));
  const torch::Tensor c = channels_last(t);
  EXPECT_EQ(c.strides().vec(), (std::vector<std::int64_t>{12, 1, 4, 1}));
  EXPECT_TRUE(torch::equal(c, t));
  EXPECT_EQ(channels_last(torch::rand({3, 4})).dim(), 2);
  // FlowNet's stem takes one frame: after prepare its weight [32, 1, 7, 7] and so its output are
  // channels-last (they were NCHW, and with them the whole of layer1).
  torch::NoGradGuard no_grad;
  FlowNetOptions o;
  o.matching = "correlation";
  o.input_norm = "local";
  o.head_channels = 16;
  FlowNet net(o);
  prepare(*net, Inference(torch::kCPU, Precision::kFp32, true));
  EXPECT_EQ(net->trunk->conv1->weight.suggest_memory_format(), at::MemoryFormat::ChannelsLast);
  const torch::Tensor y = net->trunk->conv1->forward(torch::rand({1, 1, 64, 96}));
  EXPECT_EQ(y.suggest_memory_format(), at::MemoryFormat::ChannelsLast);
}

TEST(Inference, SettingsResolveAndDescribeThemselves) {
  InferenceConfig c;
  c.precision = "fp32";
  c.channels_last = true;
  const Inference i = Inference::resolve(c, torch::kCPU);
  EXPECT_EQ(i.precision, Precision::kFp32);
  EXPECT_EQ(i.describe(), "fp32, channels-last, BN folded on cpu");
  c.precision = "fp16";
  EXPECT_THROW(Inference::resolve(c, torch::kCPU), Error);
  // A device alone is the plain forward: fp32, NCHW.
  const Inference plain = c10::Device(c10::kCPU);
  EXPECT_EQ(plain.describe(), "fp32, NCHW, BN folded on cpu");
  EXPECT_TRUE(
      prepare_input(torch::rand({1, 2, 8, 8}), i).is_contiguous(at::MemoryFormat::ChannelsLast));
}

}  // namespace
}  // namespace airtrack::models
