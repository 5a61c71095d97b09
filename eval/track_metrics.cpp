#include "eval/track_metrics.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <map>
#include <unordered_map>

#include "core/error.hpp"
#include "data/camera.hpp"

namespace airtrack::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
/// An object absent from a frame's truth, or present and unmatched.
constexpr std::int64_t kNoTrack = std::numeric_limits<std::int64_t>::min();

double ratio(double num, double den) { return den > 0 ? num / den : kNaN; }

/// One planned-object frame with range <= max_range_m, before encounters are cut.
struct EncounterRow {
  std::int64_t time_ns;
  int index;
  float range_m;
  std::vector<std::int64_t> track_ids;
};

/// "0.55" for 0.55, "0.4" for 0.4: a threshold or an edge as a person writes it.
std::string short_number(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

}  // namespace

double TrackMetricsParams::threshold_for(const Box& box) const {
  if (size_thresholds.empty()) return score_threshold;
  const double side = std::max(box.w, box.h);
  const auto band =
      std::upper_bound(size_edges_px.begin(), size_edges_px.end(), side) - size_edges_px.begin();
  return size_thresholds[std::size_t(band)];
}

void validate(const TrackMetricsParams& params) {
  validate(params.match);
  const auto& edges = params.size_edges_px;
  for (std::size_t i = 0; i < edges.size(); ++i)
    if (!(edges[i] > (i ? edges[i - 1] : 0.0)))
      config_error("metrics.size_edges_px: expected strictly ascending edges > 0, got " +
                   short_number(edges[i]) + " at [" + std::to_string(i) + "]");
  if (!params.size_thresholds.empty() && params.size_thresholds.size() != edges.size() + 1)
    config_error("metrics.size_thresholds: expected " + std::to_string(edges.size() + 1) +
                 " thresholds (one per band of size_edges_px), got " +
                 std::to_string(params.size_thresholds.size()));
}

std::string describe_thresholds(const TrackMetricsParams& params) {
  const auto& t = params.size_thresholds;
  if (t.empty()) return short_number(params.score_threshold);
  const auto& e = params.size_edges_px;
  std::string out;
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (i) out += ", ";
    out += short_number(t[i]) + " ";
    if (e.empty())
      out += "any size";
    else if (i == 0)
      out += "< " + short_number(e[0]) + " px";
    else if (i == e.size())
      out += ">= " + short_number(e.back()) + " px";
    else
      out += short_number(e[i - 1]) + "-" + short_number(e[i]) + " px";
  }
  return out;
}

TrackMetricsCounter::TrackMetricsCounter(TrackMetricsParams params) : params_(std::move(params)) {
  validate(params_);
  const auto& bins = params_.range_bins_m;
  if (bins.size() < 2) config_error("metrics.range_bins_m: needs at least 2 edges");
  for (std::size_t i = 1; i < bins.size(); ++i)
    if (!(bins[i] > bins[i - 1]))
      config_error("metrics.range_bins_m: not strictly ascending at [" + std::to_string(i) +
                   "]: " + std::to_string(bins[i]));
  bin_truth_.assign(bins.size() - 1, 0);
  bin_tracked_.assign(bins.size() - 1, 0);
  bin_range_errors_.assign(bins.size() - 1, {});
  bin_objects_.assign(bins.size() - 1, {});
}

int TrackMetricsCounter::range_bin(double range_m) const {
  const auto& b = params_.range_bins_m;
  if (!(range_m >= b.front()) || !(range_m < b.back())) return -1;
  return int(std::upper_bound(b.begin(), b.end(), range_m) - b.begin()) - 1;
}

void TrackMetricsCounter::add_flight(const data::Flight& flight,
                                     const std::vector<std::vector<Detection>>& per_frame,
                                     const data::FlightTruth* truth) {
  const std::size_t n = flight.frames.size();
  if (per_frame.size() != n)
    usage_error("track metrics: flight " + flight.id + " has " + std::to_string(n) +
                " frames but " + std::to_string(per_frame.size()) + " detection lists");
  const std::int64_t flight_no = flights_++;
  frames_ += std::int64_t(n);
  const FlightCounts before{tp_, fp_, truth_, frames_ - std::int64_t(n)};
  const auto& mp = params_.match;

  // Per object id: the track matching it (one-to-one) in each frame, or kNoTrack; the frames
  // where it has a non-empty box; and the first frame with range < edr_range_m.
  std::map<std::string, std::vector<std::int64_t>> paper_track;
  std::map<std::string, std::vector<bool>> present;
  std::map<std::string, std::size_t> first_close;
  std::map<std::string, std::int64_t> last_track;  // IDSPI memory
  std::map<std::string, std::vector<EncounterRow>> rows;
  // ARE truth: the sidecar's image rate by (blob.frame, object id).
  std::map<int, const data::FrameTruth*> truth_frames;
  if (truth)
    for (const auto& ft : truth->frames) truth_frames[ft.frame] = &ft;
  const double deg_per_px =
      data::deg_per_px_or_pinhole(params_.deg_per_px, flight.width, params_.hfov_deg);
  auto true_rate = [&](std::size_t i, const data::Object& o) -> double {
    if (truth) {
      auto it = truth_frames.find(flight.frames[i].index);
      if (it == truth_frames.end()) return kNaN;
      for (const auto& ot : it->second->objects)
        if (ot.id == o.id) {
          are_sidecar_ = true;
          return ot.image_rate_deg_s;
        }
      return kNaN;
    }
    if (i == 0) return kNaN;
    const data::Frame& prev = flight.frames[i - 1];
    const double dt = double(flight.frames[i].time_ns - prev.time_ns) * 1e-9;
    if (!(dt > 0)) return kNaN;
    for (const auto& p : prev.objects)
      if (p.id == o.id && p.box.area() > 0) {
        are_boxes_ = true;
        return deg_per_px * std::hypot(o.box.cx() - p.box.cx(), o.box.cy() - p.box.cy()) / dt;
      }
    return kNaN;
  };

  // What a false positive of frame i at `box` lies on (header comment).
  auto fp_source = [&](std::size_t i, const Box& box) -> std::string {
    const auto it = truth_frames.find(flight.frames[i].index);
    if (it == truth_frames.end()) return "other";
    const double cx = box.cx(), cy = box.cy();
    auto holds = [&](const Box& b) {
      return cx >= b.x - 2 && cx <= b.right() + 2 && cy >= b.y - 2 && cy <= b.bottom() + 2;
    };
    std::string best = "other";
    double best_area = std::numeric_limits<double>::infinity();
    auto offer = [&](const std::string& name, const Box& b) {
      if (holds(b) && b.area() < best_area) best = name, best_area = b.area();
    };
    for (const auto& o : it->second->objects)
      if (!o.labelled) {
        std::string c = data::class_name(o.cls);
        for (char& ch : c) ch = char(std::tolower(static_cast<unsigned char>(ch)));
        offer("unlabelled " + c, o.box);
      }
    for (const auto& d : it->second->distractors) offer(d.cls, d.box);
    return best;
  };

  for (std::size_t i = 0; i < n; ++i) {
    const data::Frame& frame = flight.frames[i];
    // Kept detections and their tracks: track_id, or a fresh id (<= -2) of its own for -1.
    std::vector<Detection> kept;
    std::vector<std::int64_t> track;
    for (const auto& d : per_frame[i]) {
      if (double(d.score) < params_.threshold_for(d.box)) continue;
      kept.push_back(d);
      if (d.track_id >= 0) any_track_id_ = true;
      track.push_back(d.track_id >= 0 ? d.track_id : -2 - own_tracks_++);
    }

    // Paper: one-to-one on objects with a non-empty box, as DetectionCounter.
    std::vector<Box> boxes;
    std::vector<const data::Object*> objects;
    for (const auto& o : frame.objects)
      if (o.box.area() > 0) boxes.push_back(o.box), objects.push_back(&o);
    truth_ += std::int64_t(boxes.size());
    const FrameMatch m = match_frame(kept, boxes, mp);
    for (std::size_t d = 0; d < kept.size(); ++d) {
      if (m.detection[d] == MatchStatus::kTruePositive) ++tp_;
      if (m.detection[d] != MatchStatus::kFalsePositive) continue;
      ++fp_;
      fp_tracks_.insert({flight_no, kept[d].track_id});
      if (truth) ++fp_sources_[fp_source(i, kept[d].box)];
    }
    for (std::size_t t = 0; t < boxes.size(); ++t) {
      const data::Object& o = *objects[t];
      const bool matched = m.gt_detection[t] >= 0;
      objects_.insert({flight_no, o.id});
      auto& here = present[o.id];
      here.resize(n, false);
      here[i] = true;
      if (o.horizon == data::Horizon::kAbove) truth_above_ += 1, tp_above_ += matched;
      if (o.horizon == data::Horizon::kBelow) truth_below_ += 1, tp_below_ += matched;
      const Detection* d = matched ? &kept[std::size_t(m.gt_detection[t])] : nullptr;
      if (const int b = o.planned() ? range_bin(o.range_m) : -1; b >= 0) {
        ++bin_truth_[std::size_t(b)];
        bin_objects_[std::size_t(b)].insert({flight_no, o.id});
        if (d && d->track_id >= 0) ++bin_tracked_[std::size_t(b)];
        if (d && std::isfinite(d->range_m) && o.range_m > 0)
          bin_range_errors_[std::size_t(b)].push_back(std::abs(d->range_m - o.range_m) / o.range_m);
      }
      if (!matched) continue;
      if (std::isfinite(d->angular_rate_deg_s)) {
        const double r = true_rate(i, o);
        if (std::isfinite(r))
          are_sum_ += std::abs(double(d->angular_rate_deg_s) - r), ++are_samples_;
      }
      const std::int64_t id = track[m.gt_detection[t]];
      auto& seq = paper_track[o.id];
      seq.resize(n, kNoTrack);
      seq[i] = id;
      auto last = last_track.find(o.id);
      if (last != last_track.end() && last->second != id) ++id_switches_;
      last_track[o.id] = id;
    }

    // Planned objects: paper encounters, and the AOT rows (pairwise rule, every object with a
    // range, as the evaluator's truth rows).
    for (const auto& o : frame.objects) {
      if (!o.planned()) continue;
      if (o.range_m < params_.edr_range_m) first_close.emplace(o.id, i);
      std::vector<std::int64_t> ids;
      for (std::size_t d = 0; d < kept.size(); ++d)
        if (extended_iou(o.box, kept[d].box, mp.min_area) >= mp.match_iou) ids.push_back(track[d]);
      planned_frames_.push_back({o.range_m, !ids.empty()});
      if (o.range_m <= params_.aot.max_range_m)
        rows[o.id].push_back({frame.time_ns, frame.index, o.range_m, std::move(ids)});
    }
  }

  per_flight_.push_back(
      {tp_ - before.tp, fp_ - before.fp, truth_ - before.truth, frames_ - before.frames});

  // Paper EDR (strict rule, header comment): the run that ends at the frame before the first
  // close one, of frames where the object is present (observable) and matched by one track;
  // -1 when there is no such run.
  const auto run_seconds = [&](std::size_t k, auto&& same_as_last) {
    if (k == 0 || !same_as_last(k - 1)) return -1.0;
    std::size_t j = k - 1;
    while (j > 0 && same_as_last(j - 1)) --j;
    return double(flight.frames[k - 1].time_ns - flight.frames[j].time_ns) * 1e-9;
  };
  for (const auto& [id, k] : first_close) {
    ++encounters_;
    const auto p = present.find(id);
    if (p == present.end() || run_seconds(k, [&](std::size_t j) { return bool(p->second[j]); }) <
                                  params_.edr_seconds - 1e-9)
      continue;
    ++observable_encounters_;
    const auto t = paper_track.find(id);
    if (t == paper_track.end()) continue;
    const auto& seq = t->second;
    const auto tracked = [&](std::size_t j) { return seq[j] != kNoTrack && seq[j] == seq[k - 1]; };
    if (run_seconds(k, tracked) >= params_.edr_seconds - 1e-9) ++tracked_encounters_;
  }

  // AOT encounters (calculate_encounters.py): rows sorted by object, time, blob.frame; a new
  // encounter at a blob.frame difference < 0 or > max_gap_frames, or at an object change; valid
  // with >= min_frames rows and a minimum range <= min_range_m.
  const auto& ap = params_.aot;
  for (auto& [id, r] : rows) {
    std::stable_sort(r.begin(), r.end(), [](const EncounterRow& a, const EncounterRow& b) {
      return a.time_ns != b.time_ns ? a.time_ns < b.time_ns : a.index < b.index;
    });
    std::size_t begin = 0;
    for (std::size_t i = 1; i <= r.size(); ++i) {
      const bool cut = i == r.size() || r[i].index - r[i - 1].index < 0 ||
                       r[i].index - r[i - 1].index > ap.max_gap_frames;
      if (!cut) continue;
      float min_range = std::numeric_limits<float>::infinity();
      for (std::size_t k = begin; k < i; ++k) min_range = std::min(min_range, r[k].range_m);
      if (int(i - begin) >= ap.min_frames && min_range <= ap.min_range_m) {
        Encounter e;
        for (std::size_t k = begin; k < i; ++k)
          e.push_back({r[k].range_m, r[k].index, std::move(r[k].track_ids)});
        encounters_aot_.push_back(std::move(e));
      }
      begin = i;
    }
  }
}

bool TrackMetricsCounter::aot_detected(const Encounter& e) const {
  // compute_airborne_metrics.py, augment_with_moving_most_common_track_id_count_per_encounter
  // and augment_with_detection_info: the share of row i is 0 until a full window has passed,
  // then (count of the most common matched track in rows i-W+1..i) / W, -1 (no track) not
  // counted. The first row whose share reaches min_share decides: detected when its range is
  // >= detect_range_m or it is fewer than W blob.frames after the encounter's first.
  const auto& ap = params_.aot;
  const std::size_t w = std::size_t(ap.window_frames);
  for (std::size_t i = 0; i < e.size(); ++i) {
    double share = 0;
    if (i + 1 >= w) {
      std::unordered_map<std::int64_t, int> count;
      int best = 0;
      for (std::size_t k = i + 1 - w; k <= i; ++k)
        for (const std::int64_t id : e[k].track_ids)
          // Tracked results: only real ids (the evaluator's -1 is "no track"). Untracked
          // results: every detection is its own track, so each id is counted.
          if (id >= 0 || !any_track_id_) best = std::max(best, ++count[id]);
      share = double(best) / double(w);
    }
    if (share >= ap.min_share)
      return e[i].range_m >= ap.detect_range_m || e[i].index - e.front().index < ap.window_frames;
  }
  return false;
}

TrackMetrics TrackMetricsCounter::metrics() const {
  TrackMetrics m;
  m.score_threshold = params_.score_threshold;
  if (!params_.size_thresholds.empty()) {
    m.size_edges_px = params_.size_edges_px;
    m.size_thresholds = params_.size_thresholds;
  }
  m.frames = frames_;
  m.truth = truth_;
  m.objects = std::int64_t(objects_.size());
  m.flights = flights_;
  m.true_positives = tp_;
  m.false_positives = fp_;
  m.id_switches = id_switches_;
  m.encounters = encounters_;
  m.observable_encounters = observable_encounters_;
  m.tracked_encounters = tracked_encounters_;
  m.precision = ratio(double(tp_), double(tp_ + fp_));
  m.recall = ratio(double(tp_), double(truth_));
  m.fppi = ratio(double(fp_), double(frames_));
  m.idspi = ratio(double(id_switches_), double(frames_));
  m.edr = ratio(double(tracked_encounters_), double(observable_encounters_));
  m.precision_ci = wilson_interval(tp_, tp_ + fp_);
  m.recall_ci = wilson_interval(tp_, truth_);
  m.edr_ci = wilson_interval(tracked_encounters_, observable_encounters_);
  const FlightIntervals fi = flight_intervals(per_flight_, params_.bootstrap_resamples);
  m.precision_ci_flights = fi.precision;
  m.recall_ci_flights = fi.recall;
  m.fppi_ci_flights = fi.fppi;
  // A side without objects (e.g. a set whose horizon is unclear throughout) has no precision:
  // 0 / (0 + FP) would read as a detector that is wrong there.
  const auto split = [this](std::int64_t truth, std::int64_t tp) {
    return HorizonSplit{truth, tp, truth > 0 ? ratio(double(tp), double(tp + fp_)) : kNaN,
                        ratio(double(tp), double(truth))};
  };
  m.above = split(truth_above_, tp_above_);
  m.below = split(truth_below_, tp_below_);
  m.false_positives_by_source = fp_sources_;
  m.are_samples = are_samples_;
  m.are_deg_s = ratio(are_sum_, double(are_samples_));
  if (are_samples_)
    m.are_truth = are_sidecar_ && are_boxes_ ? "sidecar+boxes" : are_sidecar_ ? "sidecar" : "boxes";
  const auto& edges = params_.range_bins_m;
  for (std::size_t b = 0; b + 1 < edges.size(); ++b) {
    RangeTrackBin bin;
    bin.lo = edges[b];
    bin.hi = edges[b + 1];
    bin.truth = bin_truth_[b];
    bin.tracked = bin_tracked_[b];
    bin.p_track = ratio(double(bin.tracked), double(bin.truth));
    bin.p_track_ci = wilson_interval(bin.tracked, bin.truth);
    bin.objects = std::int64_t(bin_objects_[b].size());
    std::vector<float> e = bin_range_errors_[b];
    bin.range_samples = std::int64_t(e.size());
    if (!e.empty()) {
      std::sort(e.begin(), e.end());
      const std::size_t h = e.size() / 2;
      bin.median_range_error = e.size() % 2 ? e[h] : 0.5 * (double(e[h - 1]) + double(e[h]));
      double sum = 0;
      for (const float x : e) sum += x;
      bin.mean_range_error = sum / double(e.size());
    }
    m.by_range.push_back(bin);
  }

  AotMetrics& a = m.aot;
  const auto& ap = params_.aot;
  a.encounters = std::int64_t(encounters_aot_.size());
  for (const auto& e : encounters_aot_) {
    a.detected_encounters += aot_detected(e);
    for (const auto& f : e)
      if (std::isnan(a.max_encounter_range_m) || f.range_m > a.max_encounter_range_m)
        a.max_encounter_range_m = f.range_m;
  }
  a.edr_300 = ratio(double(a.detected_encounters), double(a.encounters));
  a.edr_300_ci = wilson_interval(a.detected_encounters, a.encounters);
  a.flights = flights_;
  // Untracked results: each false positive is its own track.
  a.false_tracks = any_track_id_ ? std::int64_t(fp_tracks_.size()) : fp_;
  a.hfar = ratio(double(a.false_tracks), double(flights_) * ap.hours_per_flight);
  a.false_positives = fp_;
  a.fppi = m.fppi;
  // compute_probability_of_detection_of_planned_intruders: 0 <= range <= max encounter range.
  for (const auto& [range, detected] : planned_frames_)
    if (range >= 0 && range <= a.max_encounter_range_m) ++a.afdr_truth, a.afdr_detected += detected;
  a.afdr = ratio(double(a.afdr_detected), double(a.afdr_truth));
  return m;
}

Json to_json(const TrackMetrics& m) {
  auto split = [](const HorizonSplit& s) {
    return Json{{"truth", s.truth},
                {"true_positives", s.true_positives},
                {"precision", number_or_null(s.precision)},
                {"recall", number_or_null(s.recall)}};
  };
  const AotMetrics& a = m.aot;
  Json j;
  j["score_threshold"] = m.score_threshold;
  if (!m.size_thresholds.empty()) {
    j["size_edges_px"] = m.size_edges_px;
    j["size_thresholds"] = m.size_thresholds;
  }
  j["frames"] = m.frames;
  j["flights"] = m.flights;
  j["truth"] = m.truth;
  j["objects"] = m.objects;
  j["true_positives"] = m.true_positives;
  j["false_positives"] = m.false_positives;
  j["id_switches"] = m.id_switches;
  j["encounters"] = m.encounters;
  j["observable_encounters"] = m.observable_encounters;
  j["tracked_encounters"] = m.tracked_encounters;
  j["precision"] = number_or_null(m.precision);
  j["recall"] = number_or_null(m.recall);
  j["fppi"] = number_or_null(m.fppi);
  j["idspi"] = number_or_null(m.idspi);
  j["edr"] = number_or_null(m.edr);
  j["precision_ci"] = to_json(m.precision_ci);
  j["recall_ci"] = to_json(m.recall_ci);
  j["edr_ci"] = to_json(m.edr_ci);
  j["precision_ci_flights"] = to_json(m.precision_ci_flights);
  j["recall_ci_flights"] = to_json(m.recall_ci_flights);
  j["fppi_ci_flights"] = to_json(m.fppi_ci_flights);
  j["horizon"] = {{"above", split(m.above)}, {"below", split(m.below)}};
  j["are_deg_s"] = number_or_null(m.are_deg_s);
  j["are_samples"] = m.are_samples;
  j["are_truth"] = m.are_truth;
  j["false_positives_by_source"] = m.false_positives_by_source;
  Json bins = Json::array();
  for (const RangeTrackBin& b : m.by_range)
    bins.push_back({{"lo", b.lo},
                    {"hi", b.hi},
                    {"truth", b.truth},
                    {"tracked", b.tracked},
                    {"p_track", number_or_null(b.p_track)},
                    {"p_track_ci", to_json(b.p_track_ci)},
                    {"objects", b.objects},
                    {"range_samples", b.range_samples},
                    {"median_range_error", number_or_null(b.median_range_error)},
                    {"mean_range_error", number_or_null(b.mean_range_error)}});
  j["by_range"] = std::move(bins);
  j["aot"] = {{"edr_300", number_or_null(a.edr_300)},
              {"edr_300_ci", to_json(a.edr_300_ci)},
              {"hfar", number_or_null(a.hfar)},
              {"fppi", number_or_null(a.fppi)},
              {"afdr", number_or_null(a.afdr)},
              {"encounters", a.encounters},
              {"detected_encounters", a.detected_encounters},
              {"flights", a.flights},
              {"false_tracks", a.false_tracks},
              {"false_positives", a.false_positives},
              {"max_encounter_range_m", number_or_null(a.max_encounter_range_m)},
              {"afdr_truth", a.afdr_truth},
              {"afdr_detected", a.afdr_detected}};
  return j;
}

}  // namespace airtrack::eval
