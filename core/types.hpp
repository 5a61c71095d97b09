#pragma once
// Small value types shared across layers, with their JSON forms.

#include <cstdint>
#include <limits>
#include <string>

#include "core/config.hpp"

namespace airtrack {

/// An axis-aligned box in pixels. box: x_left, y_top, w, h (the AOT `bb` order).
struct Box {
  double x = 0, y = 0, w = 0, h = 0;

  double cx() const { return x + w / 2; }
  double cy() const { return y + h / 2; }
  double area() const { return w * h; }
  double right() const { return x + w; }
  double bottom() const { return y + h; }
  static Box from_center(double cx, double cy, double w, double h) {
    return {cx - w / 2, cy - h / 2, w, h};
  }
  bool operator==(const Box& o) const { return x == o.x && y == o.y && w == o.w && h == o.h; }
};

/// Intersection over union; 0 when either box is empty.
double iou(const Box& a, const Box& b);

/// One detector output in image pixels.
struct Detection {
  Box box;
  float score = 0;
  std::int64_t track_id = -1;  ///< -1: not tracked
  std::string label = "airborne";
  /// The detector's track offset (paper III-B, CenterTrack): previous centre minus current
  /// centre, pixels, in the current frame's (aligned) coordinates; 0 when not predicted.
  double track_dx = 0, track_dy = 0;
  /// The detector's range estimate (exp of the log-distance head), metres; NaN when none. In
  /// the chain's tracked output: the intruder state's smoothed range (pipeline/intruder_state).
  float range_m = std::numeric_limits<float>::quiet_NaN();
  /// The intruder state's angular rate of the track, deg/s; NaN when none (untracked, or the
  /// track's first frame, whose velocity is not yet observed).
  float angular_rate_deg_s = std::numeric_limits<float>::quiet_NaN();
};

/// Box as `[x_left, y_top, w, h]`.
Json to_json(const Box& b);
/// Reads `[x_left, y_top, w, h]`; an input Error `<where>: expected 4 numbers, got ...` for
/// anything else, and for a negative width or height.
Box box_from_json(const Json& j, const std::string& where);

/// The AOT results-file form: `{"x": cx, "y": cy, "w", "h", "s", "n", "track_id"}` with x, y the
/// box CENTRE, plus `range_m` and `angular_rate_deg_s` when known (keys
/// the AOT evaluator ignores; `airtrack eval` scores range error and ARE from them).
Json to_json(const Detection& d);
Detection detection_from_json(const Json& j, const std::string& where);

}  // namespace airtrack
