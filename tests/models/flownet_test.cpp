// FlowNet (paper III-A) and its ResNet trunk: shapes, parameter counts, gradients; the
// correlation variant's cost volume (ATen and the CPU kernel) and soft-argmax by hand.
#include "models/flownet.hpp"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <torch/csrc/jit/frontend/tracer.h>

#include "models/correlation.hpp"

namespace airtrack::models {
namespace {

FlowNetOptions tiny() {
  FlowNetOptions o;
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {4, 8, 8, 16};
  o.trunk.stem_channels = 4;
  o.head_channels = 8;
  return o;
}

FlowNetOptions tiny_correlation() {
  FlowNetOptions o = tiny();
  o.matching = "correlation";
  o.input_norm = "local";
  o.contrast_window = 15;
  o.max_displacement = 2;
  o.feature_channels = 8;
  return o;
}

std::int64_t count(torch::nn::Module& m) {
  std::int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

TEST(FlowNet, OutputShapesAtOneThirtySecond) {
  torch::manual_seed(0);
  for (const FlowNetOptions& o : {tiny(), tiny_correlation()}) {
    FlowNet net(o);
    for (const auto& [h, w] : {std::pair<int, int>{64, 96}, {128, 32}}) {
      const FlowNetOutput out = net->forward(torch::rand({2, 2, h, w}));
      EXPECT_EQ(out.flow.sizes(), (std::vector<std::int64_t>{2, 2, h / 32, w / 32}));
      EXPECT_EQ(out.confidence.sizes(), (std::vector<std::int64_t>{2, 1, h / 32, w / 32}));
    }
    EXPECT_THROW(net->forward(torch::rand({1, 2, 48, 64})), c10::Error);  // 48 % 32 != 0
    EXPECT_THROW(net->forward(torch::rand({1, 3, 64, 64})), c10::Error);
  }
  FlowNetOptions even = tiny_correlation();
  even.contrast_window = 16;
  EXPECT_THROW(FlowNet{even}, c10::Error);
}

TEST(FlowNet, CostVolumeByHand) {
  // prev = 1 everywhere (C = 2), cur = 0 but for (row 1, col 1) = (1, 3): with d = 1 the cost of
  // prev position p at displacement (dx, dy) is mean_c prev(p) cur(p + (dx, dy)) = 2 where
  // p + (dx, dy) = (1, 1), else 0; channel (dy + 1) * 3 + (dx + 1).
  const torch::Tensor prev = torch::ones({1, 2, 3, 3});
  torch::Tensor cur = torch::zeros({1, 2, 3, 3});
  cur[0][0][1][1] = 1.0;
  cur[0][1][1][1] = 3.0;
  const torch::Tensor mean = torch::full({1, 2, 1, 1}, 0.5);
  // With gradients: the ATen formulation; without: the CPU kernel (models/correlation.hpp).
  for (const bool grad : {true, false}) {
    SCOPED_TRACE(grad ? "ATen" : "CPU kernel");
    torch::AutoGradMode mode(grad);
    const torch::Tensor c = FlowNetImpl::cost_volume(prev, cur, 1, mean);
    ASSERT_EQ(c.sizes(), (std::vector<std::int64_t>{1, 9, 3, 3}));
    EXPECT_DOUBLE_EQ(c.sum().item<double>(), 9 * 2.0);    // every p sees (1, 1) once
    EXPECT_DOUBLE_EQ(c[0][8][0][0].item<double>(), 2.0);  // p (0, 0), d (+1, +1)
    EXPECT_DOUBLE_EQ(c[0][4][1][1].item<double>(), 2.0);  // p (1, 1), d (0, 0)
    EXPECT_DOUBLE_EQ(c[0][0][2][2].item<double>(), 2.0);  // p (2, 2), d (-1, -1)
    EXPECT_DOUBLE_EQ(c[0][5][1][0].item<double>(), 2.0);  // p (x 0, y 1), d (+1, 0)
    EXPECT_DOUBLE_EQ(c[0][7][0][1].item<double>(), 2.0);  // p (x 1, y 0), d (0, +1)
    EXPECT_DOUBLE_EQ(c[0][4][0][0].item<double>(), 0.0);
  }
}

TEST(FlowNet, CostVolumeKernelEqualsTheAtenFormulation) {
  // Two images, 5 channels, uneven weights, d = 2 on a 6 x 11 map (every border case), in fp32
  // NCHW, channels-last and bf16 inputs (the kernel computes in fp32).
  torch::manual_seed(4);
  const torch::Tensor prev = torch::randn({2, 5, 6, 11}), cur = torch::randn({2, 5, 6, 11});
  const torch::Tensor weight = torch::rand({1, 5, 1, 1});
  const torch::Tensor ref = FlowNetImpl::cost_volume_aten(prev, cur, 2, weight);
  torch::NoGradGuard no_grad;
  const torch::Tensor c = FlowNetImpl::cost_volume(prev, cur, 2, weight);
  ASSERT_EQ(c.sizes(), ref.sizes());
  EXPECT_LT((c - ref).abs().max().item<double>(), 1e-5);
  const auto cl = at::MemoryFormat::ChannelsLast;
  const torch::Tensor c_cl =
      FlowNetImpl::cost_volume(prev.contiguous(cl), cur.contiguous(cl), 2, weight);
  EXPECT_TRUE(c_cl.is_contiguous(cl));  // the inputs' layout
  EXPECT_LT((c_cl - ref).abs().max().item<double>(), 1e-5);
  // bf16 maps (channels-last, as the bf16 network gives them): fp32 sums stored in bf16, so
  // within bf16's rounding (2^-8 relative) of the fp32 costs of the same bf16 values.
  const torch::Tensor pb = prev.to(torch::kBFloat16).contiguous(cl),
                      cb = cur.to(torch::kBFloat16).contiguous(cl);
  const torch::Tensor c_bf = correlation_cpu(pb, cb, 2, weight.flatten()).cost;
  EXPECT_EQ(c_bf.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(c_bf.is_contiguous(cl));
  const torch::Tensor ref_bf =
      FlowNetImpl::cost_volume_aten(pb.to(torch::kFloat), cb.to(torch::kFloat), 2, weight);
  EXPECT_LT(((c_bf.to(torch::kFloat) - ref_bf).abs() - ref_bf.abs() / 256).max().item<double>(),
            1e-6);
  EXPECT_THROW(correlation_cpu(prev, cur.slice(3, 1), 2, weight.flatten()), c10::Error);
  EXPECT_THROW(correlation_cpu(prev, cur, 2, weight.flatten().slice(0, 1)), c10::Error);
  EXPECT_THROW(correlation_cpu(prev, cb, 2, weight.flatten()), c10::Error);  // mixed dtypes
}

TEST(FlowNet, SoftArgmaxKernelEqualsSoftmaxThenProduct) {
  // expected[m] = sum_k softmax_k(t cost) values[m, k], against ATen's softmax and product,
  // NCHW and channels-last, with costs large enough (t = 20) that the max shift matters.
  torch::manual_seed(5);
  const torch::Tensor prev = torch::randn({2, 6, 5, 9}), cur = torch::randn({2, 6, 5, 9});
  const torch::Tensor weight = torch::full({1, 6, 1, 1}, 1.0 / 6.0);
  const torch::Tensor values = torch::randn({2, 25});
  const torch::Tensor cost = FlowNetImpl::cost_volume_aten(prev, cur, 2, weight);
  const torch::Tensor ref =
      torch::einsum("nkyx,mk->nmyx", {torch::softmax(cost * 20.0, 1), values});
  torch::NoGradGuard no_grad;
  for (const auto format : {at::MemoryFormat::Contiguous, at::MemoryFormat::ChannelsLast}) {
    const Correlation c = correlation_cpu(prev.contiguous(format), cur.contiguous(format), 2,
                                          weight.flatten(), values, 20.0);
    ASSERT_EQ(c.expected.sizes(), (std::vector<std::int64_t>{2, 2, 5, 9}));
    EXPECT_LT((c.expected - ref).abs().max().item<double>(), 1e-5);
    EXPECT_LT((c.cost - cost).abs().max().item<double>(), 1e-5);
  }
  // One dominant displacement: its value exactly.
  torch::Tensor one = torch::zeros({1, 1, 1, 1});
  one[0][0][0][0] = 1.0;
  const Correlation c =
      correlation_cpu(one, one, 1, torch::ones({1}), torch::arange(9, torch::kFloat).view({1, 9}),
                      100.0);  // cost 1 at k = 4 (no shift), 0 elsewhere: e^-100 ~ 0
  EXPECT_NEAR(c.expected.item<double>(), 4.0, 1e-6);
  EXPECT_THROW(correlation_cpu(prev, cur, 2, weight.flatten(), values.slice(1, 1), 20.0),
               c10::Error);
  // The whole forward: the kernel's (no gradients) equals ATen's (with them).
  torch::manual_seed(1);
  FlowNet net(tiny_correlation());
  net->eval();
  const torch::Tensor x = torch::rand({1, 2, 64, 96});
  const FlowNetOutput fast = net->forward(x);
  FlowNetOutput aten;
  {
    torch::AutoGradMode on(true);
    aten = net->forward(x);
  }
  EXPECT_LT((fast.flow - aten.flow).abs().max().item<double>(), 1e-4);
  EXPECT_LT((fast.confidence - aten.confidence).abs().max().item<double>(), 1e-4);
}

TEST(FlowNet, UntrainedCorrelationFindsAWholeCellShift) {
  // Features are shift-equivariant for shifts of whole 1/8 cells (8 px) away from the borders,
  // so even random weights put the cosine's peak at the true displacement: with a sharp
  // softmax, the base flow of interior cells is the shift, of the right sign. cur(x, y) =
  // prev(x - 8, y + 8): the content moves by (+8, -8) px from t-1 to t.
  torch::manual_seed(3);
  FlowNetOptions o = tiny_correlation();
  o.temperature = 1000;
  FlowNet net(o);
  net->eval();
  torch::NoGradGuard g;
  // Two 256 x 256 windows of one smoothed-noise texture, 8 px apart in x and y.
  const torch::Tensor big = torch::avg_pool2d(torch::rand({1, 1, 272, 272}), 3, 1, 1);
  const torch::Tensor prev = big.slice(2, 8, 264).slice(3, 8, 264);
  const torch::Tensor cur = big.slice(2, 16, 272).slice(3, 0, 256);
  const FlowNetOutput out = net->forward(torch::cat({cur, prev}, 1));
  ASSERT_EQ(out.flow.sizes(), (std::vector<std::int64_t>{1, 2, 8, 8}));
  // Interior 1/32 cells (away from the zero-padded borders).
  const torch::Tensor inner = out.flow.slice(2, 2, 6).slice(3, 2, 6);
  EXPECT_NEAR(inner[0][0].median().item<double>(), 8.0, 0.5);
  EXPECT_NEAR(inner[0][1].median().item<double>(), -8.0, 0.5);
}

TEST(FlowNet, LocalContrastNormalisationIsTheTracedGraphs) {
  // box_mean runs models/cpu_kernels.hpp's running sums in eager inference on the CPU, pools
  // rows as channels with gradients on, and [N, C, H, W] directly when tracing (the exported
  // graphs): the three give the same frame features.
  torch::manual_seed(5);
  FlowNet net(tiny_correlation());
  net->eval();
  for (auto& p : net->parameters()) p.set_requires_grad(false);  // constants of the trace
  torch::NoGradGuard g;
  const torch::Tensor frame = torch::rand({2, 1, 64, 96});
  const torch::Tensor eager = net->frame_features(frame);
  struct Features : torch::nn::Module {
    explicit Features(FlowNet n) : net(register_module("net", n)) {}
    torch::Tensor forward(const torch::Tensor& x) { return net->frame_features(x); }
    FlowNet net;
  };
  auto module = std::make_shared<Features>(net);
  torch::jit::Stack inputs{frame};
  auto fn = [&](torch::jit::Stack in) {
    return torch::jit::Stack{module->forward(in[0].toTensor())};
  };
  const auto traced = torch::jit::tracer::trace(
      inputs, fn, [](const torch::Tensor&) { return std::string(); }, false);
  const torch::Tensor in_trace = std::get<1>(traced)[0].toTensor();
  EXPECT_LT((in_trace - eager).abs().max().item<double>(), 1e-6);
  torch::Tensor with_grad;
  {
    torch::AutoGradMode on(true);
    with_grad = net->frame_features(frame);
  }
  EXPECT_LT((with_grad - eager).abs().max().item<double>(), 1e-6);
}

TEST(FlowNet, LocalContrastNormalisationIgnoresExposurePerFrame) {
  // Each frame under its own exposure a x + b (a > 0): "local" must not see it.
  torch::manual_seed(0);
  const torch::Tensor x = torch::rand({1, 2, 64, 64});
  torch::Tensor y = x.clone();
  y.slice(1, 0, 1).mul_(0.5).add_(0.3);
  y.slice(1, 1, 2).mul_(2.0).sub_(0.1);
  FlowNet net(tiny_correlation());
  net->eval();
  torch::NoGradGuard g;
  const torch::Tensor fx = net->forward(x).flow, fy = net->forward(y).flow;
  EXPECT_LT((fx - fy).abs().max().item<double>(), 1e-3 * fx.abs().max().item<double>() + 1e-4);
}

TEST(FlowNet, PerSampleNormalisationIgnoresExposureAndContrast) {
  // a * x + b with a > 0 is the same stack under another exposure: "per_sample" must not see
  // it, "fixed" must (that is what makes the check able to fail).
  const torch::Tensor x = torch::rand({2, 2, 64, 64});
  const torch::Tensor y = 0.3 * x + 0.2;
  for (const std::string norm : {"per_sample", "fixed"}) {
    torch::manual_seed(0);
    FlowNetOptions o = tiny();
    o.input_norm = norm;
    FlowNet net(o);
    net->eval();
    torch::NoGradGuard g;
    const torch::Tensor fx = net->forward(x).flow, fy = net->forward(y).flow;
    const double scale = fx.abs().max().item<double>();
    ASSERT_GT(scale, 0.0);
    const double diff = (fx - fy).abs().max().item<double>() / scale;
    if (norm == "per_sample")
      EXPECT_LT(diff, 1e-4) << norm;
    else
      EXPECT_GT(diff, 1e-2) << norm;
  }
  FlowNetOptions bad = tiny();
  bad.input_norm = "batch";
  EXPECT_THROW(FlowNet{bad}, c10::Error);
}

TEST(ResNet, ResNet34TrunkHasTorchvisionParameterCount) {
  // torchvision resnet34: 21,797,672 parameters; minus fc (512 * 1000 + 1000) and one of the
  // three input channels of conv1 (7 * 7 * 64): 21,281,536.
  ResNetOptions o;
  o.in_channels = 2;
  ResNet r(o);
  EXPECT_EQ(count(*r), 21281536);
  // Registered names are the checkpoint keys (torchvision's).
  const auto named = r->named_parameters();
  EXPECT_TRUE(named.contains("conv1.weight"));
  EXPECT_TRUE(named.contains("layer3.5.conv2.weight"));
  EXPECT_TRUE(named.contains("layer2.0.downsample.0.weight"));
  EXPECT_TRUE(named.contains("layer4.2.bn2.bias"));
  EXPECT_FALSE(named.contains("layer4.3.bn2.bias"));
}

/// Every parameter of `net` gets a non-zero gradient from one forward / backward.
void expect_gradients_everywhere(FlowNet& net) {
  const FlowNetOutput out = net->forward(torch::rand({1, 2, 64, 64}));
  (out.flow.sum() + out.confidence.sum()).backward();
  for (const auto& p : net->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0) << p.key();
  }
}

TEST(FlowNet, GradientsReachEveryParameter) {
  torch::manual_seed(0);
  FlowNet stack(tiny());
  expect_gradients_everywhere(stack);
  for (const char* key :
       {"flow_head.2.bias", "confidence_head.0.weight", "trunk.layer1.0.conv1.weight"})
    EXPECT_TRUE(stack->named_parameters().contains(key)) << key;
  FlowNet corr(tiny_correlation());
  expect_gradients_everywhere(corr);
  for (const char* key : {"trunk.layer2.0.conv1.weight", "projection.weight",
                          "post.0.0.conv1.weight", "post.1.0.downsample.1.weight"})
    EXPECT_TRUE(corr->named_parameters().contains(key)) << key;
  EXPECT_FALSE(corr->named_parameters().contains("trunk.layer3.0.conv1.weight"));
  EXPECT_TRUE(corr->named_buffers().contains("displacements"));
}

}  // namespace
}  // namespace airtrack::models
