#pragma once
// Offset tracking (paper section III-C, after CenterTrack): the detector predicts for each
// detection a track offset, its previous centre minus its current centre; the previous centre
// recovered from it is matched to the last centre of a live track within kappa pixels (or
// kappa_size times the detection's longer side, when that is more), and the track's id is
// propagated.
//
// Coordinates: frame pixels of the current frame t; boxes x_left, y_top, w, h (core/types.hpp);
// a detection's centre is box.cx(), box.cy(). The detector's track offset is in the aligned
// frame (I_{t-1} warped onto I_t), so before matching every live track's last centre (frame t-1
// px) is moved into frame t by the alignment's t-1 -> t warp; camera motion then does not break
// tracks.
//
// Image-fixed tracks: an aircraft moves with the sky (on a collision course it stays at a
// constant bearing), so when the camera turns its image position follows the warp. Dust, a
// droplet or a dead pixel on the lens stays at the same image position instead. A track whose
// detections all lie within `fixed_px` of its first centre while a point carried by the warps
// from that centre has moved `fixed_sky_px` or more is image-fixed, and its detections are not
// reported. With a still camera (or identity warps) the carried point does not move and no track
// is image-fixed.
//
// Coasting: an aircraft crossing the view moves tens of pixels a frame at a few hundred metres,
// so after two or three missed frames its detection's previous centre lies beyond kappa of the
// track's last centre and a new track (an ID switch) begins. With `coast` a track carries its
// velocity (px per frame in the aligned sky: its last two matched centres, or the detector's
// offset after one) and, while unmatched, moves on by it each frame; the velocity turns with
// the alignment warp.
//
// Motion fallback: the offset of a fast crosser, or of an aircraft back after missed frames,
// can miss its track by more than kappa while the track's own motion predicts it. With
// `motion_kappa` > 0 a detection the offsets left unmatched takes an unmatched live track whose
// predicted centre (its centre moved on by its velocity) lies within motion_kappa of the
// detection's centre, before it would start a track of its own (SORT's association by the
// track's prediction, after CenterTrack's by the offset).
//
// Track score: an aircraft's detector score wavers from frame to frame (a few pixels, clouds,
// range), a false positive's is a spike. With `score` "track_mean" every reported detection
// carries the mean score of its track's detections so far (its own included; causal), so one
// threshold on the reported score keeps an aircraft's whole track or none of a spike. A track
// is reported once it has `min_hits` detections (SORT's confirmation).

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"

namespace airtrack::pipeline {

struct OffsetTrackerParams {
  double kappa = 20.0;  ///< px: a previous centre matches a track within this distance (<=)
  /// The match radius grows with the detection: max(kappa, kappa_size * the box's longer side);
  /// 0: kappa alone (CenterTrack). A near aircraft's offset misses by more than kappa.
  double kappa_size = 0.5;
  int max_age = 5;  ///< frames a track survives unmatched; unmatched for more, it ends
  /// px: the motion fallback's radius (top of this file; grown by kappa_size like kappa's);
  /// 0: off (CenterTrack: offsets alone). On the 48 val flights of docs/bench/quality_val48.md
  /// 20 cut the ID switches 22 -> 17 and raised R 0.664 -> 0.692.
  double motion_kappa = 20.0;
  /// Unmatched tracks move on at their velocity (top of this file); false: they stay where
  /// they were last matched (CenterTrack). On the 48 val flights of docs/bench/quality_val48.md
  /// it cut the ID switches 32 -> 22 at equal P and R.
  bool coast = true;
  /// Which live track within kappa a detection takes: "nearest" (CenterTrack's rule) or
  /// "established": the one matched in the most frames, the nearest of those. A low-score
  /// duplicate peak beside an aircraft starts a track of its own; with "nearest" the aircraft's
  /// detection in the next frame takes whichever of the two is closer, and its id flips.
  std::string prefer = "established";
  /// px: the most a track's detections may stray from its first centre and still be image-fixed
  /// (the detector's centre jitter); negative: no track is image-fixed.
  double fixed_px = 3.0;
  /// px: how far the warps must have carried the first centre before an image-fixed track is
  /// told from an aircraft (about 5 frames of the synthetic sets' median sky motion).
  double fixed_sky_px = 20.0;
  /// The score a reported detection carries: "detection" (the detector's) or "track_mean" (the
  /// mean of its track's detector scores so far).
  std::string score = "track_mean";
  /// A track's detections are reported from its min_hits-th on (1: from the first).
  int min_hits = 3;

  template <class V>
  void fields(V& v) {
    v("kappa", kappa, config::in_range(0.0, 1.0e6));
    v("kappa_size", kappa_size, config::in_range(0.0, 100.0));
    v("max_age", max_age, config::in_range(0, 1000000));
    v("motion_kappa", motion_kappa, config::in_range(0.0, 1.0e6));
    v("coast", coast);
    v("prefer", prefer, config::one_of({"nearest", "established"}));
    v("fixed_px", fixed_px, config::in_range(-1.0, 1.0e6));
    v("fixed_sky_px", fixed_sky_px, config::in_range(0.0, 1.0e6));
    v("score", score, config::one_of({"detection", "track_mean"}));
    v("min_hits", min_hits, config::in_range(1, 1000000));
  }
};

/// One live track, in the coordinates of the last frame given to `update`.
struct Track {
  std::int64_t id = -1;
  /// px: centre of the last matched detection, warped into the last frame; with coast, moved
  /// on by `velocity` for each frame since.
  cv::Point2d centre;
  cv::Point2d seen;        ///< px: centre of the last matched detection, warped into the last frame
  cv::Point2d velocity;    ///< px per frame in the last frame's coordinates (kept with coast only)
  int age = 0;             ///< consecutive frames unmatched (0: matched in the last frame)
  int hits = 0;            ///< frames in which the track was matched, its first included
  cv::Point2d first;       ///< px: centre of its first detection, never warped
  cv::Point2d carried;     ///< px: `first` carried by every warp since, into the last frame
  double max_stray = 0;    ///< px: the farthest any of its detections lay from `first`
  double max_carried = 0;  ///< px: the farthest `carried` has been from `first` at a match
  /// Every detection within fixed_px of `first` while `carried` moved >= fixed_sky_px from it.
  bool image_fixed = false;
  double score_sum = 0;  ///< the detector scores of its detections, summed
};

class OffsetTracker {
 public:
  using Params = OffsetTrackerParams;

  explicit OffsetTracker(OffsetTrackerParams params = {});

  /// One frame. `prev_to_cur`: the homography mapping frame t-1 px to frame t px (the aligner's
  /// affine as [A; 0 0 1]); the identity when the frames are not aligned.
  ///  1. Every live track's centre c becomes prev_to_cur * c (homogeneous, divided by w); so
  ///     do `seen` and `carried`, and the velocity v becomes warp(seen + v) - warp(seen).
  ///  2. Detections in descending score (ties: input order), each with previous centre
  ///     p = centre + (track_dx, track_dy), take a live track not yet matched this frame with
  ///     |c - p| <= kappa: the nearest (prefer "nearest"), or of those with the most hits the
  ///     nearest (prefer "established"); ties: lowest id. Only tracks alive before this frame
  ///     match.
  ///  2b. With motion_kappa > 0, the detections still unmatched, in the same order, take by the
  ///     same rule an unmatched track with |(c + velocity) - centre| <= max(motion_kappa,
  ///     kappa_size * the box's longer side).
  ///     A matched track's id is set on its detection, its centre and `seen` become the
  ///     detection's centre, age 0, hits + 1; with coast its velocity becomes
  ///     (centre - old seen) / (old age + 1).
  ///  3. A detection without a match starts a track with the next id (0, 1, 2, ...; never
  ///     reused), age 0, hits 1; with coast, velocity -(track_dx, track_dy).
  ///  4. Tracks not matched this frame age by one (with coast, centre += velocity); those with
  ///     age > max_age end. So a track missing for max_age frames can still be continued, one
  ///     missing for max_age + 1 cannot.
  /// Returns `detections` in their input order with track_id set and, with score "track_mean",
  /// score = the track's score_sum / hits after this frame's match; less those whose track has
  /// fewer than min_hits hits or is image-fixed (see the top of this file). Nothing else
  /// changes. `carried` is warped in step 1 like `centre`.
  std::vector<Detection> update(const std::vector<Detection>& detections,
                                const cv::Matx33d& prev_to_cur = cv::Matx33d::eye());

  /// Detections the last `update` held back: on image-fixed tracks, and on tracks with fewer
  /// than min_hits hits (not image-fixed).
  struct Held {
    std::int64_t image_fixed = 0, unconfirmed = 0;
    Held& operator+=(const Held& o) {
      image_fixed += o.image_fixed;
      unconfirmed += o.unconfirmed;
      return *this;
    }
  };
  const Held& last_held() const { return held_; }

  /// Live tracks by ascending id.
  const std::vector<Track>& tracks() const { return tracks_; }
  /// The id the next new track gets.
  std::int64_t next_id() const { return next_id_; }
  /// Ends every track and restarts ids at 0 (a new flight).
  void reset();

  const Params& params() const { return params_; }

 private:
  Params params_;
  std::vector<Track> tracks_;
  std::int64_t next_id_ = 0;
  Held held_;
};

}  // namespace airtrack::pipeline
