// CenterNet decoding (paper III-B): hand-built maps with known peaks, offsets, sizes, tracks and
// ranges decode to exact boxes; 3x3 NMS, threshold and top-K.
#include "models/decode.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::models {
namespace {

constexpr int kH = 6, kW = 8;  // map cells; the input was up to 48 x 64 px

/// Two images of kH x kW cells, heatmap logits -10 (p = 4.5e-5) except in image 0:
///   A at cell (x 2, y 1), logit 2  -> p = 1 / (1 + e^-2) = 0.880797
///   its neighbour (3, 1), logit 1  -> p = 0.731059, inside A's 3x3 window: suppressed
///   C at (4, 3), logit 1           -> p = 0.731059, no higher cell in its window: a peak
///   B at (6, 4), logit 0           -> p = 0.5
DetectorOutput hand_built() {
  DetectorOutput out;
  out.heatmap = torch::full({2, 1, kH, kW}, -10.0f);
  out.size = torch::zeros({2, 2, kH, kW});
  out.offset = torch::zeros({2, 2, kH, kW});
  out.track = torch::zeros({2, 2, kH, kW});
  out.log_distance = torch::zeros({2, 1, kH, kW});
  const auto set = [](torch::Tensor& map, int y, int x, std::vector<float> v) {
    for (std::size_t c = 0; c < v.size(); ++c) map[0][c][y][x] = v[c];
  };
  set(out.heatmap, 1, 2, {2.0f});
  set(out.heatmap, 1, 3, {1.0f});
  set(out.heatmap, 3, 4, {1.0f});
  set(out.heatmap, 4, 6, {0.0f});
  // A: offset (0.25, 0.75), size (2.5, 1.5) cells, track (-0.5, 0.125) cells, range 500 m.
  set(out.offset, 1, 2, {0.25f, 0.75f});
  set(out.size, 1, 2, {2.5f, 1.5f});
  set(out.track, 1, 2, {-0.5f, 0.125f});
  set(out.log_distance, 1, 2, {std::log(500.0f)});
  // B: offset (0.5, 0), size (1, 4), track (1, 2), log distance 0 -> range 1 m.
  set(out.offset, 4, 6, {0.5f, 0.0f});
  set(out.size, 4, 6, {1.0f, 4.0f});
  set(out.track, 4, 6, {1.0f, 2.0f});
  return out;
}

TEST(Decode, PeaksBecomeExactBoxesInInputPixels) {
  const auto dets = decode(hand_built(), DecodeOptions{100, 0.1});
  ASSERT_EQ(dets.size(), 2u);
  EXPECT_TRUE(dets[1].empty());   // image 1: every cell at 4.5e-5 < 0.1
  ASSERT_EQ(dets[0].size(), 3u);  // A, C, B; A's neighbour suppressed
  const Detection& a = dets[0][0];
  // Centre ((2 + 0.25) * 8, (1 + 0.75) * 8) = (18, 14); w, h = (2.5, 1.5) * 8 = (20, 12);
  // box x = 18 - 10 = 8, y = 14 - 6 = 8.
  EXPECT_EQ(a.box, (Box{8, 8, 20, 12}));
  EXPECT_NEAR(a.score, 0.880797, 1e-6);
  EXPECT_DOUBLE_EQ(a.track_dx, -4.0);  // -0.5 * 8
  EXPECT_DOUBLE_EQ(a.track_dy, 1.0);   // 0.125 * 8
  EXPECT_NEAR(a.range_m, 500.0, 1e-3);
  const Detection& c = dets[0][1];
  // Offset and size 0: centre (4 * 8, 3 * 8) = (32, 24), an empty box.
  EXPECT_EQ(c.box, (Box{32, 24, 0, 0}));
  EXPECT_NEAR(c.score, 0.731059, 1e-6);
  const Detection& b = dets[0][2];
  // Centre ((6 + 0.5) * 8, (4 + 0) * 8) = (52, 32); w, h = (8, 32); x = 48, y = 16.
  EXPECT_EQ(b.box, (Box{48, 16, 8, 32}));
  EXPECT_FLOAT_EQ(b.score, 0.5f);
  EXPECT_DOUBLE_EQ(b.track_dx, 8.0);
  EXPECT_DOUBLE_EQ(b.track_dy, 16.0);
  EXPECT_FLOAT_EQ(b.range_m, 1.0f);  // exp(0)
}

TEST(Decode, ThresholdIsInclusiveAndTopKCutsFirst) {
  // B's p = 0.5 exactly survives threshold 0.5; only A passes 0.8.
  EXPECT_EQ(decode(hand_built(), DecodeOptions{100, 0.5})[0].size(), 3u);
  const auto high = decode(hand_built(), DecodeOptions{100, 0.8})[0];
  ASSERT_EQ(high.size(), 1u);
  EXPECT_EQ(high[0].box, (Box{8, 8, 20, 12}));
  const auto top2 = decode(hand_built(), DecodeOptions{2, 0.1})[0];
  ASSERT_EQ(top2.size(), 2u);
  EXPECT_NEAR(top2[1].score, 0.731059, 1e-6);
  EXPECT_EQ(top2[1].box.x, 32);  // C, not A's suppressed neighbour at x = 3 * 8 = 24
}

TEST(Decode, HeatmapPeaksSuppressNeighboursOnly) {
  const HeatmapPeaks p = heatmap_peaks(torch::sigmoid(hand_built().heatmap), 4);
  ASSERT_EQ(p.index.sizes(), (std::vector<std::int64_t>{2, 4}));
  // Flat indices y * 8 + x: A 1 * 8 + 2 = 10, C 3 * 8 + 4 = 28, B 4 * 8 + 6 = 38; the fourth is
  // a flat -10 cell (a plateau counts as a maximum), p = 1 / (1 + e^10) = 4.54e-5.
  EXPECT_EQ(p.index[0][0].item<std::int64_t>(), 10);
  EXPECT_EQ(p.index[0][1].item<std::int64_t>(), 28);
  EXPECT_EQ(p.index[0][2].item<std::int64_t>(), 38);
  EXPECT_NEAR(p.score[0][3].item<float>(), 4.54e-5, 1e-7);
  // k beyond the cell count is clamped to h * w = 48.
  EXPECT_EQ(heatmap_peaks(torch::rand({1, 1, kH, kW}), 1000).index.size(1), 48);
}

TEST(Decode, InvertsTheCenterNetTargetRule) {
  // Target rule: centre c -> cell floor(c / 8), offset c / 8 - floor(c / 8).
  // c = (123.4, 57.9): cell (15, 7), offset (0.425, 0.2375).
  DetectorOutput out{torch::full({1, 1, 10, 20}, -10.0f), torch::zeros({1, 2, 10, 20}),
                     torch::zeros({1, 2, 10, 20}), torch::zeros({1, 2, 10, 20}),
                     torch::zeros({1, 1, 10, 20})};
  out.heatmap[0][0][7][15] = 3.0f;
  out.offset[0][0][7][15] = 123.4f / 8 - 15;
  out.offset[0][1][7][15] = 57.9f / 8 - 7;
  out.size[0][0][7][15] = -1.0f;  // an untrained head's negative size: clamped to 0
  const auto d = decode(out, {})[0];
  ASSERT_EQ(d.size(), 1u);
  EXPECT_NEAR(d[0].box.cx(), 123.4, 1e-4);
  EXPECT_NEAR(d[0].box.cy(), 57.9, 1e-4);
  EXPECT_EQ(d[0].box.w, 0.0);
}

}  // namespace
}  // namespace airtrack::models
