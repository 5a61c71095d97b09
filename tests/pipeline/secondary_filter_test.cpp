// The secondary classifier in the chain: the input tensor, scores of a network with a known
// output, filtering at the threshold, and an empty detection list.
#include "pipeline/secondary_filter.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::pipeline {
namespace {

models::ClassifierOptions tiny(int channels) {
  models::ClassifierOptions o;
  o.trunk.in_channels = channels;
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {8, 16, 32, 64};
  o.trunk.stem_channels = 8;
  return o;
}

/// fc weights 0 and bias `bias`: P(aircraft) = sigmoid(bias) for every crop.
models::SecondaryClassifier constant_net(double bias, int channels = 2) {
  torch::manual_seed(0);
  models::SecondaryClassifier net(tiny(channels));
  torch::NoGradGuard no_grad;
  net->fc->weight.zero_();
  net->fc->bias.fill_(bias);
  return net;
}

/// Every conv averages its inputs (weights 1 / fan-in), BN is the identity (eval, fresh
/// statistics), fc sums the features minus 0.01: a crop of zeros scores sigmoid(-0.01) < 0.5,
/// a crop with bright pixels scores over 0.5.
models::SecondaryClassifier brightness_net() {
  models::SecondaryClassifier net(tiny(2));
  torch::NoGradGuard no_grad;
  for (auto& p : net->parameters())
    if (p.dim() == 4) p.fill_(1.0 / double(p.size(1) * p.size(2) * p.size(3)));
  net->fc->weight.fill_(1.0);
  net->fc->bias.fill_(-0.01);
  return net;
}

Detection det(double x, double y, double w, double h, float score) {
  Detection d;
  d.box = {x, y, w, h};
  d.score = score;
  return d;
}

data::ClsCropParams crops32() {
  data::ClsCropParams c;
  c.size = 32;
  return c;
}

TEST(CropsTensor, ShapeAndScale) {
  const std::vector<std::vector<cv::Mat>> samples = {
      {cv::Mat(4, 4, CV_8UC1, cv::Scalar(255)), cv::Mat(4, 4, CV_8UC1, cv::Scalar(0))},
      {cv::Mat(4, 4, CV_8UC1, cv::Scalar(51)), cv::Mat(4, 4, CV_8UC1, cv::Scalar(102))}};
  const torch::Tensor t = crops_tensor(samples);
  ASSERT_EQ(t.sizes(), (std::vector<std::int64_t>{2, 2, 4, 4}));
  EXPECT_FLOAT_EQ(t[0][0][3][3].item<float>(), 1.f);
  EXPECT_FLOAT_EQ(t[0][1][0][0].item<float>(), 0.f);
  EXPECT_FLOAT_EQ(t[1][0][2][1].item<float>(), 0.2f);
  EXPECT_FLOAT_EQ(t[1][1][1][2].item<float>(), 0.4f);
  EXPECT_EQ(crops_tensor({}).numel(), 0);
}

TEST(ClsChannels, PreviousFrameThroughItsHomography) {
  // prev has a bright pixel at (10, 20); H moves t-1 by (+3, +2) onto t, so the window
  // whose output pixel (8, 8) samples frame pixel (13, 22) has it there.
  cv::Mat cur = cv::Mat::zeros(40, 40, CV_8UC1), prev = cv::Mat::zeros(40, 40, CV_8UC1);
  prev.at<uchar>(20, 10) = 200;
  const cv::Matx33d h(1, 0, 3, 0, 1, 2, 0, 0, 1);
  const std::vector<cv::Mat> c = cls_channels(cur, prev, h, {13.0 - 8, 22.0 - 8, 16, 16}, 16, 2);
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c[1].at<uchar>(8, 8), 200);  // output pixel (8, 8) samples frame (13, 22)
  EXPECT_EQ(cv::countNonZero(c[0]), 0);
  EXPECT_EQ(cls_channels(cur, prev, h, {0, 0, 16, 16}, 16, 1).size(), 1u);
}

TEST(SecondaryFilter, ScoresOnePerDetectionFromAKnownNetwork) {
  const cv::Mat cur(64, 80, CV_8UC1, cv::Scalar(90)), warped(64, 80, CV_8UC1, cv::Scalar(80));
  const std::vector<Detection> dets = {det(10, 10, 3, 3, 0.3f), det(40, 30, 8, 4, 0.2f),
                                       det(78, 62, 5, 5, 0.9f)};  // at the border: padded
  SecondaryFilter plus(constant_net(5), crops32(), 2, 0.5);
  const std::vector<float> s = plus.scores(cur, warped, dets);
  ASSERT_EQ(s.size(), 3u);
  const float p5 = 1.f / (1.f + std::exp(-5.f));  // 0.99331
  for (const float v : s) EXPECT_FLOAT_EQ(v, p5);
  EXPECT_EQ(plus.filter(cur, warped, dets).size(), 3u);
  SecondaryFilter minus(constant_net(-5), crops32(), 2, 0.5);
  EXPECT_TRUE(minus.filter(cur, warped, dets).empty());
  // The threshold is inclusive and exact: 0.99 keeps sigmoid(5), 0.995 drops it.
  EXPECT_EQ(SecondaryFilter(constant_net(5), crops32(), 2, 0.99).filter(cur, warped, dets).size(),
            3u);
  EXPECT_TRUE(
      SecondaryFilter(constant_net(5), crops32(), 2, 0.995).filter(cur, warped, dets).empty());
  // One frame: the warped frame is not needed.
  SecondaryFilter single(constant_net(5, 1), crops32(), 1, 0.5);
  EXPECT_EQ(single.scores(cur, cv::Mat(), dets).size(), 3u);
}

TEST(SecondaryFilter, KeepsTheDetectionsOverTheThresholdUnchangedInOrder) {
  // Bright squares around the first and third detections, the second in a black area.
  cv::Mat cur = cv::Mat::zeros(96, 96, CV_8UC1);
  cur(cv::Rect(8, 8, 12, 12)).setTo(255);
  cur(cv::Rect(70, 70, 12, 12)).setTo(255);
  const cv::Mat warped = cur.clone();
  Detection a = det(10, 10, 4, 4, 0.3f), b = det(44, 44, 4, 4, 0.8f), c = det(72, 72, 6, 6, 0.4f);
  a.track_id = 7;
  c.range_m = 500.f;
  SecondaryFilter f(brightness_net(), crops32(), 2, 0.5);
  const std::vector<float> s = f.scores(cur, warped, {a, b, c});
  ASSERT_EQ(s.size(), 3u);
  EXPECT_GT(s[0], 0.5f);
  EXPECT_FLOAT_EQ(s[1], 1.f / (1.f + std::exp(0.01f)));  // all-zero crop: sigmoid(-0.01)
  EXPECT_GT(s[2], 0.5f);
  const std::vector<Detection> kept = f.filter(cur, warped, {a, b, c});
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_EQ(kept[0].box, a.box);
  EXPECT_EQ(kept[0].score, 0.3f);  // the detector's score, untouched
  EXPECT_EQ(kept[0].track_id, 7);
  EXPECT_EQ(kept[1].box, c.box);
  EXPECT_EQ(kept[1].range_m, 500.f);
}

TEST(SecondaryFilter, EmptyDetectionsAndBadInputs) {
  SecondaryFilter f(constant_net(5), crops32(), 2, 0.5);
  const cv::Mat cur(32, 32, CV_8UC1, cv::Scalar(0));
  EXPECT_TRUE(f.scores(cur, cur, {}).empty());
  EXPECT_TRUE(f.filter(cur, cur, {}).empty());
  EXPECT_THROW(f.scores(cur, cv::Mat(16, 16, CV_8UC1), {det(1, 1, 2, 2, 0.5f)}), c10::Error);
  EXPECT_THROW(SecondaryFilter(constant_net(5), crops32(), 1, 0.5), c10::Error);  // 2 channels
  EXPECT_THROW(SecondaryFilter(constant_net(5), crops32(), 2, 1.5), c10::Error);
}

}  // namespace
}  // namespace airtrack::pipeline
