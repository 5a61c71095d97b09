// The threshold rules on sweeps worked out by hand: the candidates, min_precision with its
// F1 fallback, max_f1, and undefined ratios.
#include "eval/threshold_choice.hpp"

#include <array>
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
  ThresholdRule rule;                                      // step 0.025 up to 0.95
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
  // The default rule (P >= 0.99): only 0.7 meets it.
  const std::string table = format_sweep(choose_threshold(sweep(), ThresholdRule{}));
  EXPECT_NE(table.find("*    0.70   1.000   0.100"), std::string::npos) << table;
  EXPECT_NE(table.find("     0.50   0.960   0.400"), std::string::npos) << table;
}

/// Overall P meets 0.95 from 0.3 up, the photo flights' own only from 0.5; at 0.6 the photo
/// flights have no detection (NaN), which does not count against a candidate.
TEST(ThresholdChoice, EachBackgroundHoldsThePrecisionOnEveryKindOfSky) {
  std::vector<ThresholdPoint> s = {point(0.3, 0.96, 0.6), point(0.4, 0.97, 0.5),
                                   point(0.5, 0.98, 0.4), point(0.6, 0.99, 0.3)};
  const double photo[] = {0.80, 0.94, 0.96, kNaN};
  for (std::size_t i = 0; i < s.size(); ++i)
    s[i].background_precision = {{"photo", photo[i]}, {"procedural", 0.99}};
  ThresholdRule rule;
  rule.min_precision = 0.95;
  EXPECT_DOUBLE_EQ(choose_threshold(s, rule).threshold, 0.3);
  rule.each_background = true;
  const ThresholdChoice c = choose_threshold(s, rule);
  EXPECT_TRUE(c.rule_met);
  EXPECT_DOUBLE_EQ(c.threshold, 0.5);
  s.erase(s.begin() + 2);  // without 0.5: 0.6, whose photo flights have no detection
  EXPECT_DOUBLE_EQ(choose_threshold(s, rule).threshold, 0.6);
  const Json j = to_json(c);
  EXPECT_EQ(j["sweep"][0]["background_precision"]["photo"], 0.80);
  EXPECT_TRUE(j["sweep"][3]["background_precision"]["photo"].is_null());
  const std::string table = format_sweep(c);
  EXPECT_NE(table.find("FP      P photo P procedural"), std::string::npos) << table;
  EXPECT_NE(table.find("*    0.50   0.980   0.400"), std::string::npos) << table;
  EXPECT_NE(table.find("        0.960        0.990\n"), std::string::npos) << table;
}

/// Two populated size bands and an empty one, over candidates 0.3, 0.4, 0.5 and 100 truths.
/// Band 0 (< 32 px, noise dots) TP / FP: 0.3 50 / 50, 0.4 45 / 10, 0.5 40 / 1; band 1 (32-64):
/// 20 / 0, 18 / 0, 10 / 0; band 2 (>= 64): nothing. A threshold of 2 drops its band.
ThresholdPoint banded_point(const std::vector<double>& t) {
  auto at = [](double threshold, std::array<std::int64_t, 3> counts) {
    return threshold > 1 ? 0 : counts[std::size_t(std::lround((threshold - 0.3) * 10))];
  };
  TrackMetrics m;
  m.true_positives = at(t[0], {50, 45, 40}) + at(t[1], {20, 18, 10});
  m.false_positives = at(t[0], {50, 10, 1});
  m.truth = 100;
  const auto kept = m.true_positives + m.false_positives;
  m.precision = kept ? double(m.true_positives) / double(kept) : kNaN;
  m.recall = double(m.true_positives) / 100;
  return threshold_point(m);
}

TEST(ThresholdChoice, EachSizeBandTakesTheRuleOnItsOwnDetections) {
  ThresholdRule rule;
  rule.min_precision = 0.95;
  rule.size_edges_px = {32, 64};
  const std::vector<double> candidates = {0.3, 0.4, 0.5};
  // One threshold: 0.3 P 70 / 120, 0.4 63 / 73 = 0.863, 0.5 50 / 51 = 0.980: 0.5, R 0.50.
  std::vector<ThresholdPoint> one;
  for (double t : candidates) {
    ThresholdPoint p = banded_point({t, t, t});
    p.threshold = t;
    one.push_back(p);
  }
  ThresholdChoice c = choose_threshold(one, rule);
  EXPECT_DOUBLE_EQ(c.threshold, 0.5);
  choose_band_thresholds(c, candidates, rule, banded_point);
  ASSERT_EQ(c.bands.size(), 3u);
  // Band 0 alone: P 0.5, 0.818, 0.976: 0.5. Band 1 alone: P 1 throughout, R highest at 0.3.
  // Band 2: no detection, no precision: the rule is not met and it takes the one threshold.
  EXPECT_DOUBLE_EQ(c.bands[0].threshold, 0.5);
  EXPECT_EQ(c.bands[0].sweep[1].true_positives, 45);
  EXPECT_EQ(c.bands[0].sweep[1].false_positives, 10);
  EXPECT_DOUBLE_EQ(c.bands[0].sweep[2].threshold, 0.5);
  EXPECT_DOUBLE_EQ(c.bands[1].threshold, 0.3);
  EXPECT_TRUE(c.bands[1].rule_met);
  EXPECT_FALSE(c.bands[2].rule_met);
  EXPECT_EQ(c.size_thresholds, (std::vector<double>{0.5, 0.3, 0.5}));
  // The chain at those: TP 40 + 20, FP 1: P 60 / 61, R 0.60 against the one threshold's 0.50.
  EXPECT_EQ(c.banded.true_positives, 60);
  EXPECT_EQ(c.banded.false_positives, 1);
  EXPECT_NEAR(c.banded.recall, 0.6, 1e-12);
  const Json j = to_json(c);
  EXPECT_EQ(j["size_thresholds"], Json({0.5, 0.3, 0.5}));
  EXPECT_EQ(j["size_edges_px"], Json({32, 64}));
  EXPECT_EQ(j["bands"].size(), 3u);
  EXPECT_EQ(j["banded"]["true_positives"], 60);
  const std::string table = format_sweep(c);
  EXPECT_NE(table.find("by size: 0.5 < 32 px, 0.3 32-64 px, 0.5 >= 64 px"), std::string::npos)
      << table;
  EXPECT_NE(table.find("band 2: rule not met"), std::string::npos) << table;
  EXPECT_NE(table.find("  by size   0.984   0.600"), std::string::npos) << table;

  // Without edges nothing is added.
  ThresholdChoice plain = choose_threshold(one, ThresholdRule{});
  choose_band_thresholds(plain, candidates, ThresholdRule{}, banded_point);
  EXPECT_TRUE(plain.bands.empty());
  EXPECT_FALSE(to_json(plain).contains("bands"));
}

}  // namespace
}  // namespace airtrack::eval
