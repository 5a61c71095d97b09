// The threshold rules on sweeps worked out by hand: the candidates, min_precision with its
// F1 fallback, max_f1, and undefined ratios.
#include "eval/threshold_choice.hpp"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

ThresholdPoint point(double t, double p, double r) {
  TrackMetrics m;
  m.score_threshold = t;
  m.precision = p;
  m.recall = r;
  return threshold_point(m);
}

/// P falls and R rises as the threshold falls; F1 by hand: 0.3: 2 x 0.8 x 0.5 / 1.3 = 0.6154,
/// 0.4: 0.81 / 1.35 = 0.6, 0.5: 0.768 / 1.36 = 0.5647, 0.6: 0.776 / 1.37 = 0.5664,
/// 0.7: 0.2 / 1.1 = 0.1818.
std::vector<ThresholdPoint> sweep() {
  return {point(0.3, 0.80, 0.50), point(0.4, 0.90, 0.45), point(0.5, 0.96, 0.40),
          point(0.6, 0.97, 0.40), point(0.7, 1.00, 0.10)};
}

TEST(ThresholdChoice, CandidatesAreTheMultiplesOfTheStepFromTheDecodeThresholdUp) {
  ThresholdRule rule;  // step 0.025 up to 0.95
  EXPECT_EQ(candidate_thresholds(rule, 0.3).size(), 27u);  // 0.300, 0.325, ..., 0.950
  EXPECT_NEAR(candidate_thresholds(rule, 0.3)[1], 0.325, 1e-12);
  rule.step = 0.05;
  const std::vector<double> c = candidate_thresholds(rule, 0.3);
  ASSERT_EQ(c.size(), 14u);  // 0.30, 0.35, ..., 0.95
  EXPECT_NEAR(c.front(), 0.3, 1e-12);
  EXPECT_NEAR(c[1], 0.35, 1e-12);
  EXPECT_NEAR(c.back(), 0.95, 1e-12);
  EXPECT_NEAR(candidate_thresholds(rule, 0.32).front(), 0.35, 1e-12);
  EXPECT_EQ(candidate_thresholds(rule, 0.32).size(), 13u);
  rule.step = 0.25;
  rule.max_threshold = 0.75;
  EXPECT_EQ(candidate_thresholds(rule, 0), (std::vector<double>{0, 0.25, 0.5, 0.75}));
  EXPECT_EQ(candidate_thresholds(rule, 0.9), (std::vector<double>{0.9}));  // none in range
}

TEST(ThresholdChoice, MinPrecisionTakesTheHighestRecallAtThatPrecisionTiesLowest) {
  ThresholdRule rule;
  rule.min_precision = 0.95;
  const ThresholdChoice c = choose_threshold(sweep(), rule);
  EXPECT_TRUE(c.rule_met);
  EXPECT_DOUBLE_EQ(c.threshold, 0.5);  // R 0.40 at P 0.96 and 0.97: the lower threshold
  EXPECT_EQ(c.sweep.size(), 5u);
  rule.min_precision = 0.99;
  EXPECT_DOUBLE_EQ(choose_threshold(sweep(), rule).threshold, 0.7);
}

TEST(ThresholdChoice, AnUnmetPrecisionFallsBackToTheHighestF1) {
  ThresholdRule rule;
  rule.min_precision = 0.98;
  std::vector<ThresholdPoint> s = sweep();
  s.pop_back();  // the best precision left is 0.97
  const ThresholdChoice c = choose_threshold(s, rule);
  EXPECT_FALSE(c.rule_met);
  EXPECT_DOUBLE_EQ(c.threshold, 0.3);  // F1 0.6154
  EXPECT_NEAR(c.sweep[0].f1, 0.61538, 1e-5);
  EXPECT_NEAR(c.sweep[3].f1, 0.56643, 1e-5);
}

TEST(ThresholdChoice, MaxF1AndUndefinedRatios) {
  ThresholdRule rule;
  rule.rule = "max_f1";
  EXPECT_DOUBLE_EQ(choose_threshold(sweep(), rule).threshold, 0.3);
  // No detection at 0.9: P undefined, never meets min_precision, no F1; P + R = 0 gives F1 0.
  const ThresholdPoint none = point(0.9, kNaN, 0.0);
  EXPECT_TRUE(std::isnan(none.f1));
  EXPECT_EQ(point(0.8, 0.0, 0.0).f1, 0.0);
  rule.rule = "min_precision";
  const ThresholdChoice c = choose_threshold({none}, rule);
  EXPECT_FALSE(c.rule_met);
  EXPECT_DOUBLE_EQ(c.threshold, 0.9);  // nothing defined: the lowest candidate
  EXPECT_TRUE(to_json(c)["sweep"][0]["precision"].is_null());
  EXPECT_THROW(choose_threshold({}, rule), Error);
}

TEST(ThresholdChoice, TheTableMarksTheChosenRow) {
  const std::string table = format_sweep(choose_threshold(sweep(), ThresholdRule{}));
  EXPECT_NE(table.find("*    0.50   0.960   0.400"), std::string::npos) << table;
  EXPECT_NE(table.find("     0.30   0.800   0.500"), std::string::npos) << table;
}

}  // namespace
}  // namespace airtrack::eval
