// Offset tracking (paper III-C) on hand-made sequences: crossing objects, a wrong offset, the
// kappa boundary, max_age, camera motion through the alignment warp, and greedy matching by
// score.
#include "pipeline/offset_tracker.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::pipeline {
namespace {

/// A 10 x 10 box centred on (cx, cy) with track offset (dx, dy) = previous centre - centre.
Detection det(double cx, double cy, double dx = 0, double dy = 0, float score = 0.9f) {
  Detection d;
  d.box = Box::from_center(cx, cy, 10, 10);
  d.score = score;
  d.track_dx = dx;
  d.track_dy = dy;
  return d;
}

cv::Matx33d translation(double tx, double ty) { return {1, 0, tx, 0, 1, ty, 0, 0, 1}; }

/// Every detection reported from its track's first hit, with its own score, matched by the
/// offsets alone: the offset rules (min_hits, the track score and the motion fallback have
/// tests of their own).
OffsetTrackerParams every_hit() {
  OffsetTrackerParams p;
  p.min_hits = 1;
  p.score = "detection";
  p.motion_kappa = 0;
  return p;
}

TEST(OffsetTracker, FirstFrameStartsTracksInInputOrder) {
  OffsetTracker tracker(every_hit());
  const auto out = tracker.update({det(10, 10, 0, 0, 0.5f), det(50, 50, 0, 0, 0.9f)});
  ASSERT_EQ(out.size(), 2u);
  // The higher score is matched (here: started) first, so it gets id 0; the output keeps the
  // input order.
  EXPECT_EQ(out[0].track_id, 1);
  EXPECT_EQ(out[1].track_id, 0);
  EXPECT_EQ(out[0].box, det(10, 10).box);
  ASSERT_EQ(tracker.tracks().size(), 2u);
  EXPECT_EQ(tracker.tracks()[0].id, 0);
  EXPECT_EQ(tracker.tracks()[0].centre, cv::Point2d(50, 50));
  EXPECT_EQ(tracker.tracks()[0].hits, 1);
  EXPECT_EQ(tracker.next_id(), 2);
}

// A moves (+8, +8) per frame from (100, 100), B (-8, +8) from (184, 100); they cross between
// frames 5 and 6 (A (140, 140) and B (144, 140) at frame 5). Their true offsets are (-8, -8) and
// (+8, -8). B has the higher score, so it is matched first.
std::vector<Detection> crossing_frame(int k, bool with_offsets) {
  const double s = with_offsets ? 1 : 0;
  return {det(100 + 8 * k, 100 + 8 * k, -8 * s, -8 * s, 0.6f),
          det(184 - 8 * k, 100 + 8 * k, 8 * s, -8 * s, 0.8f)};
}

TEST(OffsetTracker, CrossingObjectsKeepTheirIds) {
  OffsetTracker tracker(
      every_hit());  // kappa 20: the two tracks are within kappa of each other near the cross
  for (int k = 0; k <= 10; ++k) {
    const auto out = tracker.update(crossing_frame(k, true));
    EXPECT_EQ(out[0].track_id, 1) << "frame " << k;  // A started second (lower score)
    EXPECT_EQ(out[1].track_id, 0) << "frame " << k;
  }
  ASSERT_EQ(tracker.tracks().size(), 2u);
  EXPECT_EQ(tracker.tracks()[0].hits, 11);
  EXPECT_EQ(tracker.tracks()[1].hits, 11);
}

TEST(OffsetTracker, CrossingWithoutOffsetsSwapsIds) {
  // The control: with zero offsets at frame 6 B's centre (136, 148) is nearer A's last centre
  // (140, 140) (8.9 px) than its own (144, 140) (11.3 px), so the ids swap.
  OffsetTracker tracker(every_hit());
  for (int k = 0; k <= 5; ++k) tracker.update(crossing_frame(k, false));
  const auto out = tracker.update(crossing_frame(6, false));
  EXPECT_EQ(out[0].track_id, 0);
  EXPECT_EQ(out[1].track_id, 1);
}

TEST(OffsetTracker, WrongOffsetStartsANewTrack) {
  OffsetTracker tracker(every_hit());
  tracker.update({det(100, 100)});
  // Moved to (110, 100), but the offset points to (140, 100): 40 px from the track.
  const auto out = tracker.update({det(110, 100, 30, 0)});
  EXPECT_EQ(out[0].track_id, 1);
  ASSERT_EQ(tracker.tracks().size(), 2u);
  EXPECT_EQ(tracker.tracks()[0].age, 1);  // track 0 unmatched, still live
  EXPECT_EQ(tracker.tracks()[1].age, 0);
}

std::int64_t id_after_offset(double dx) {
  OffsetTracker tracker(every_hit());  // kappa 20
  tracker.update({det(100, 100)});
  return tracker.update({det(150, 100, dx, 0)})[0].track_id;
}

TEST(OffsetTracker, KappaBoundaryIsInclusive) {
  EXPECT_EQ(id_after_offset(-30.1), 0);  // previous centre 119.9: 19.9 px from the track
  EXPECT_EQ(id_after_offset(-30.0), 0);  // exactly kappa
  EXPECT_EQ(id_after_offset(-29.9), 1);  // 20.1 px: a new track
}

/// A near aircraft, 60 x 20 px, whose offset misses its track by 25 px (beyond kappa 20): with
/// kappa_size 0.5 the radius is max(20, 0.5 x 60) = 30 px, so it keeps its track; a 10 x 10 box
/// missing by the same 25 px does not (its radius stays 20). Boundary: 30 px exactly matches.
TEST(OffsetTracker, KappaSizeWidensTheRadiusForBigDetections) {
  const auto id_after = [](double w, double miss, double kappa_size) {
    OffsetTrackerParams p = every_hit();
    p.kappa_size = kappa_size;
    OffsetTracker tracker(p);
    Detection first = det(100, 100), second = det(150, 100, -50 + miss, 0);
    first.box = Box::from_center(100, 100, w, 20);
    second.box = Box::from_center(150, 100, w, 20);
    tracker.update({first});
    return tracker.update({second})[0].track_id;
  };
  EXPECT_EQ(id_after(60, 25, 0.0), 1);  // off: 25 > 20, a new track
  EXPECT_EQ(id_after(60, 25, 0.5), 0);
  EXPECT_EQ(id_after(60, 30, 0.5), 0);  // exactly the radius
  EXPECT_EQ(id_after(60, 30.1, 0.5), 1);
  EXPECT_EQ(id_after(10, 25, 0.5), 1);  // small box: kappa rules
}

TEST(OffsetTracker, TrackMissingForMaxAgeFramesIsContinued) {
  OffsetTrackerParams p = every_hit();
  p.max_age = 2;
  OffsetTracker tracker(p);
  tracker.update({det(100, 100)});
  tracker.update({});
  tracker.update({});
  ASSERT_EQ(tracker.tracks().size(), 1u);
  EXPECT_EQ(tracker.tracks()[0].age, 2);
  EXPECT_EQ(tracker.update({det(100, 100)})[0].track_id, 0);
  EXPECT_EQ(tracker.tracks()[0].age, 0);
  EXPECT_EQ(tracker.tracks()[0].hits, 2);
}

TEST(OffsetTracker, TrackMissingForMaxAgePlusOneFramesEnds) {
  OffsetTrackerParams p = every_hit();
  p.max_age = 2;
  OffsetTracker tracker(p);
  tracker.update({det(100, 100)});
  for (int k = 0; k < 3; ++k) tracker.update({});
  EXPECT_TRUE(tracker.tracks().empty());
  EXPECT_EQ(tracker.update({det(100, 100)})[0].track_id, 1);  // ids are never reused
}

TEST(OffsetTracker, AlignmentWarpKeepsTrackThroughCameraMotion) {
  // The background jumps 30 px right: the still object is at (130, 100) in frame 1 and the
  // detector, working in the aligned frame, predicts a zero offset.
  OffsetTracker with_warp(every_hit());
  with_warp.update({det(100, 100)});
  EXPECT_EQ(with_warp.update({det(130, 100)}, translation(30, 0))[0].track_id, 0);
  EXPECT_EQ(with_warp.tracks()[0].centre, cv::Point2d(130, 100));

  OffsetTracker without_warp(every_hit());  // identity: 30 px > kappa 20 apart
  without_warp.update({det(100, 100)});
  EXPECT_EQ(without_warp.update({det(130, 100)})[0].track_id, 1);
}

TEST(OffsetTracker, WarpIsAppliedToUnmatchedTracksToo) {
  // Two frames of 30 px camera motion while the object is missed: its last centre follows.
  OffsetTracker tracker(every_hit());
  tracker.update({det(100, 100)});
  tracker.update({}, translation(30, 0));
  EXPECT_EQ(tracker.tracks()[0].centre, cv::Point2d(130, 100));
  EXPECT_EQ(tracker.update({det(160, 100)}, translation(30, 0))[0].track_id, 0);
}

// An aircraft crossing at `speed` px a frame from (100, 100), its offsets (-speed, 0), found in
// frames 0 and 1, missed for `missed` frames, then found where it is with offset (last_dx, 0):
// the id of that last detection (0: its track; 1: a new one).
std::int64_t id_of_a_crosser(const OffsetTrackerParams& p, double speed, int missed,
                             double last_dx) {
  OffsetTracker tracker(p);
  tracker.update({det(100, 100, -speed, 0)});
  tracker.update({det(100 + speed, 100, -speed, 0)});
  for (int i = 0; i < missed; ++i) tracker.update({});
  return tracker.update({det(100 + speed * (missed + 2), 100, last_dx, 0)})[0].track_id;
}

std::int64_t id_after_two_missed_frames(bool coast) {
  OffsetTrackerParams p = every_hit();
  p.coast = coast;
  return id_of_a_crosser(p, 15, 2, -15);  // found again at (160, 100)
}

TEST(OffsetTracker, CoastingKeepsAFastTrackThroughMissedFrames) {
  // Without coast the track waits at (115, 100): frame 4's previous centre (145, 100) is 30 px
  // away (> kappa 20), so a new track starts. With coast it moved on by (15, 0) in frames 2 and
  // 3, to (145, 100): distance 0.
  EXPECT_EQ(id_after_two_missed_frames(false), 1);
  EXPECT_EQ(id_after_two_missed_frames(true), 0);
}

TEST(OffsetTracker, CoastingVelocityIsTheLastMatchesDisplacementPerFrame) {
  OffsetTrackerParams p = every_hit();
  p.coast = true;
  OffsetTracker tracker(p);
  tracker.update({det(100, 100, -12, 4)});  // a new track: velocity = -offset
  EXPECT_EQ(tracker.tracks()[0].velocity, cv::Point2d(12, -4));
  tracker.update({});
  EXPECT_EQ(tracker.tracks()[0].centre, cv::Point2d(112, 96));
  EXPECT_EQ(tracker.tracks()[0].seen, cv::Point2d(100, 100));
  // Matched again 2 frames after (100, 100), at (130, 90): (30, -10) / 2.
  tracker.update({det(130, 90, -12, 4)});
  EXPECT_EQ(tracker.tracks()[0].velocity, cv::Point2d(15, -5));
  EXPECT_EQ(tracker.tracks()[0].centre, cv::Point2d(130, 90));
}

TEST(OffsetTracker, CoastingVelocityTurnsWithTheWarp) {
  // x doubled by the warp: the last centre (100, 100) goes to (200, 100) and the velocity
  // (10, 0) to warp(110, 100) - warp(100, 100) = (20, 0); unmatched, the track moves on by it.
  OffsetTrackerParams p = every_hit();
  p.coast = true;
  OffsetTracker tracker(p);
  tracker.update({det(100, 100, -10, 0)});
  tracker.update({}, cv::Matx33d(2, 0, 0, 0, 1, 0, 0, 0, 1));
  EXPECT_EQ(tracker.tracks()[0].velocity, cv::Point2d(20, 0));
  EXPECT_EQ(tracker.tracks()[0].seen, cv::Point2d(200, 100));
  EXPECT_EQ(tracker.tracks()[0].centre, cv::Point2d(220, 100));
}

// A crosser at 30 px a frame whose offset in frame 2 misses, (0, 0): its previous centre
// (160, 100) lies 30 px from the track's (130, 100).
std::int64_t id_when_the_offset_misses(double motion_kappa) {
  OffsetTrackerParams p = every_hit();
  p.motion_kappa = motion_kappa;
  return id_of_a_crosser(p, 30, 0, 0);
}

TEST(OffsetTracker, MotionFallbackTakesTheTrackItsVelocityPredicts) {
  // 30 > kappa 20: a new track without the fallback. With it, the track's predicted centre
  // (130, 100) + (30, 0) is the detection's centre: distance 0 <= 10.
  EXPECT_EQ(id_when_the_offset_misses(0), 1);
  EXPECT_EQ(id_when_the_offset_misses(10), 0);
}

TEST(OffsetTracker, MotionFallbackTakesOnlyTracksTheOffsetsLeft) {
  OffsetTrackerParams p = every_hit();
  p.motion_kappa = 10;
  OffsetTracker tracker(p);
  tracker.update({det(100, 100, -30, 0)});
  tracker.update({det(130, 100, -30, 0)});  // track 0 at (130, 100), velocity (30, 0)
  // The higher-score detection at (162, 100) has a zero offset: 32 px from track 0 by offsets,
  // 2 px from its prediction (160, 100). The other's offset matches track 0 exactly, and the
  // offsets are matched first, so the first starts track 1.
  const auto out = tracker.update({det(160, 100, -30, 0, 0.9f), det(162, 100, 0, 0, 0.95f)});
  EXPECT_EQ(out[0].track_id, 0);
  EXPECT_EQ(out[1].track_id, 1);
}

TEST(OffsetTracker, HigherScoreWinsAContestedTrack) {
  OffsetTracker tracker(every_hit());
  tracker.update({det(100, 100)});
  // Both previous centres are within kappa of track 0; the nearer one (5 px) has the lower
  // score, so the 10 px one takes the track and the other starts track 1.
  const auto out = tracker.update({det(105, 100, 0, 0, 0.4f), det(110, 100, 0, 0, 0.9f)});
  EXPECT_EQ(out[0].track_id, 1);
  EXPECT_EQ(out[1].track_id, 0);
}

TEST(OffsetTracker, NearestTrackWins) {
  OffsetTracker tracker(every_hit());
  tracker.update({det(100, 100, 0, 0, 0.9f), det(115, 100, 0, 0, 0.8f)});
  // Previous centre (112, 100): 12 px from track 0, 3 px from track 1.
  EXPECT_EQ(tracker.update({det(112, 100)})[0].track_id, 1);
}

TEST(OffsetTracker, ResetRestartsIds) {
  OffsetTracker tracker(every_hit());
  tracker.update({det(100, 100), det(200, 100)});
  tracker.reset();
  EXPECT_TRUE(tracker.tracks().empty());
  EXPECT_EQ(tracker.update({det(100, 100)})[0].track_id, 0);
}

/// Frame 0: an aircraft at (100, 100), track 0. Frame 1: the aircraft again (track 0, 2 hits)
/// and a low-score duplicate peak at (110, 100), unmatched, so track 1 (1 hit). Frame 2: the
/// aircraft at (106, 100) with a zero offset: 6 px from track 0, 4 px from track 1.
std::int64_t id_beside_duplicate(const std::string& prefer) {
  OffsetTrackerParams p = every_hit();
  p.prefer = prefer;
  OffsetTracker tracker(p);
  tracker.update({det(100, 100)});
  tracker.update({det(100, 100), det(110, 100, 0, 0, 0.35f)});
  EXPECT_EQ(tracker.tracks().size(), 2u);
  return tracker.update({det(106, 100)})[0].track_id;
}

TEST(OffsetTracker, NearestTakesTheDuplicatesTrack) {
  EXPECT_EQ(id_beside_duplicate("nearest"), 1);
}

TEST(OffsetTracker, EstablishedKeepsTheAircraftsTrack) {
  EXPECT_EQ(id_beside_duplicate("established"), 0);
  // Equal hits: the nearest, as with "nearest".
  OffsetTrackerParams p = every_hit();
  p.prefer = "established";
  OffsetTracker tracker(p);
  tracker.update({det(100, 100), det(110, 100, 0, 0, 0.35f)});
  EXPECT_EQ(tracker.update({det(106, 100)})[0].track_id, 1);
  // Beyond kappa, hits do not count.
  OffsetTracker far(p);
  far.update({det(100, 100)});
  far.update({det(100, 100), det(140, 100, 0, 0, 0.35f)});
  EXPECT_EQ(far.update({det(125, 100)})[0].track_id, 1);  // 25 px from track 0, 15 from track 1
}

// The camera turns: the background (and an aircraft on it) moves 6 px right per frame, while a
// speck of lens dust keeps its image position (within 1 px of jitter).
TEST(OffsetTracker, ImageFixedTrackIsLeftOutOnceTheSkyHasMoved) {
  OffsetTracker tracker(every_hit());  // fixed_px 3, fixed_sky_px 20
  std::vector<std::size_t> reported;
  for (int k = 0; k <= 5; ++k) {
    const double jitter = k % 2 ? 1.0 : 0.0;
    const auto out = tracker.update({det(100 + 6 * k, 100), det(300 + jitter, 200 - jitter)},
                                    k == 0 ? cv::Matx33d::eye() : translation(6, 0));
    reported.push_back(out.size());
    EXPECT_EQ(out[0].track_id, 0) << "frame " << k;  // the aircraft is always reported
    if (out.size() == 2) {
      EXPECT_EQ(out[1].track_id, 1) << "frame " << k;
    }
  }
  // The warps carry the dust's first centre 6, 12, 18, 24, 30 px: from frame 4 (24 >= 20) on,
  // its track is image-fixed.
  EXPECT_EQ(reported, (std::vector<std::size_t>{2, 2, 2, 2, 1, 1}));
  ASSERT_EQ(tracker.tracks().size(), 2u);
  EXPECT_FALSE(tracker.tracks()[0].image_fixed);
  EXPECT_TRUE(tracker.tracks()[1].image_fixed);
  EXPECT_EQ(tracker.tracks()[1].hits, 6);  // still matched, so it stays one track
  EXPECT_DOUBLE_EQ(tracker.tracks()[1].max_stray, std::sqrt(2.0));
  EXPECT_EQ(tracker.tracks()[1].carried, cv::Point2d(330, 200));
}

TEST(OffsetTracker, StillCameraOrStrayingTrackIsNotImageFixed) {
  // Identity warps: nothing has moved, so a still speck cannot be told from a distant aircraft.
  OffsetTracker still(every_hit());
  for (int k = 0; k < 10; ++k) EXPECT_EQ(still.update({det(300, 200)}).size(), 1u);
  // Once it strayed 3.5 px from its first centre, a track is never image-fixed again.
  OffsetTracker tracker(every_hit());
  tracker.update({det(300, 200)});
  tracker.update({det(303.5, 200)}, translation(6, 0));
  for (int k = 0; k < 6; ++k)
    EXPECT_EQ(tracker.update({det(300, 200)}, translation(6, 0)).size(), 1u) << k;
  EXPECT_DOUBLE_EQ(tracker.tracks()[0].max_stray, 3.5);
  // fixed_px < 0 turns the check off.
  OffsetTrackerParams p = every_hit();
  p.fixed_px = -1;
  OffsetTracker off(p);
  off.update({det(300, 200)});
  for (int k = 0; k < 6; ++k) EXPECT_EQ(off.update({det(300, 200)}, translation(6, 0)).size(), 1u);
}

TEST(OffsetTracker, TrackIsReportedFromItsMinHitsThDetection) {
  OffsetTracker tracker;  // min_hits 3
  EXPECT_TRUE(tracker.update({det(100, 100)}).empty());
  EXPECT_EQ(tracker.last_held().unconfirmed, 1);
  // A one-frame spike beside the aircraft never reaches 3 hits.
  EXPECT_TRUE(tracker.update({det(100, 100), det(300, 300)}).empty());
  EXPECT_EQ(tracker.last_held().unconfirmed, 2);
  const auto out = tracker.update({det(100, 100)});
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].track_id, 0);
  EXPECT_EQ(tracker.last_held().unconfirmed, 0);
  EXPECT_EQ(tracker.update({}).size(), 0u);  // missed: track 0 ages, keeps its hits
  EXPECT_EQ(tracker.update({det(100, 100)}).size(), 1u);
  EXPECT_EQ(tracker.tracks()[0].hits, 4);
}

TEST(OffsetTracker, TrackMeanScoreIsTheMeanOfItsDetectionsSoFar) {
  OffsetTrackerParams p;
  p.min_hits = 1;  // score "track_mean" by default
  OffsetTracker tracker(p);
  std::vector<float> reported;
  for (const float s : {0.9f, 0.3f, 0.6f, 0.2f})
    reported.push_back(tracker.update({det(100, 100, 0, 0, s)})[0].score);
  EXPECT_FLOAT_EQ(reported[0], 0.9f);
  EXPECT_FLOAT_EQ(reported[1], 0.6f);
  EXPECT_FLOAT_EQ(reported[2], 0.6f);
  EXPECT_FLOAT_EQ(reported[3], 0.5f);
  EXPECT_DOUBLE_EQ(tracker.tracks()[0].score_sum, double(0.9f) + 0.3f + 0.6f + 0.2f);
  // The greedy order is still the detectors' scores: the 0.95 spike at (110, 100) takes the
  // track (0.5 mean so far) and the aircraft's 0.4 starts track 1.
  const auto out = tracker.update({det(100, 100, 0, 0, 0.4f), det(110, 100, 0, 0, 0.95f)});
  EXPECT_EQ(out[0].track_id, 1);
  EXPECT_FLOAT_EQ(out[0].score, 0.4f);
  EXPECT_EQ(out[1].track_id, 0);
  EXPECT_FLOAT_EQ(out[1].score, (0.9f + 0.3f + 0.6f + 0.2f + 0.95f) / 5);
}

TEST(OffsetTracker, ParamsAreValidated) {
  OffsetTrackerParams p;
  config::Reader::read_struct(Json::parse(R"({"kappa": 12.5, "max_age": 3})"), "t.json", "tracker",
                              p);
  EXPECT_DOUBLE_EQ(p.kappa, 12.5);
  EXPECT_EQ(p.max_age, 3);
  try {
    config::Reader::read_struct(Json::parse(R"({"kappa": -1})"), "t.json", "tracker", p);
    FAIL() << "negative kappa accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("tracker.kappa"), std::string::npos) << e.what();
  }
  EXPECT_EQ(p.prefer, "established");
  EXPECT_DOUBLE_EQ(p.fixed_px, 3.0);
  EXPECT_DOUBLE_EQ(p.fixed_sky_px, 20.0);
  EXPECT_EQ(p.score, "track_mean");
  EXPECT_EQ(p.min_hits, 3);
  EXPECT_DOUBLE_EQ(p.kappa_size, 0.5);
  EXPECT_TRUE(p.coast);
  EXPECT_DOUBLE_EQ(p.motion_kappa, 20.0);
  config::Reader::read_struct(Json::parse(R"({"coast": false})"), "t.json", "tracker", p);
  EXPECT_FALSE(p.coast);
  for (const char* bad : {R"({"min_hits": 0})", R"({"score": "max"})", R"({"fixed_sky_px": -2})",
                          R"({"prefer": "oldest"})", R"({"kappa_size": -0.5})", R"({"coast": 1})",
                          R"({"motion_kappa": -1})"})
    EXPECT_THROW(config::Reader::read_struct(Json::parse(bad), "t.json", "tracker", p), Error)
        << bad;
  p.max_age = -1;
  EXPECT_THROW(OffsetTracker{p}, Error);
  p.max_age = 1;
  p.prefer = "oldest";
  EXPECT_THROW(OffsetTracker{p}, Error);
  p.prefer = "nearest";
  p.min_hits = 0;
  EXPECT_THROW(OffsetTracker{p}, Error);
}

}  // namespace
}  // namespace airtrack::pipeline
