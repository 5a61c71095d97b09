// The Wilson score interval against values worked out by hand and the textbook's table; the
// flight bootstrap against draws whose distribution is worked out by hand.
#include "eval/interval.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

TEST(Interval, WilsonByHand) {
  // 8 / 10: p 0.8, z^2 / n 0.38415; centre (0.8 + 0.19207) / 1.38415 = 0.71681, half
  // 1.95996 / 1.38415 x sqrt(0.016 + 0.0096036) = 0.22658 -> [0.4902, 0.9433] (Newcombe 1998).
  const Interval a = wilson_interval(8, 10);
  EXPECT_NEAR(a.lo, 0.49016, 1e-5);
  EXPECT_NEAR(a.hi, 0.94332, 1e-5);
  // None and all of 10: the ends are exact, the other side 1 - 0.72247.
  EXPECT_EQ(wilson_interval(0, 10).lo, 0.0);
  EXPECT_NEAR(wilson_interval(0, 10).hi, 0.27753, 1e-5);
  EXPECT_NEAR(wilson_interval(10, 10).lo, 0.72247, 1e-5);
  EXPECT_EQ(wilson_interval(10, 10).hi, 1.0);
  // Narrower with more trials at the same rate.
  const Interval b = wilson_interval(800, 1000);
  EXPECT_GT(b.lo, a.lo);
  EXPECT_LT(b.hi, a.hi);
  EXPECT_NEAR(b.lo, 0.77408, 1e-5);
}

TEST(Interval, NoTrialsIsUndefinedAndBadCountsAreErrors) {
  EXPECT_TRUE(std::isnan(wilson_interval(0, 0).lo));
  EXPECT_TRUE(to_json(wilson_interval(0, 0)).is_null());
  EXPECT_EQ(to_json(wilson_interval(10, 10)), Json::array({wilson_interval(10, 10).lo, 1.0}));
  EXPECT_THROW(wilson_interval(3, 2), Error);
  EXPECT_THROW(wilson_interval(-1, 2), Error);
}

TEST(Interval, BootstrapByHand) {
  // Two clusters, 0 / 1 and 1 / 1: a draw of two is 0, 1/2 or 1 with chances 1/4, 1/2, 1/4, so
  // the 2.5th and 97.5th percentiles of 2000 draws are 0 and 1 (Wilson over the 2 trials:
  // 0.095-0.905).
  const Interval a = bootstrap_ratio_interval({{0, 1}, {1, 1}}, 2000);
  EXPECT_EQ(a.lo, 0.0);
  EXPECT_EQ(a.hi, 1.0);
  // One cluster of ten holds every miss: 0 / 100 and nine of 100 / 100. A draw of ten holding
  // k copies of it gives (10 - k) / 10 with k ~ Binomial(10, 0.1): P(k = 0) = 0.349 (the upper
  // percentile is 1), P(k >= 4) = 0.0128 and P(k >= 3) = 0.0702, so the lower one is k = 3:
  // 0.7. Wilson over the 1000 trials would say 0.881-0.917.
  std::vector<RatioPart> runs(9, {100, 100});
  runs.push_back({0, 100});
  const Interval b = bootstrap_ratio_interval(runs, 2000);
  EXPECT_DOUBLE_EQ(b.lo, 0.7);
  EXPECT_EQ(b.hi, 1.0);
  // Clusters of one ratio: every draw gives it.
  const Interval c = bootstrap_ratio_interval({{1, 4}, {2, 8}, {3, 12}}, 500);
  EXPECT_DOUBLE_EQ(c.lo, 0.25);
  EXPECT_DOUBLE_EQ(c.hi, 0.25);
  // Seeded: the same draws again.
  const Interval b2 = bootstrap_ratio_interval(runs, 2000);
  EXPECT_EQ(b2.lo, b.lo);
  EXPECT_EQ(b2.hi, b.hi);
}

TEST(Interval, BootstrapWithoutDataIsUndefinedAndBadInputIsAnError) {
  EXPECT_TRUE(std::isnan(bootstrap_ratio_interval({}, 2000).lo));
  EXPECT_TRUE(std::isnan(bootstrap_ratio_interval({{1, 2}}, 0).lo));
  EXPECT_TRUE(std::isnan(bootstrap_ratio_interval({{0, 0}, {0, 0}}, 100).hi));  // den 0 always
  // Draws whose den is 0 are left out: of {0 / 0, 3 / 4}, a draw of both is 3 / 4, of the
  // second twice 6 / 8, of the first twice 0 / 0 (left out).
  const Interval d = bootstrap_ratio_interval({{0, 0}, {3, 4}}, 1000);
  EXPECT_DOUBLE_EQ(d.lo, 0.75);
  EXPECT_DOUBLE_EQ(d.hi, 0.75);
  EXPECT_THROW(bootstrap_ratio_interval({{-1, 2}}, 10), Error);
  EXPECT_THROW(bootstrap_ratio_interval({{1, 2}}, 10, 0, 1.0), Error);
}

}  // namespace
}  // namespace airtrack::eval
