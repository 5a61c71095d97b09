// The Wilson score interval against values worked out by hand and the textbook's table.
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

}  // namespace
}  // namespace airtrack::eval
