// The cascaded detector (paper III-B): crop geometry at borders and corners, frames smaller than
// the crop, mapping crop detections to the frame, duplicate merging, and one run of two tiny
// random detectors.
#include "pipeline/cascade.hpp"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack::pipeline {
namespace {

const cv::Size kFrame(300, 200);  // width x height

TEST(CascadeCrop, CentredThenShiftedInsideTheFrame) {
  // Origin = round(centre - 64 / 2), clamped to [0, 300 - 64 = 236] x [0, 200 - 64 = 136].
  EXPECT_EQ(cascade_crop({150, 100}, kFrame, 64), cv::Rect(118, 68, 64, 64));
  EXPECT_EQ(cascade_crop({100.6, 50.4}, kFrame, 64), cv::Rect(69, 18, 64, 64));  // 68.6, 18.4
  EXPECT_EQ(cascade_crop({10, 100}, kFrame, 64), cv::Rect(0, 68, 64, 64));       // left: -22
  EXPECT_EQ(cascade_crop({150, 195}, kFrame, 64), cv::Rect(118, 136, 64, 64));   // bottom: 163
  EXPECT_EQ(cascade_crop({295, 5}, kFrame, 64), cv::Rect(236, 0, 64, 64));       // top right corner
  EXPECT_EQ(cascade_crop({0, 0}, kFrame, 64), cv::Rect(0, 0, 64, 64));           // top left corner
  EXPECT_EQ(cascade_crop({299.9, 199.9}, kFrame, 64), cv::Rect(236, 136, 64, 64));
  EXPECT_EQ(cascade_crop({3, 199}, kFrame, 64), cv::Rect(0, 136, 64, 64));  // bottom left
}

TEST(CascadeCrop, FrameShorterThanTheCropStartsAtZero) {
  // Width 40 < 64: x = 0 and the crop runs 24 px past the right edge (zeros there); height
  // 100 >= 64: y = round(90 - 32) = 58, clamped to 100 - 64 = 36.
  EXPECT_EQ(cascade_crop({20, 90}, cv::Size(40, 100), 64), cv::Rect(0, 36, 64, 64));
  EXPECT_EQ(cascade_crop({20, 30}, cv::Size(40, 50), 64), cv::Rect(0, 0, 64, 64));
}

Detection det(Box box, float score, double track_dx = 0) {
  Detection d;
  d.box = box;
  d.score = score;
  d.track_dx = track_dx;
  d.range_m = 900;
  return d;
}

TEST(MapCropDetections, ShiftsDropsOutsideAndMergesDuplicates) {
  const std::vector<cv::Rect> crops = {{100, 50, 64, 64}, {130, 50, 64, 64}};
  const std::vector<std::vector<Detection>> per_crop = {
      // Crop 0: the object at frame (140, 70) seen from x = 100, and a second one beside it.
      {det({40, 20, 8, 6}, 0.8f), det({44, 20, 8, 6}, 0.5f)},
      // Crop 1: the same object at frame (140.5, 70) seen from x = 130; a small one; one whose
      // centre (58 + 4 + 130, 2 + 4 + 50) = (192, 56) is right of the 190 px frame.
      {det({10.5, 20, 8, 6}, 0.9f, -3), det({50, 10, 4, 4}, 0.3f), det({58, 2, 8, 8}, 0.95f)}};
  const cv::Size frame(190, 120);
  const auto out = map_crop_detections(per_crop, crops, frame, 0.5);
  // (140.5, 70, 8, 6) vs (140, 70, 8, 6): overlap 7.5 * 6 = 45, union 48 + 48 - 45 = 51,
  // IoU 0.882 >= 0.5: one object, the 0.9 one kept. (144, 70, 8, 6) vs (140.5, 70, 8, 6):
  // overlap 4.5 * 6 = 27, union 96 - 27 = 69, IoU 0.391 < 0.5: kept.
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(out[0].box, (Box{140.5, 70, 8, 6}));
  EXPECT_FLOAT_EQ(out[0].score, 0.9f);
  EXPECT_DOUBLE_EQ(out[0].track_dx, -3.0);  // offsets and range are not moved
  EXPECT_FLOAT_EQ(out[0].range_m, 900.0f);
  EXPECT_EQ(out[1].box, (Box{144, 70, 8, 6}));
  EXPECT_EQ(out[2].box, (Box{180, 60, 4, 4}));
  // At merge_iou 0.35 the 0.391 pair is one object too.
  EXPECT_EQ(map_crop_detections(per_crop, crops, frame, 0.35).size(), 2u);
  EXPECT_THROW(map_crop_detections(per_crop, {crops[0]}, frame, 0.5), c10::Error);
}

models::Detector tiny_detector(int seed) {
  models::DetectorOptions o;
  o.backbone.preset = "tiny";
  o.head.head_channels = 8;
  torch::manual_seed(seed);
  return models::Detector(o);
}

TEST(CascadeDetector, TwoTinyDetectorsGiveMergedBoxesInsideTheFrame) {
  CascadeOptions o;
  o.crop_size = 64;
  o.secondary_decode.threshold = 0;  // untrained: keep every peak so the check has boxes
  o.secondary_decode.top_k = 10;
  CascadeDetector cascade(tiny_detector(0), tiny_detector(1), o);
  torch::manual_seed(2);
  const torch::Tensor frame = torch::rand({1, 2, 200, 300});

  // Untrained heatmaps sit near sigmoid(-2.19) = 0.1 > 0.05: all top_k = 4 peaks get a crop.
  models::Detector probe = tiny_detector(0);
  probe->eval();
  const auto crops = cascade.crops_for(probe->forward(frame), kFrame);
  ASSERT_EQ(crops.size(), 4u);
  for (const cv::Rect& r : crops) EXPECT_EQ(r & cv::Rect(0, 0, 300, 200), r) << r;

  const std::vector<Detection> dets = cascade.detect(frame);
  ASSERT_FALSE(dets.empty());
  EXPECT_LE(dets.size(), 40u);  // 4 crops x top 10
  for (std::size_t i = 0; i < dets.size(); ++i) {
    const Box& b = dets[i].box;
    EXPECT_TRUE(b.cx() >= 0 && b.cx() < 300 && b.cy() >= 0 && b.cy() < 200) << i;
    if (i > 0) {
      EXPECT_LE(dets[i].score, dets[i - 1].score);
    }
    for (std::size_t j = 0; j < i; ++j) EXPECT_LT(iou(dets[j].box, b), o.merge_iou);
  }

  // A frame smaller than the crop: zero-padded crops, centres still inside 50 x 40.
  const auto small = cascade.detect(torch::rand({1, 2, 40, 50}));
  ASSERT_FALSE(small.empty());
  for (const Detection& d : small)
    EXPECT_TRUE(d.box.cx() >= 0 && d.box.cx() < 50 && d.box.cy() >= 0 && d.box.cy() < 40);
  EXPECT_THROW(cascade.detect(torch::rand({2, 2, 40, 50})), c10::Error);

  // No primary peak reaches probability 1: no crop, no detection.
  CascadeOptions strict = o;
  strict.primary_threshold = 1.0;
  EXPECT_TRUE(CascadeDetector(tiny_detector(0), tiny_detector(1), strict).detect(frame).empty());
}

}  // namespace
}  // namespace airtrack::pipeline
