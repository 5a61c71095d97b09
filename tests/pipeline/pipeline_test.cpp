// The chain one frame at a time (pipeline/pipeline.hpp) with a scripted detector: which frames
// are run, the warp the detector sees, tracks across frames, angular rate and range from the
// intruder state, a gap that ages tracks, and annotated frames (pipeline/annotate.hpp).
#include "pipeline/pipeline.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "pipeline/annotate.hpp"

namespace airtrack::pipeline {
namespace {

/// A 64 x 48 frame with a bright pixel at (x, y) on a dark background.
cv::Mat frame_with_dot(int x, int y) {
  cv::Mat m(48, 64, CV_8UC1, cv::Scalar(10));
  m.at<uchar>(y, x) = 250;
  return m;
}

Detection det_at(double cx, double cy, float range_m) {
  Detection d;
  d.box = Box::from_center(cx, cy, 4, 4);
  d.score = 0.9f;
  d.range_m = range_m;
  return d;
}

TEST(Pipeline, RunsPairsTracksAndEstimates) {
  // The intruder moves +2 px in x per 0.1 s: 20 px/s, so 20 x deg_per_px (at these 64 px wide
  // frames) deg/s once the
  // Kalman filter has seen a few frames. The detector sees I_{t-1} warped by the given
  // translation (+3 px in x): the dot of frame t-1 at x = 10 + 3.
  std::vector<std::pair<cv::Mat, cv::Mat>> seen;
  int calls = 0;
  DetectFn detect = [&](const cv::Mat& cur, const cv::Mat& warped) {
    seen.push_back({cur.clone(), warped.clone()});
    ++calls;
    return std::vector<Detection>{det_at(10 + 2 * calls, 20, 1000)};
  };
  PipelineParams params;
  params.intruder.acceleration_noise = 0.1;
  params.tracker.min_hits = 1;  // reported from its first frame (min_hits: offset_tracker_test)
  Pipeline chain(params, detect);
  const cv::Matx33d shift(1, 0, 3, 0, 1, 0, 0, 0, 1);

  // Frame 0: no previous frame, so no pair and no detector call.
  FrameOutput o = chain.process(frame_with_dot(10, 20), 0.0, true, shift);
  EXPECT_FALSE(o.has_pair);
  EXPECT_EQ(calls, 0);
  EXPECT_TRUE(o.sc_off.empty());
  EXPECT_TRUE(o.sc_on.empty());  // no classifier: no SC-on branch

  // Frame 1: the pair is run with the warp; the detection starts track 0, whose first frame
  // has no angular rate yet; the range is the detector's.
  o = chain.process(frame_with_dot(12, 20), 0.1, true, shift);
  ASSERT_TRUE(o.has_pair);
  ASSERT_EQ(seen.size(), 1u);
  EXPECT_EQ(seen[0].second.at<uchar>(20, 13), 250);  // 10 + 3
  EXPECT_EQ(seen[0].second.at<uchar>(20, 10), 10);
  ASSERT_EQ(o.sc_off.size(), 1u);
  EXPECT_EQ(o.sc_off[0].track_id, 0);
  EXPECT_TRUE(std::isnan(o.sc_off[0].angular_rate_deg_s));
  EXPECT_FLOAT_EQ(o.sc_off[0].range_m, 1000.f);
  ASSERT_EQ(o.estimates_off.size(), 1u);
  EXPECT_EQ(o.estimates_off[0].updates, 1);

  // Frames 2..20 (identity warp, the offset tracker matches by distance): the same track,
  // and the rate converges to 20 px/s x deg_per_px.
  for (int k = 2; k <= 20; ++k)
    o = chain.process(frame_with_dot(10 + 2 * k, 20), 0.1 * k, true, cv::Matx33d::eye());
  ASSERT_EQ(o.sc_off.size(), 1u);
  EXPECT_EQ(o.sc_off[0].track_id, 0);
  EXPECT_NEAR(o.sc_off[0].angular_rate_deg_s, 20 * params.intruder.deg_per_px_at(64),
              0.05 * 20 * params.intruder.deg_per_px_at(64));
  EXPECT_GT(chain.times().detect + chain.times().align + chain.times().tracking, 0);

  // A frame that does not continue (a gap): no detector call, the track ages but lives on.
  const int before = calls;
  o = chain.process(frame_with_dot(60, 20), 2.5, false);
  EXPECT_FALSE(o.has_pair);
  EXPECT_EQ(calls, before);
  EXPECT_TRUE(o.sc_off.empty());

  // reset(): a new flight starts from scratch (no pair on its first frame).
  chain.reset();
  o = chain.process(frame_with_dot(10, 20), 0.0);
  EXPECT_FALSE(o.has_pair);
  EXPECT_EQ(chain.times().detect, 0);
  EXPECT_THROW(chain.process(cv::Mat(4, 4, CV_32FC1), 0.1), Error);
}

TEST(Annotate, BoxesInsetsAndSize) {
  cv::Mat frame(400, 600, CV_8UC1, cv::Scalar(100));
  Detection d = det_at(300, 100, 800);
  d.track_id = 7;
  IntruderEstimate e;
  e.track_id = 7;
  e.range_m = 800;
  e.updates = 3;
  AnnotateParams p;
  p.scale = 0.5;
  p.zoom_size = 64;
  const cv::Mat out = annotate_frame(frame, {d}, {e}, {}, "caption", p);
  ASSERT_EQ(out.cols, 300);
  ASSERT_EQ(out.rows, 200);
  ASSERT_EQ(out.type(), CV_8UC3);
  // The box (at least 14 px in the output) around (150, 50): its left edge at x = 143 is the
  // track colour (BGR 0, 215, 255); the grey frame stays grey far from everything.
  const cv::Vec3b edge = out.at<cv::Vec3b>(50, 143);
  EXPECT_GT(edge[2], 200);
  EXPECT_LT(edge[0], 80);
  EXPECT_EQ(out.at<cv::Vec3b>(100, 250), cv::Vec3b(100, 100, 100));
  // The info box (bottom left, above the caption) darkens what it covers: 100 x 0.35.
  EXPECT_EQ(out.at<cv::Vec3b>(140, 10), cv::Vec3b(35, 35, 35));
  // The inset at (8, 8) of 64 x 64 px with its border in the track colour.
  const cv::Vec3b border = out.at<cv::Vec3b>(40, 8);
  EXPECT_GT(border[2], 200);
  EXPECT_LT(border[0], 80);
}

}  // namespace
}  // namespace airtrack::pipeline
