#include "pipeline/intruder_state.hpp"

#include <cmath>
#include <set>
#include <string>

#include "core/error.hpp"
#include "data/camera.hpp"

namespace airtrack::pipeline {

double tcpa(double t_i, double a_i, double t_j, double a_j) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (!std::isfinite(t_i) || !std::isfinite(t_j) || !std::isfinite(a_i) || !std::isfinite(a_j))
    return nan;
  if (!(t_j > t_i) || !(a_i > 0) || !(a_j > a_i)) return nan;
  return (t_j - t_i) / (-1.0 + std::sqrt(a_j / a_i));
}

double IntruderStateParams::deg_per_px_at(int width) const {
  return data::deg_per_px_or_pinhole(deg_per_px, width, hfov_deg);
}

IntruderState::IntruderState(IntruderStateParams params) : params_(params) {
  if (!(params_.measurement_sigma_px > 0))
    config_error("intruder state: measurement_sigma_px must be > 0, got " +
                 std::to_string(params_.measurement_sigma_px));
  if (!(params_.acceleration_noise >= 0))
    config_error("intruder state: acceleration_noise must be >= 0, got " +
                 std::to_string(params_.acceleration_noise));
  if (params_.tcpa_window < 1)
    config_error("intruder state: tcpa_window must be >= 1, got " +
                 std::to_string(params_.tcpa_window));
  if (!(params_.range_alpha >= 0 && params_.range_alpha <= 1))
    config_error("intruder state: range_alpha must be in [0, 1], got " +
                 std::to_string(params_.range_alpha));
  if (!(params_.deg_per_px >= 0) || !(params_.hfov_deg > 0 && params_.hfov_deg < 180))
    config_error("intruder state: deg_per_px must be >= 0 and hfov_deg in (0, 180), got " +
                 std::to_string(params_.deg_per_px) + " and " + std::to_string(params_.hfov_deg));
  set_frame_width(2448);
}

void IntruderState::set_frame_width(int width) {
  if (width < 1)
    usage_error("intruder state: frame width must be >= 1, got " + std::to_string(width));
  deg_per_px_ = params_.deg_per_px_at(width);
}

void IntruderState::predict(TrackState& s, double dt) const {
  // Constant acceleration per axis: p += v dt + a dt^2 / 2, v += a dt; state (x, y, vx, vy, ax,
  // ay), so axis k of derivative i sits at index 2 i + k.
  const double q = params_.acceleration_noise;
  const double d2 = dt * dt, d3 = d2 * dt, d4 = d3 * dt, d5 = d4 * dt;
  const Eigen::Matrix3d F1 = (Eigen::Matrix3d() << 1, dt, d2 / 2, 0, 1, dt, 0, 0, 1).finished();
  const Eigen::Matrix3d Q1 =
      q * (Eigen::Matrix3d() << d5 / 20, d4 / 8, d3 / 6, d4 / 8, d3 / 3, d2 / 2, d3 / 6, d2 / 2, dt)
              .finished();
  Matrix6 F = Matrix6::Zero(), Q = Matrix6::Zero();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 2; ++k) {
        F(2 * i + k, 2 * j + k) = F1(i, j);
        Q(2 * i + k, 2 * j + k) = Q1(i, j);
      }
  s.x = F * s.x;
  s.P = F * s.P * F.transpose() + Q;
}

void IntruderState::correct(TrackState& s, const Eigen::Vector2d& z) const {
  Eigen::Matrix<double, 2, 6> H = Eigen::Matrix<double, 2, 6>::Zero();
  H(0, 0) = H(1, 1) = 1;
  const Eigen::Matrix2d R =
      Eigen::Matrix2d::Identity() * params_.measurement_sigma_px * params_.measurement_sigma_px;
  const Eigen::Matrix2d S = H * s.P * H.transpose() + R;
  const Eigen::Matrix<double, 6, 2> K = s.P * H.transpose() * S.inverse();
  s.x += K * (z - H * s.x);
  // Joseph form: stays symmetric positive definite.
  const Matrix6 I_KH = Matrix6::Identity() - K * H;
  s.P = I_KH * s.P * I_KH.transpose() + K * R * K.transpose();
}

std::vector<IntruderEstimate> IntruderState::update(double t,
                                                    const std::vector<Detection>& tracked) {
  if (!std::isfinite(t) || !(t > last_t_))
    input_error("intruder state: time " + std::to_string(t) +
                " s is not after the previous update's " + std::to_string(last_t_) + " s");
  std::set<std::int64_t> seen;  // checked before any change, so a rejected frame changes nothing
  for (const Detection& d : tracked)
    if (d.track_id >= 0 && !seen.insert(d.track_id).second)
      input_error("intruder state: track " + std::to_string(d.track_id) +
                  " twice at t = " + std::to_string(t) + " s");
  last_t_ = t;
  ++frame_;

  std::vector<IntruderEstimate> out;
  for (const Detection& d : tracked) {
    if (d.track_id < 0) continue;
    const Eigen::Vector2d z(d.box.cx(), d.box.cy());
    auto it = tracks_.find(d.track_id);
    if (it == tracks_.end()) {
      TrackState s;
      s.x = Vector6::Zero();
      s.x.head<2>() = z;
      const double sm = params_.measurement_sigma_px, sv = params_.initial_velocity_sigma,
                   sa = params_.initial_acceleration_sigma;
      s.P = (Vector6() << sm * sm, sm * sm, sv * sv, sv * sv, sa * sa, sa * sa)
                .finished()
                .asDiagonal();
      it = tracks_.emplace(d.track_id, std::move(s)).first;
    } else {
      predict(it->second, t - it->second.t);
      correct(it->second, z);
    }
    TrackState& s = it->second;
    s.t = t;
    s.last_frame = frame_;
    ++s.updates;

    s.samples.push_back({frame_, t, d.box.area()});
    while (frame_ - s.samples.front().frame > params_.tcpa_window) s.samples.pop_front();
    if (std::isfinite(d.range_m))
      s.range_m =
          std::isnan(s.range_m)
              ? d.range_m
              : float(params_.range_alpha * d.range_m + (1.0 - params_.range_alpha) * s.range_m);

    IntruderEstimate e;
    e.track_id = d.track_id;
    e.t = t;
    e.position = {s.x(0), s.x(1)};
    e.velocity = {s.x(2), s.x(3)};
    e.acceleration = {s.x(4), s.x(5)};
    e.angular_rate_deg_s = deg_per_px_ * std::hypot(s.x(2), s.x(3));
    if (s.samples.size() >= 2) {
      const Sample &i = s.samples.front(), &j = s.samples.back();
      e.tcpa_s = tcpa(i.t, i.area, j.t, j.area);
    }
    e.range_m = s.range_m;
    e.updates = s.updates;
    out.push_back(e);
  }

  for (auto it = tracks_.begin(); it != tracks_.end();)
    it = frame_ - it->second.last_frame > params_.max_missed ? tracks_.erase(it) : std::next(it);
  return out;
}

void IntruderState::drop(std::int64_t id) { tracks_.erase(id); }

void IntruderState::reset() {
  tracks_.clear();
  frame_ = 0;
  last_t_ = -std::numeric_limits<double>::infinity();
}

const IntruderState::Vector6* IntruderState::state(std::int64_t id) const {
  auto it = tracks_.find(id);
  return it == tracks_.end() ? nullptr : &it->second.x;
}

const IntruderState::Matrix6* IntruderState::covariance(std::int64_t id) const {
  auto it = tracks_.find(id);
  return it == tracks_.end() ? nullptr : &it->second.P;
}

}  // namespace airtrack::pipeline
