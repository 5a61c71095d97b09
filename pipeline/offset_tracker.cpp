#include "pipeline/offset_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>

#include "core/error.hpp"

namespace airtrack::pipeline {

OffsetTracker::OffsetTracker(OffsetTrackerParams params) : params_(params) {
  if (!(params_.kappa >= 0))
    config_error("offset tracker: kappa must be >= 0 px, got " + std::to_string(params_.kappa));
  if (!(params_.motion_kappa >= 0))
    config_error("offset tracker: motion_kappa must be >= 0 px, got " +
                 std::to_string(params_.motion_kappa));
  if (params_.max_age < 0)
    config_error("offset tracker: max_age must be >= 0, got " + std::to_string(params_.max_age));
  if (!(params_.fixed_sky_px >= 0))
    config_error("offset tracker: fixed_sky_px must be >= 0 px, got " +
                 std::to_string(params_.fixed_sky_px));
  if (params_.min_hits < 1)
    config_error("offset tracker: min_hits must be >= 1, got " + std::to_string(params_.min_hits));
  if (params_.score != "detection" && params_.score != "track_mean")
    config_error("offset tracker: score must be detection or track_mean, got " + params_.score);
  if (params_.prefer != "nearest" && params_.prefer != "established")
    config_error("offset tracker: prefer must be nearest or established, got " + params_.prefer);
}

std::vector<Detection> OffsetTracker::update(const std::vector<Detection>& detections,
                                             const cv::Matx33d& prev_to_cur) {
  // 1. Last centres (and the carried first centres) into the current frame.
  const auto warp = [&](const cv::Point2d& c) {
    const cv::Vec3d p = prev_to_cur * cv::Vec3d(c.x, c.y, 1.0);
    return cv::Point2d(p[0] / p[2], p[1] / p[2]);
  };
  for (Track& tr : tracks_) {
    const cv::Point2d seen = warp(tr.seen);
    if (params_.coast) tr.velocity = warp(tr.seen + tr.velocity) - seen;
    tr.seen = seen;
    tr.centre = warp(tr.centre);
    tr.carried = warp(tr.carried);
  }

  // 2-3. Greedy by descending score; stable, so equal scores keep the input order.
  std::vector<std::size_t> order(detections.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return detections[a].score > detections[b].score;
  });

  const bool established = params_.prefer == "established";
  const bool track_mean = params_.score == "track_mean";
  const std::size_t n_old = tracks_.size();  // only these may match; new ones are appended
  std::vector<bool> matched(n_old, false);
  std::vector<Detection> out = detections;
  std::vector<bool> hidden(out.size(), false);  // image-fixed or not yet min_hits
  held_ = {};
  // The live track within `radius` of `point` by `where(track)` that detection k takes: the
  // nearest, or with "established" of those with the most hits the nearest; n_old if none.
  const auto pick = [&](const cv::Point2d& point, double radius, auto where) {
    std::size_t best = n_old;
    double best_dist = 0;
    for (std::size_t i = 0; i < n_old; ++i) {  // ascending id: the lower id wins a tie
      if (matched[i]) continue;
      const double dist = cv::norm(where(tracks_[i]) - point);
      if (!(dist <= radius)) continue;
      const bool by_hits = established && best < n_old && tracks_[i].hits != tracks_[best].hits;
      if (best == n_old || (by_hits ? tracks_[i].hits > tracks_[best].hits : dist < best_dist)) {
        best = i;
        best_dist = dist;
      }
    }
    return best;
  };
  const auto side = [](const Detection& d) { return std::max(d.box.w, d.box.h); };
  std::vector<std::size_t> track_of(out.size(), n_old);  // the old track each detection takes
  for (std::size_t k : order) {                          // 2. by the detector's offsets
    const Detection& d = out[k];
    const cv::Point2d prev =
        cv::Point2d(d.box.cx(), d.box.cy()) + cv::Point2d(d.track_dx, d.track_dy);
    const double radius = std::max(params_.kappa, params_.kappa_size * side(d));
    track_of[k] = pick(prev, radius, [](const Track& t) { return t.centre; });
    if (track_of[k] < n_old) matched[track_of[k]] = true;
  }
  if (params_.motion_kappa > 0)
    for (std::size_t k : order) {  // 2b. what the offsets left, by the tracks' own motion
      if (track_of[k] < n_old) continue;
      const Detection& d = out[k];
      const double radius = std::max(params_.motion_kappa, params_.kappa_size * side(d));
      track_of[k] = pick(cv::Point2d(d.box.cx(), d.box.cy()), radius,
                         [](const Track& t) { return t.centre + t.velocity; });
      if (track_of[k] < n_old) matched[track_of[k]] = true;
    }

  for (std::size_t k : order) {  // the matched tracks move on; 3. the rest start tracks
    Detection& d = out[k];
    const cv::Point2d centre(d.box.cx(), d.box.cy());
    Track* tr = nullptr;
    if (track_of[k] < n_old) {
      tr = &tracks_[track_of[k]];
      if (params_.coast) tr->velocity = (centre - tr->seen) / double(tr->age + 1);
      tr->centre = tr->seen = centre;
      tr->age = 0;
      ++tr->hits;
      tr->max_stray = std::max(tr->max_stray, cv::norm(centre - tr->first));
      tr->max_carried = std::max(tr->max_carried, cv::norm(tr->carried - tr->first));
      tr->image_fixed =
          tr->max_stray <= params_.fixed_px && tr->max_carried >= params_.fixed_sky_px;
    } else {
      tr = &tracks_.emplace_back();
      tr->id = next_id_++;
      tr->centre = tr->seen = tr->first = tr->carried = centre;
      if (params_.coast) tr->velocity = -cv::Point2d(d.track_dx, d.track_dy);
      tr->hits = 1;
    }
    tr->score_sum += d.score;
    d.track_id = tr->id;
    if (track_mean) d.score = float(tr->score_sum / tr->hits);
    hidden[k] = tr->image_fixed || tr->hits < params_.min_hits;
    if (tr->image_fixed)
      ++held_.image_fixed;
    else if (hidden[k])
      ++held_.unconfirmed;
  }

  // 4. Age the unmatched old tracks; end those unmatched for more than max_age frames. New
  // tracks have the highest ids, so the vector stays sorted by id.
  std::vector<Track> live;
  live.reserve(tracks_.size());
  for (std::size_t i = 0; i < tracks_.size(); ++i) {
    Track tr = tracks_[i];
    if (i < n_old && !matched[i]) {
      ++tr.age;
      tr.centre += tr.velocity;  // zero without coast
    }
    if (tr.age <= params_.max_age) live.push_back(tr);
  }
  tracks_ = std::move(live);

  std::vector<Detection> reported;
  reported.reserve(out.size());
  for (std::size_t k = 0; k < out.size(); ++k)
    if (!hidden[k]) reported.push_back(std::move(out[k]));
  return reported;
}

void OffsetTracker::reset() {
  tracks_.clear();
  next_id_ = 0;
  held_ = {};
}

}  // namespace airtrack::pipeline
