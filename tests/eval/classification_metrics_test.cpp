// Binary metrics of the secondary classifier on hand-made scores.
#include "eval/classification_metrics.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

const std::vector<float> kScores = {0.9f, 0.8f, 0.7f, 0.4f, 0.3f};
const std::vector<int> kLabels = {1, 0, 1, 1, 0};

TEST(ClassificationMetrics, CountsAtThreshold) {
  // >= 0.5: 0.9 (TP), 0.8 (FP), 0.7 (TP); below: 0.4 (FN), 0.3 (TN).
  const BinaryCounts c = count_at(kScores, kLabels, 0.5);
  EXPECT_EQ(c.tp, 2);
  EXPECT_EQ(c.fp, 1);
  EXPECT_EQ(c.tn, 1);
  EXPECT_EQ(c.fn, 1);
  EXPECT_DOUBLE_EQ(c.precision(), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(c.recall(), 2.0 / 3.0);
  // A score equal to the threshold counts as aircraft.
  EXPECT_EQ(count_at(kScores, kLabels, double(0.4f)).tp, 3);
  // Nothing predicted: P undefined; R 0.
  const BinaryCounts none = count_at(kScores, kLabels, 0.95);
  EXPECT_TRUE(std::isnan(none.precision()));
  EXPECT_DOUBLE_EQ(none.recall(), 0.0);
  EXPECT_TRUE(to_json(none)["precision"].is_null());
  EXPECT_TRUE(std::isnan(count_at({0.5f}, {0}, 0.5).recall()));  // no positives
}

TEST(ClassificationMetrics, OperatingThresholdIsHighestKeepingTargetRecall) {
  // Positives score 0.9, 0.7, 0.4.
  EXPECT_FLOAT_EQ(operating_threshold(kScores, kLabels, 0.66), 0.7f);  // R = 2/3 >= 0.66
  EXPECT_FLOAT_EQ(operating_threshold(kScores, kLabels, 0.67), 0.4f);  // 2/3 < 0.67
  EXPECT_FLOAT_EQ(operating_threshold(kScores, kLabels, 0.98), 0.4f);
  EXPECT_FLOAT_EQ(operating_threshold(kScores, kLabels, 0.2), 0.9f);
  EXPECT_FLOAT_EQ(operating_threshold(kScores, kLabels, 1.0), 0.4f);
  // Exactly 1/3 and 2/3 of three positives.
  EXPECT_FLOAT_EQ(operating_threshold(kScores, kLabels, 1.0 / 3.0), 0.9f);
  EXPECT_FLOAT_EQ(operating_threshold(kScores, kLabels, 2.0 / 3.0), 0.7f);
  // 0.98 of 50 positives is 49 of them, not 50 by rounding.
  std::vector<float> s;
  std::vector<int> l;
  for (int i = 0; i < 50; ++i) s.push_back(float(50 - i) / 100.f), l.push_back(1);
  EXPECT_FLOAT_EQ(operating_threshold(s, l, 0.98), 0.02f);
  // The recall there meets the target.
  for (const double target : {0.1, 0.5, 0.66, 0.9, 1.0}) {
    const double t = operating_threshold(kScores, kLabels, target);
    EXPECT_GE(count_at(kScores, kLabels, t).recall(), target) << target;
  }
  EXPECT_TRUE(std::isnan(operating_threshold({0.3f}, {0}, 0.9)));
  EXPECT_THROW(operating_threshold(kScores, kLabels, 0.0), Error);
  EXPECT_THROW(operating_threshold({0.1f}, {1, 0}, 0.5), Error);
}

}  // namespace
}  // namespace airtrack::eval
