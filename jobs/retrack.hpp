#pragma once
// `airtrack eval retrack`: the chain's two tracking branches replayed from what they were fed.
//
// `airtrack track` and `airtrack eval` write `tracker_inputs.json` beside their results: per
// flight, per frame, the time, whether the frame had a pair, the warp of frame t-1 onto t and
// the detections each branch got (the detector's for SC off, the classifier's survivors for
// SC on), with their track offsets and range estimates. Detection and the classifier do not
// depend on the tracker's or the intruder state's parameters, so replaying those inputs with
// other `tracker` / `intruder` settings gives exactly the results the whole chain would give
// with them, in milliseconds a frame instead of the detector's second: the tracker is tuned on
// val this way (the thresholds and the metrics are applied as `airtrack eval` applies them).
// With another classifier the replay reads the frames again and runs only that classifier on
// the stored detections: a classifier is compared on one detector's outputs in minutes.
//
// File: {"version": 1, "has_sc": bool, "flights": [{"id": flight id, "frames": [{"img_name":
// "<flight>/<img>", "t_s", "run": false for a frame the reader skipped (no tracker update),
// "has_pair", "prev_to_cur": [9 numbers, row-major], "detections": [...], "classified": [...]}]}]},
// each detection {"box": [x_left, y_top, w, h], "s", "n", "dx", "dy", "range_m" (null: none)}.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <vector>

#include <c10/core/Device.h>

#include "core/config.hpp"
#include "core/types.hpp"
#include "data/dataset.hpp"
#include "jobs/track.hpp"

namespace airtrack::jobs {

inline constexpr const char* kTrackerInputsFile = "tracker_inputs.json";
inline constexpr int kTrackerInputsVersion = 1;

/// A detection as the tracker inputs store it (the fields the branches read, exactly).
Json tracker_input_json(const Detection& d);
/// Its reverse; an input Error naming `where` for a malformed entry.
Detection tracker_input_from_json(const Json& j, const std::string& where);

/// One frame of pipeline::FrameOutput as the tracker inputs store it; `run`: false for a frame
/// the chain skipped (unreadable image: no tracker update).
Json tracker_input_frame(const data::Flight& flight, const data::Frame& frame, double t_s, bool run,
                         const pipeline::FrameOutput& o);

struct RetrackRun {
  std::int64_t flights = 0, frames = 0;
  bool has_sc = false;
  double classifier_threshold = -1;  ///< with a classifier run again: its threshold
  eval::TrackMetrics sc_off, sc_on;  ///< sc_on equals sc_off without a classifier
};

/// Replays `inputs_json` (a tracker_inputs.json) through both branches with `config`'s tracker
/// and intruder parameters, scores them against `data` with its metrics (SC on at
/// sc_on_score_threshold) and writes results.json, results_sc_off.json, metrics.json,
/// report.md with its plots and config.resolved.json into `out` (empty or new unless
/// overwrite). Input errors name the file and the entry.
///
/// With `classifier` (a `train classify` checkpoint, at config.classifier_threshold: -1 = its
/// run's operating threshold; under config.inference on `device`) SC on is fed what that
/// classifier keeps of each frame's stored SC-off detections instead of the stored survivors:
/// the frame and its predecessor are read again from `data` and the predecessor warped by the
/// stored warp, so the classifier sees the chain's very crops and the result is what
/// `airtrack eval` would give with it and the same detector (the detector, a second a frame,
/// does not run: a classifier is compared in minutes). The inputs need not have had one. The
/// inputs with the new survivors go to `out`/tracker_inputs.json, for `eval thresholds --inputs`.
RetrackRun retrack(const TrackConfig& config, const std::filesystem::path& inputs_json,
                   const std::filesystem::path& data, const std::filesystem::path& out,
                   bool overwrite = false,
                   const std::optional<std::filesystem::path>& classifier = std::nullopt,
                   c10::Device device = c10::Device(c10::kCPU));

}  // namespace airtrack::jobs
