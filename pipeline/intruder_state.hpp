#pragma once
// Intruder state estimation (paper section III-E): per track a 2-D Kalman filter with a constant
// acceleration model gives the pixel velocity and acceleration of the box centre, the angular
// rate r = theta * sqrt(vx^2 + vy^2), the time to the closest point of approach from the growth
// of the box area, and a smoothed range.
//
// Coordinates: frame pixels, x right, y down; a detection's centre is box.cx(), box.cy()
// (core/types.hpp). Times are seconds (the frames' timestamps); steps need not be regular.

#include <cstdint>
#include <deque>
#include <limits>
#include <map>
#include <vector>

#include <Eigen/Dense>
#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"

namespace airtrack::pipeline {

/// tCPA(i, j) = (t_j - t_i) / (-1 + sqrt(a_j / a_i)) (paper III-E, after Glozman et al.), s:
/// the time after t_j at which an intruder closing at a constant speed is nearest, from its box
/// areas a_i, a_j (px^2) at times t_i < t_j (s). NaN unless t_j > t_i, a_i > 0 and a_j > a_i
/// (an area that does not grow gives no approach), or when an input is not finite.
double tcpa(double t_i, double a_i, double t_j, double a_j);

struct IntruderStateParams {
  double measurement_sigma_px = 1.0;  ///< px: std of the measured centre, each axis
  /// Process noise: the continuous white-noise jerk model, this being the jerk's power spectral
  /// density q (px^2 / s^5), each axis independently. Over a step dt the state (p, v, a) of one
  /// axis gains Q = q [dt^5/20 dt^4/8 dt^3/6; dt^4/8 dt^3/3 dt^2/2; dt^3/6 dt^2/2 dt], which adds
  /// up consistently when a step is split, so irregular timestamps need no re-tuning.
  double acceleration_noise = 5.0;
  /// deg / px: the paper's theta; 0: the pinhole camera's at the image centre for the frames'
  /// width, atan(1 / fx) with fx = (width / 2) / tan(hfov_deg / 2) (data::PinholeCamera), so a
  /// frame downscaled 2x gets twice the AOT camera's 0.0156625 at 2448 px.
  double deg_per_px = 0;
  double hfov_deg = 37.0;    ///< deg: the camera's horizontal field of view (AOT: 37)
  int tcpa_window = 10;      ///< frames (update calls) between samples i and j for tCPA
  double range_alpha = 0.3;  ///< weight of a new range in its exponential smoothing
  double initial_velocity_sigma = 100.0;      ///< px/s: prior std of a new track's velocity (0)
  double initial_acceleration_sigma = 100.0;  ///< px/s^2: prior std of its acceleration (0)
  int max_missed = 5;  ///< frames (update calls) a track is kept without a detection

  template <class V>
  void fields(V& v) {
    v("measurement_sigma_px", measurement_sigma_px, config::in_range(1e-6, 1e6));
    v("acceleration_noise", acceleration_noise, config::in_range(0.0, 1e12));
    v("deg_per_px", deg_per_px, config::in_range(0.0, 180.0));
    v("hfov_deg", hfov_deg, config::in_range(1e-6, 179.0));
    v("tcpa_window", tcpa_window, config::in_range(1, 1000000));
    v("range_alpha", range_alpha, config::in_range(0.0, 1.0));
    v("initial_velocity_sigma", initial_velocity_sigma, config::in_range(1e-6, 1e12));
    v("initial_acceleration_sigma", initial_acceleration_sigma, config::in_range(1e-6, 1e12));
    v("max_missed", max_missed, config::in_range(0, 1000000));
  }
  /// deg / px for frames `width` px wide: deg_per_px when > 0, else from hfov_deg (above).
  double deg_per_px_at(int width) const;
};

/// One track's state after the update at time t.
struct IntruderEstimate {
  std::int64_t track_id = -1;
  double t = 0;                   ///< s
  cv::Point2d position;           ///< px: filtered box centre
  cv::Point2d velocity;           ///< px/s
  cv::Point2d acceleration;       ///< px/s^2
  double angular_rate_deg_s = 0;  ///< deg/s: deg_per_px * sqrt(vx^2 + vy^2)
  /// s: tcpa() between the oldest sample within tcpa_window frames and this one; NaN with fewer
  /// than 2 samples or an area that does not grow.
  double tcpa_s = std::numeric_limits<double>::quiet_NaN();
  /// m: exponentially smoothed detector range, r <- alpha r_new + (1 - alpha) r (the first
  /// range taken as it is; detections without a range leave it); NaN before any range.
  float range_m = std::numeric_limits<float>::quiet_NaN();
  /// Detections the track's filter has taken, this one included: 1 on its first frame, whose
  /// velocity (and so angular rate) is the prior's 0, not a measurement.
  std::int64_t updates = 0;
};

class IntruderState {
 public:
  using Params = IntruderStateParams;
  using Vector6 = Eigen::Matrix<double, 6, 1>;  ///< (x, y, vx, vy, ax, ay)
  using Matrix6 = Eigen::Matrix<double, 6, 6>;

  explicit IntruderState(IntruderStateParams params = {});

  /// One frame at time `t` (s; greater than the previous update's). `tracked`: the frame's
  /// detections with track ids (pipeline/offset_tracker.hpp); those with track_id < 0 are
  /// ignored, and an id twice in one frame is an input error. A new id starts a filter at its
  /// centre (velocity and acceleration 0 with the initial sigmas); a known one is predicted over
  /// dt = t - (its last update's t) and corrected with its centre. Tracks absent for more than
  /// max_missed frames are dropped. Returns one estimate per tracked detection, in their order.
  std::vector<IntruderEstimate> update(double t, const std::vector<Detection>& tracked);

  /// The width (px) of the frames to come, which sets deg / px when Params::deg_per_px is 0;
  /// until called, the AOT camera's 2448.
  void set_frame_width(int width);

  /// Forgets a track (no-op for an unknown id).
  void drop(std::int64_t id);
  /// Forgets every track, the frame count and the last time.
  void reset();

  /// The filter state and covariance of a live track; nullptr for an unknown id.
  const Vector6* state(std::int64_t id) const;
  const Matrix6* covariance(std::int64_t id) const;
  std::size_t size() const { return tracks_.size(); }
  const Params& params() const { return params_; }

 private:
  struct Sample {
    std::int64_t frame;
    double t, area;
  };
  struct TrackState {
    Vector6 x;
    Matrix6 P;
    double t = 0;                 // s: time of the last update
    std::int64_t last_frame = 0;  // update call that last saw the track
    std::int64_t updates = 0;     // detections taken
    std::deque<Sample> samples;   // within tcpa_window frames of the newest
    float range_m = std::numeric_limits<float>::quiet_NaN();
  };

  void predict(TrackState& s, double dt) const;
  void correct(TrackState& s, const Eigen::Vector2d& z) const;

  Params params_;
  double deg_per_px_;  // params_.deg_per_px_at(the frame width)
  std::map<std::int64_t, TrackState> tracks_;
  std::int64_t frame_ = 0;  // update calls so far
  double last_t_ = -std::numeric_limits<double>::infinity();
};

}  // namespace airtrack::pipeline
