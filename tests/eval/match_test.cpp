// The AOT extended IoU and greedy frame matching, on hand-computed boxes.
#include "eval/match.hpp"

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

Detection det(double x, double y, double w, double h, float score) {
  Detection d;
  d.box = {x, y, w, h};
  d.score = score;
  return d;
}

TEST(ExtendedIou, TinyBoxesAreGrownToMinAreaAboutTheirCentre) {
  // 4x4 boxes offset by 2: plain IoU = 8 / (16 + 16 - 8) = 1/3.
  EXPECT_NEAR(iou({0, 0, 4, 4}, {2, 0, 4, 4}), 1.0 / 3, 1e-12);
  // Grown to 10x10 about (2, 2) and (4, 2): [-3, 7] x [-3, 7] and [-1, 9] x [-3, 7];
  // intersection 8 * 10 = 80, union 200 - 80 = 120.
  EXPECT_NEAR(extended_iou({0, 0, 4, 4}, {2, 0, 4, 4}), 80.0 / 120, 1e-12);
  // min_area 0 grows nothing.
  EXPECT_NEAR(extended_iou({0, 0, 4, 4}, {2, 0, 4, 4}, 0), 1.0 / 3, 1e-12);
}

TEST(ExtendedIou, GrowingKeepsTheAspectRatio) {
  // Truth 2x8 (area 16, w/h = 1/4) -> w = sqrt(100 / 4) = 5, h = 20, centre (1, 4):
  // [-1.5, 3.5] x [-6, 14]. A detection of exactly that box (area 100, not grown) gives 1.
  EXPECT_NEAR(extended_iou({0, 0, 2, 8}, {-1.5, -6, 5, 20}), 1.0, 1e-12);
}

TEST(ExtendedIou, OnlyTheTruthsAreaDecides) {
  // Large truth, small detection: nothing grown, IoU = 16 / 400.
  EXPECT_NEAR(extended_iou({0, 0, 20, 20}, {0, 0, 4, 4}), 0.04, 1e-12);
  // Small truth, large detection: the truth becomes [-3, 7]^2 (area 100), the detection (400)
  // stays; intersection [0, 7]^2 = 49, union 100 + 400 - 49 = 451.
  EXPECT_NEAR(extended_iou({0, 0, 4, 4}, {0, 0, 20, 20}), 49.0 / 451, 1e-12);
}

TEST(ExtendedIou, LargeBoxesGivePlainIou) {
  // 10x20 boxes offset by 5: intersection 100, union 300.
  EXPECT_NEAR(extended_iou({0, 0, 10, 20}, {5, 0, 10, 20}), 1.0 / 3, 1e-12);
  // A truth of exactly min_area is not grown: 10x10 vs a 2x2 detection inside it = 4 / 100.
  EXPECT_NEAR(extended_iou({0, 0, 10, 10}, {4, 4, 2, 2}), 0.04, 1e-12);
}

TEST(ExtendedIou, DegenerateBoxesAreNotGrown) {
  // A zero-width detection stays zero-width: no intersection area.
  EXPECT_EQ(extended_iou({0, 0, 4, 4}, {2, 0, 0, 4}), 0.0);
  EXPECT_EQ(extended_iou({2, 0, 0, 4}, {0, 0, 4, 4}), 0.0);
}

TEST(MatchParams, FpThresholdMustNotExceedMatchThreshold) {
  MatchParams p;
  EXPECT_NO_THROW(validate(p));
  p.fp_iou = 0.3;
  try {
    validate(p);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kConfig);
    EXPECT_NE(std::string(e.what()).find("fp_iou"), std::string::npos) << e.what();
  }
}

TEST(MatchFrame, TruePositiveFalsePositiveNeitherAndDuplicate) {
  // 10x10 truths (area 100: eIoU = IoU).
  const std::vector<Box> truth = {{100, 100, 10, 10}, {200, 200, 10, 10}};
  const std::vector<Detection> dets = {
      det(100, 100, 10, 10, 0.9f),  // IoU 1 with truth 0: TP
      det(102, 100, 10, 10, 0.8f),  // 80 / 120 with truth 0, already taken: neither
      det(500, 500, 10, 10, 0.7f),  // touches nothing: FP
      det(208, 200, 10, 10, 0.6f),  // 20 / 180 = 0.11 with truth 1, in [0.02, 0.2): neither
  };
  const FrameMatch m = match_frame(dets, truth, {});
  EXPECT_EQ(m.detection,
            (std::vector<MatchStatus>{MatchStatus::kTruePositive, MatchStatus::kNeither,
                                      MatchStatus::kFalsePositive, MatchStatus::kNeither}));
  EXPECT_EQ(m.detection_gt, (std::vector<int>{0, -1, -1, -1}));
  EXPECT_EQ(m.gt_detection, (std::vector<int>{0, -1}));
}

TEST(MatchFrame, ExtendedIouTurnsATinyNearMissIntoAMatch) {
  // 4x4 boxes touching (plain IoU 0); grown: [-3, 7]^2 and [1, 11] x [-3, 7]: 60 / 140 = 0.43.
  const FrameMatch m = match_frame({det(4, 0, 4, 4, 0.5f)}, {{0, 0, 4, 4}}, {});
  EXPECT_EQ(m.detection[0], MatchStatus::kTruePositive);
  MatchParams no_growth;
  no_growth.min_area = 0;
  EXPECT_EQ(match_frame({det(4, 0, 4, 4, 0.5f)}, {{0, 0, 4, 4}}, no_growth).detection[0],
            MatchStatus::kFalsePositive);
}

TEST(MatchFrame, HigherScoreMatchesFirstAndTiesGoByIndex) {
  const std::vector<Box> truth = {{0, 0, 10, 10}};
  // Detection 1 scores higher, so it takes the truth (IoU 90 / 110) although detection 0 fits
  // it exactly; detection 0 is then a duplicate: neither.
  FrameMatch m = match_frame({det(0, 0, 10, 10, 0.3f), det(1, 0, 10, 10, 0.6f)}, truth, {});
  EXPECT_EQ(m.gt_detection[0], 1);
  EXPECT_EQ(m.detection[0], MatchStatus::kNeither);
  // Equal scores: the lower index goes first.
  m = match_frame({det(1, 0, 10, 10, 0.5f), det(0, 0, 10, 10, 0.5f)}, truth, {});
  EXPECT_EQ(m.gt_detection[0], 0);
}

TEST(MatchFrame, DetectionTakesTheBestUnmatchedTruth) {
  // Detection 0 at x = 5: IoU 50 / 150 with truth 0 (x = 0), 80 / 120 with truth 1 (x = 7):
  // it takes truth 1. Detection 1 (lower score) at x = 0 then gets truth 0.
  const std::vector<Box> truth = {{0, 0, 10, 10}, {7, 0, 10, 10}};
  const FrameMatch m = match_frame({det(5, 0, 10, 10, 0.9f), det(0, 0, 10, 10, 0.8f)}, truth, {});
  EXPECT_EQ(m.detection_gt, (std::vector<int>{1, 0}));
  EXPECT_EQ(m.gt_detection, (std::vector<int>{1, 0}));
}

TEST(MatchFrame, EmptyFrames) {
  // No truth: every detection is a false positive (the evaluator's eIoU 0 for such frames).
  const FrameMatch m = match_frame({det(0, 0, 5, 5, 0.9f)}, {}, {});
  EXPECT_EQ(m.detection[0], MatchStatus::kFalsePositive);
  EXPECT_TRUE(m.gt_detection.empty());
  const FrameMatch n = match_frame({}, {{0, 0, 5, 5}}, {});
  EXPECT_TRUE(n.detection.empty());
  EXPECT_EQ(n.gt_detection, (std::vector<int>{-1}));
}

}  // namespace
}  // namespace airtrack::eval
