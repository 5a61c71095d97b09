// Intruder state (paper III-E): the constant-acceleration Kalman filter on irregular timestamps,
// the angular rate, tCPA from a box growing as 1 / (T - t)^2, and range smoothing.
#include "pipeline/intruder_state.hpp"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::pipeline {
namespace {

Detection tracked(std::int64_t id, double cx, double cy, double side = 10,
                  float range = std::numeric_limits<float>::quiet_NaN()) {
  Detection d;
  d.box = Box::from_center(cx, cy, side, side);
  d.track_id = id;
  d.range_m = range;
  return d;
}

// Truth: x = 10 + 3 t + 0.5 * 2 t^2, y = 20 - 1 t + 0.5 * (-1.5) t^2 (px, t in s).
double true_x(double t) { return 10 + 3 * t + t * t; }
double true_y(double t) { return 20 - t - 0.75 * t * t; }

TEST(IntruderState, RecoversConstantAccelerationOnIrregularSteps) {
  // The truth has no jerk, so a low jerk density suits it: at q = 0.2 px^2/s^5 the final
  // errors over 500 noise seeds stay under 0.34 px/s and 0.34 px/s^2 (rms about 0.11 each).
  IntruderStateParams p;
  p.measurement_sigma_px = 0.2;
  p.acceleration_noise = 0.2;
  IntruderState state(p);
  std::mt19937 rng(7);  // uniform noise in [-0.2, 0.2] px, from mt19937's specified stream
  auto noise = [&] { return (double(rng()) / 4294967295.0 - 0.5) * 0.4; };
  const double steps[] = {0.08, 0.12, 0.10, 0.05, 0.15};
  double t = 0;
  IntruderEstimate e;
  for (int k = 0; t < 6.0; ++k) {
    e = state.update(t, {tracked(3, true_x(t) + noise(), true_y(t) + noise())}).at(0);
    t += steps[k % 5];
  }
  EXPECT_EQ(e.track_id, 3);
  EXPECT_NEAR(e.velocity.x, 3 + 2 * e.t, 0.5);
  EXPECT_NEAR(e.velocity.y, -1 - 1.5 * e.t, 0.5);
  EXPECT_NEAR(e.acceleration.x, 2.0, 0.5);
  EXPECT_NEAR(e.acceleration.y, -1.5, 0.5);
  EXPECT_NEAR(e.position.x, true_x(e.t), 0.3);
  EXPECT_NEAR(e.position.y, true_y(e.t), 0.3);
}

TEST(IntruderState, UsesTimestampsWhenTheStepDoubles) {
  // 3 s at 10 Hz, then 3 s at 5 Hz, no noise. A filter assuming 0.1 s steps would read the
  // later displacements as twice the speed.
  IntruderState state;
  IntruderEstimate e;
  double t = 0;
  for (int k = 0; k < 30; ++k, t += 0.1) e = state.update(t, {tracked(0, true_x(t), 0)}).at(0);
  for (int k = 0; k < 15; ++k, t += 0.2) e = state.update(t, {tracked(0, true_x(t), 0)}).at(0);
  EXPECT_NEAR(e.t, 5.8, 1e-9);
  EXPECT_NEAR(e.velocity.x, 3 + 2 * e.t, 0.1);
  EXPECT_NEAR(e.acceleration.x, 2.0, 0.1);
  EXPECT_NEAR(e.velocity.y, 0.0, 1e-9);
}

TEST(IntruderState, FirstSampleIsTheCentreAtRest) {
  IntruderState state;
  const auto e = state.update(1.5, {tracked(4, 30, 40)}).at(0);
  EXPECT_DOUBLE_EQ(e.t, 1.5);
  EXPECT_EQ(e.position, cv::Point2d(30, 40));
  EXPECT_EQ(e.velocity, cv::Point2d(0, 0));
  EXPECT_EQ(e.acceleration, cv::Point2d(0, 0));
  EXPECT_EQ(e.angular_rate_deg_s, 0.0);
  EXPECT_TRUE(std::isnan(e.tcpa_s));  // one sample
  EXPECT_TRUE(std::isnan(e.range_m));
}

TEST(IntruderState, AngularRateIsDegPerPxTimesSpeed) {
  // vx = 30, vy = 40 px/s: speed 50 px/s, at 0.02 deg/px 1 deg/s.
  IntruderStateParams p;
  p.deg_per_px = 0.02;
  IntruderState state(p);
  IntruderEstimate e;
  for (int k = 0; k <= 40; ++k) {
    const double t = 0.1 * k;
    e = state.update(t, {tracked(0, 100 + 30 * t, 200 + 40 * t)}).at(0);
  }
  EXPECT_DOUBLE_EQ(e.angular_rate_deg_s, 0.02 * std::hypot(e.velocity.x, e.velocity.y));
  EXPECT_NEAR(e.angular_rate_deg_s, 1.0, 0.01);
}

TEST(IntruderState, DegPerPxFollowsTheFrameWidth) {
  // 37 deg across the frame: fx = (W / 2) / tan(18.5 deg), deg / px = atan(1 / fx): the AOT
  // camera's 0.0156625 at 2448 px; at 1224 px the generator's sidecars say 0.0313250 (twice).
  IntruderStateParams p;
  EXPECT_EQ(p.deg_per_px, 0.0);
  EXPECT_NEAR(p.deg_per_px_at(2448), 0.0156625, 1e-7);
  EXPECT_NEAR(p.deg_per_px_at(1224), 0.031324996310770604, 1e-12);
  p.hfov_deg = 74.0;  // fx = 1224 / tan(37 deg) = 1624.3: atan(1 / fx) = 0.0352740 deg
  EXPECT_NEAR(p.deg_per_px_at(2448), 0.0352740, 1e-6);
  p.deg_per_px = 0.02;  // given: whatever the width
  EXPECT_EQ(p.deg_per_px_at(1224), 0.02);

  // The rate of a track moving 30 px/s in x: deg / px of the width set, the AOT camera's before.
  IntruderState state;
  IntruderEstimate e;
  for (int k = 0; k <= 40; ++k) e = state.update(0.1 * k, {tracked(0, 100 + 3 * k, 200)}).at(0);
  EXPECT_DOUBLE_EQ(e.angular_rate_deg_s, IntruderStateParams{}.deg_per_px_at(2448) *
                                             std::hypot(e.velocity.x, e.velocity.y));
  state.set_frame_width(1224);
  e = state.update(4.1, {tracked(0, 223, 200)}).at(0);
  EXPECT_DOUBLE_EQ(e.angular_rate_deg_s,
                   0.031324996310770604 * std::hypot(e.velocity.x, e.velocity.y));
  EXPECT_NEAR(e.angular_rate_deg_s, 30 * 0.031325, 0.01);
  EXPECT_THROW(state.set_frame_width(0), Error);
}

TEST(Tcpa, ExactForAreaGrowingAsInverseSquareOfTimeToGo) {
  // a(t) = c / (T - t)^2, so sqrt(a_j / a_i) = (T - t_i) / (T - t_j) and
  // tCPA = (t_j - t_i) / ((T - t_i) / (T - t_j) - 1) = (t_j - t_i) (T - t_j) / (t_j - t_i)
  //      = T - t_j.
  // T = 10, t_i = 2, t_j = 6: a_i = c / 64, a_j = c / 16, sqrt(4) = 2, tCPA = 4 / 1 = 4.
  const double c = 6400;
  EXPECT_DOUBLE_EQ(tcpa(2, c / 64, 6, c / 16), 4.0);
}

TEST(Tcpa, UndefinedWhenTheAreaDoesNotGrow) {
  EXPECT_TRUE(std::isnan(tcpa(0, 100, 1, 50)));   // shrinking: moving away
  EXPECT_TRUE(std::isnan(tcpa(0, 100, 1, 100)));  // constant: no approach
  EXPECT_TRUE(std::isnan(tcpa(1, 100, 1, 200)));  // no time between the samples
  EXPECT_TRUE(std::isnan(tcpa(0, 0, 1, 200)));    // empty first box
}

TEST(IntruderState, TcpaOfAnApproachingBoxIsTheTimeToGo) {
  // Side s(t) = 400 / (T - t) px, T = 8 s, frames every 0.1 s: the area grows as 1 / (T - t)^2.
  const double T = 8;
  IntruderState state;
  for (int k = 0; k < 25; ++k) {
    const double t = 0.1 * k;
    const auto e = state.update(t, {tracked(0, 500, 500, 400 / (T - t))}).at(0);
    if (k == 0)
      EXPECT_TRUE(std::isnan(e.tcpa_s));
    else
      EXPECT_NEAR(e.tcpa_s, T - t, 1e-9) << "t = " << t;
  }
}

TEST(IntruderState, TcpaUsesTheOldestSampleWithinTheWindow) {
  // Area 100 + 10 k^2 at frame k (t = 0.1 k); window 10: at frame 12 the pair is (2, 12), frame
  // 1 being 11 frames back.
  IntruderStateParams p;
  p.tcpa_window = 10;
  IntruderState state(p);
  auto area = [](int k) { return 100.0 + 10.0 * k * k; };
  IntruderEstimate e;
  for (int k = 0; k <= 12; ++k)
    e = state.update(0.1 * k, {tracked(0, 50, 50, std::sqrt(area(k)))}).at(0);
  EXPECT_NEAR(e.tcpa_s, tcpa(0.2, area(2), 1.2, area(12)), 1e-9);
  EXPECT_GT(std::abs(e.tcpa_s - tcpa(0.1, area(1), 1.2, area(12))), 0.01);
}

TEST(IntruderState, ShrinkingBoxHasNoTcpa) {
  IntruderState state;
  IntruderEstimate e;
  for (int k = 0; k < 5; ++k) e = state.update(0.1 * k, {tracked(0, 50, 50, 20 - k)}).at(0);
  EXPECT_TRUE(std::isnan(e.tcpa_s));
}

TEST(IntruderState, RangeIsExponentiallySmoothed) {
  // alpha 0.3: 1000; no range keeps 1000; 0.3 * 800 + 0.7 * 1000 = 940;
  // 0.3 * 900 + 0.7 * 940 = 928.
  IntruderState state;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float ranges[] = {1000, nan, 800, 900};
  const float expected[] = {1000, 1000, 940, 928};
  for (int k = 0; k < 4; ++k) {
    const auto e = state.update(0.1 * k, {tracked(0, 50, 50, 10, ranges[k])}).at(0);
    EXPECT_FLOAT_EQ(e.range_m, expected[k]) << "frame " << k;
  }
}

TEST(IntruderState, TracksAreIndependentAndEnd) {
  IntruderStateParams p;
  p.max_missed = 2;
  IntruderState state(p);
  const auto out = state.update(0.0, {tracked(1, 10, 10), tracked(-1, 0, 0), tracked(2, 90, 90)});
  ASSERT_EQ(out.size(), 2u);  // the untracked detection is ignored
  EXPECT_EQ(out[0].track_id, 1);
  EXPECT_EQ(out[1].track_id, 2);
  state.update(0.1, {tracked(1, 11, 10)});
  state.update(0.2, {tracked(1, 12, 10)});
  EXPECT_NE(state.state(2), nullptr);  // absent 2 frames: kept
  state.update(0.3, {tracked(1, 13, 10)});
  EXPECT_EQ(state.state(2), nullptr);  // absent 3 frames: dropped
  EXPECT_EQ(state.size(), 1u);
  state.drop(1);
  EXPECT_EQ(state.size(), 0u);
}

TEST(IntruderState, RejectsTimeGoingBackAndDuplicateIds) {
  IntruderState state;
  state.update(1.0, {tracked(0, 10, 10)});
  EXPECT_THROW(state.update(1.0, {tracked(0, 10, 10)}), Error);
  EXPECT_THROW(state.update(2.0, {tracked(0, 10, 10), tracked(0, 20, 20)}), Error);
}

}  // namespace
}  // namespace airtrack::pipeline
