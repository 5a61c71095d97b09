#include "data/synth/generator.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include <spdlog/spdlog.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/failpoint.hpp"
#include "core/fs.hpp"
#include "core/progress.hpp"
#include "core/runtime.hpp"
#include "data/aot.hpp"
#include "data/aot_writer.hpp"
#include "data/sidecar.hpp"
#include "data/synth/footage_background.hpp"
#include "data/synth/photo_background.hpp"
#include "data/synth/render_objects.hpp"
#include "data/synth/render_scene.hpp"

namespace airtrack::data::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
std::uint64_t mix(std::uint64_t a, std::uint64_t b) { return splitmix(a ^ splitmix(b + 0x51ull)); }

/// xoshiro256**: our own generator and distributions, so a seed gives the same data with any
/// standard library.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) {
    for (auto& w : s_) w = seed = splitmix(seed);
  }
  std::uint64_t next() {
    const std::uint64_t r = rotl(s_[1] * 5, 7) * 9, t = s_[1] << 17;
    s_[2] ^= s_[0], s_[3] ^= s_[1], s_[1] ^= s_[2], s_[0] ^= s_[3], s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return r;
  }
  double uniform() { return (next() >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  double log_uniform(double a, double b) { return a * std::pow(b / a, uniform()); }
  bool chance(double p) { return uniform() < p; }
  int integer(int lo, int hi) { return lo + int(next() % std::uint64_t(hi - lo + 1)); }
  double normal() {
    const double u1 = std::max(uniform(), 1e-300), u2 = uniform();
    return std::sqrt(-2 * std::log(u1)) * std::cos(2 * kPi * u2);
  }
  int poisson(double mean) {
    const double l = std::exp(-mean);
    int k = 0;
    for (double p = uniform(); p > l; p *= uniform()) ++k;
    return k;
  }
  cv::Vec3d unit_vector() {
    const double z = uniform(-1, 1), a = uniform(0, 2 * kPi), r = std::sqrt(1 - z * z);
    return {r * std::cos(a), r * std::sin(a), z};
  }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::uint64_t s_[4];
};

// ---- Flight plans: everything random is drawn here, before any pixel -------------------------

struct ObjectPlan {
  std::string id;
  ObjectClass cls = ObjectClass::kOther;
  bool planned = false;
  double size_m = 1;
  cv::Vec3d p0;       ///< position relative to the ownship at t = 0, world
  cv::Vec3d v_rel;    ///< velocity relative to the ownship, world
  cv::Vec3d v_world;  ///< absolute velocity (sets the heading)
  double heading = 0, bank = 0;
  double contrast = -0.2;  ///< intrinsic contrast c0 against the airlight
  double flap_hz = 0, flap_phase = 0;
};

struct Attitude {
  double yaw, pitch, roll;
};

/// A false-positive source in the world: a box model at a world position (moving at `v`).
struct WorldDistractor {
  std::string cls;  ///< vehicle | building | mast | cloud_wisp
  Model model;
  cv::Matx33d R;    ///< body -> world
  cv::Vec3d p0, v;  ///< world position at t = 0, velocity
  double contrast;  ///< signed: > 0 brighter than the background around it
  double softness;  ///< PSF sigma as a share of the projected size (soft cloud edges)
};

/// A false-positive source fixed in the image: lens dust (amplitude < 0) or glare (> 0).
struct ImageDistractor {
  std::string cls;
  cv::Point2d centre;
  double radius_px, amplitude;
};

struct Segment {
  int begin = 0, end = 0;  ///< frames [begin, end)
  Pose pose;               ///< reference camera pose
  cv::Matx33d K;           ///< reference intrinsics (principal point shifted)
  cv::Size size;
};

struct FlightPlan {
  std::string id;
  std::uint64_t seed = 0;
  std::int64_t t0_ns = 0;
  SceneParams scene;
  SensorModel sensor;
  cv::Vec3d C0, v_own;
  double yaw0 = 0, pitch0 = 0;
  double amp[3] = {0, 0, 0}, omega[3] = {0, 0, 0}, phase[3] = {0, 0, 0};
  std::vector<Attitude> jitter;  ///< per frame
  std::vector<Pose> poses;       ///< per frame, jitter included
  std::vector<ObjectPlan> objects;
  std::vector<Segment> segments;
  std::vector<WorldDistractor> world_distractors;
  std::vector<ImageDistractor> image_distractors;
  std::filesystem::path photo;         ///< the background photo; empty: the procedural scene
  std::optional<FootageClip> footage;  ///< the background footage
  /// The sidecar's name for the background ("photo:<file>", "footage:<flight>@<frame>").
  std::string background = "procedural";

  bool on_photo() const { return !photo.empty(); }
  bool on_footage() const { return footage.has_value(); }
  /// A photo or footage: the whole background moves as points at infinity, its horizon unknown.
  bool at_infinity() const { return on_photo() || on_footage(); }

  cv::Vec3d centre(double t) const { return C0 + v_own * t; }
  Attitude smooth(double t) const {
    return {yaw0 + amp[0] * std::sin(omega[0] * t + phase[0]),
            pitch0 + amp[1] * std::sin(omega[1] * t + phase[1]),
            amp[2] * std::sin(omega[2] * t + phase[2])};
  }
  /// The camera pose at time t with frame k's vibration (sub-frame times for motion blur).
  Pose pose_at(double t, int k) const {
    if (footage) {  // the footage's own rotation, frame k's all through its exposure
      Pose p = poses[std::size_t(k)];
      p.C = centre(t);
      return p;
    }
    const Attitude a = smooth(t), j = jitter[k];
    return Pose::from_attitude(a.yaw + j.yaw, a.pitch + j.pitch, a.roll + j.roll, centre(t));
  }
  cv::Vec3d object_position(const ObjectPlan& o, double t) const {
    return centre(t) + o.p0 + o.v_rel * t;
  }
};

std::string hex_id(Rng& rng) {
  static const char* digits = "0123456789abcdef";
  std::string s;
  for (int w = 0; w < 2; ++w) {
    std::uint64_t x = rng.next();
    for (int i = 0; i < 16; ++i, x >>= 4) s += digits[x & 15];
  }
  return s;
}

SceneParams plan_scene(const GenerateConfig& c, Rng& rng, const PinholeCamera& cam) {
  SceneParams s;
  const SceneConfig& sc = c.scene;
  const double total = sc.good_weight + sc.medium_weight + sc.poor_weight;
  const double u = rng.uniform() * total;
  s.visibility = u < sc.good_weight                      ? Visibility::kGood
                 : u < sc.good_weight + sc.medium_weight ? Visibility::kMedium
                                                         : Visibility::kPoor;
  s.ifov_rad = std::atan(1.0 / cam.fx());
  switch (s.visibility) {
    case Visibility::kGood:
      s.visibility_m = rng.uniform(15000, 40000);
      s.horizon_level = rng.uniform(195, 230);
      s.zenith_level = s.horizon_level - rng.uniform(40, 90);
      s.cloud_cover = rng.uniform(0, sc.cloud_cover_max);
      s.sun_strength = rng.uniform(0, 40);
      break;
    case Visibility::kMedium:
      s.visibility_m = rng.uniform(6000, 15000);
      s.horizon_level = rng.uniform(200, 235);
      s.zenith_level = s.horizon_level - rng.uniform(20, 50);
      s.cloud_cover = rng.uniform(0, sc.cloud_cover_max);
      s.sun_strength = rng.uniform(0, 25);
      break;
    case Visibility::kPoor:
      s.visibility_m = rng.uniform(2500, 6000);
      s.horizon_level = rng.uniform(205, 235);
      s.zenith_level = s.horizon_level - rng.uniform(5, 20);
      s.cloud_cover = std::max(sc.cloud_cover_max, rng.uniform(0.5, 0.9));
      s.sun_strength = rng.uniform(0, 10);
      break;
  }
  const double az = rng.uniform(0, 2 * kPi), el = rng.uniform(5, 60) * kDeg;
  s.sun_dir = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), -std::sin(el)};
  s.cloud_altitude_m = rng.uniform(500, 3000);
  s.cloud_scale_m = rng.uniform(800, 3000);
  s.cloud_level = rng.uniform(225, 250);
  s.cloud_shade = rng.uniform(150, 210);
  s.cloud_softness = rng.uniform(0.05, 0.2);
  s.ground_level = rng.uniform(80, 140);
  s.field_contrast = rng.uniform(10, 35);
  s.field_size_m = rng.uniform(120, 450);
  s.field_angle = rng.uniform(0, kPi);
  s.road_probability = rng.uniform(0.05, 0.25);
  s.road_level = rng.uniform(60, 190);
  s.road_width_m = rng.uniform(5, 12);
  s.forest_cover = rng.uniform(0, 0.5);
  s.clutter_density = std::min(1.0, sc.clutter_density * rng.uniform(0.5, 1.5));
  s.seed = std::uint32_t(rng.next());
  return s;
}

ObjectClass pick_class(const IntrudersConfig& c, Rng& rng) {
  const double total = c.airplane_weight + c.helicopter_weight + c.drone_weight;
  const double u = rng.uniform() * total;
  if (u < c.airplane_weight) return ObjectClass::kAirplane;
  if (u < c.airplane_weight + c.helicopter_weight) return ObjectClass::kHelicopter;
  return ObjectClass::kDrone;
}

// An intruder appears at a random pixel and range at time t_s (above or below the horizon as
// drawn), then flies a straight line. Aircraft aim at a point at the drawn miss distance from
// the ownship: under 150 m is a collision or near-collision course (paper section IV-A: 55 %).
bool plan_intruder(const GenerateConfig& c, const FlightPlan& f, const PinholeCamera& cam,
                   ObjectClass cls, Rng& rng, ObjectPlan& o) {
  const IntrudersConfig& ic = c.intruders;
  const double T = c.frames_per_flight / c.fps;
  bool below = rng.chance(ic.below_horizon_fraction);
  const bool collision = rng.chance(ic.collision_fraction);
  for (int attempt = 0; attempt < 400; ++attempt) {
    if (attempt == 200) below = !below;  // e.g. no ground in view: take the other side
    const double ts = rng.uniform(0, 0.6 * T);
    const int k = std::min(c.frames_per_flight - 1, int(ts * c.fps));
    const Pose& pose = f.poses[k];
    const cv::Point2d px(rng.uniform(0.1, 0.9) * cam.width(), rng.uniform(0.1, 0.9) * cam.height());
    const cv::Vec3d d = pose.R_wc * cam.ray(px);
    const double el = std::asin(-d[2]);
    if (below ? el > -0.3 * kDeg : el < 0.3 * kDeg) continue;
    const double r = cls == ObjectClass::kDrone
                         ? rng.uniform(ic.drone_min_range_m, ic.drone_max_range_m)
                         : rng.log_uniform(ic.min_range_m, ic.max_range_m);
    const cv::Vec3d ps = d * r;
    cv::Vec3d v_rel;
    if (cls == ObjectClass::kDrone) {
      const double a = rng.uniform(0, 2 * kPi), sp = rng.uniform(0, 15);
      o.v_world = {sp * std::cos(a), sp * std::sin(a), rng.uniform(-1, 1)};
      v_rel = o.v_world - f.v_own;
    } else {
      const double miss = collision ? rng.uniform(0, 150) : rng.uniform(300, 1500);
      cv::Vec3d e = rng.unit_vector();
      e -= d * e.dot(d);
      e = cv::normalize(e) * miss;
      const double closing = rng.uniform(ic.min_closing_mps, ic.max_closing_mps) *
                             (cls == ObjectClass::kHelicopter ? 0.6 : 1.0);
      v_rel = (e - ps) * (closing / cv::norm(e - ps));
      o.v_world = f.v_own + v_rel;
      const double speed = cv::norm(o.v_world);
      const double lo = cls == ObjectClass::kAirplane ? 20 : 0;
      const double hi = cls == ObjectClass::kAirplane ? 110 : 80;
      if (speed < lo || speed > hi || std::abs(o.v_world[2]) > 12) continue;
    }
    o.v_rel = v_rel;
    o.p0 = ps - v_rel * ts;
    // Stay above the ground over the whole flight (altitude is linear in time).
    const double a0 = -(f.centre(0)[2] + o.p0[2]);
    const double a1 = -(f.centre(T)[2] + o.p0[2] + v_rel[2] * T);
    if (std::min(a0, a1) < 40) continue;
    return true;
  }
  return false;
}

/// The flight's false-positive sources (DistractorsConfig), from a random stream of their own so
/// that their densities leave the rest of the flight as it was.
void plan_distractors(const GenerateConfig& c, const PinholeCamera& cam, FlightPlan& f) {
  const DistractorsConfig& dc = c.distractors;
  Rng rng(mix(f.seed, 0x4000000ull));
  const int n = c.frames_per_flight;
  auto contrast = [&] {
    const double m = rng.uniform(dc.min_contrast, dc.max_contrast);
    return rng.chance(0.5) ? m : -m;
  };
  const int dead = int(std::lround(dc.dead_pixels_per_mp * cam.width() * cam.height() / 1e6));
  for (int i = 0; i < dead; ++i)
    f.sensor.dead_pixels.push_back(
        {rng.integer(0, cam.width() - 1), rng.integer(0, cam.height() - 1)});
  // The world direction of a random pixel (2 % in from the border) of a random frame `k`.
  auto random_view_ray = [&](int& k) {
    k = rng.integer(0, n - 1);
    const cv::Point2d px(rng.uniform(0.02, 0.98) * cam.width(),
                         rng.uniform(0.02, 0.98) * cam.height());
    return cv::Vec3d(f.poses[k].R_wc * cam.ray(px));
  };
  // Ground objects where a ray of some frame meets the ground within 8 km.
  const int ground = rng.poisson(dc.ground_objects_per_flight);
  for (int i = 0, tries = 0; i < ground && tries < 20 * ground; ++tries) {
    int k = 0;
    const cv::Vec3d d = random_view_ray(k);
    const cv::Vec3d C = f.centre(k / c.fps);
    if (d[2] < 1e-3 || -C[2] / d[2] > 8000 * cv::norm(d)) continue;
    const cv::Vec3d P = C + d * (-C[2] / d[2]);
    WorldDistractor w;
    const double kind = rng.uniform(0, 1), heading = rng.uniform(0, 2 * kPi);
    w.R = rotation_zyx(heading, 0, 0);
    w.v = {0, 0, 0};
    if (kind < 0.5) {
      w.cls = "vehicle";
      w.model = cuboid_model(rng.uniform(3.5, 12), rng.uniform(1.6, 2.5), rng.uniform(1.4, 3.5));
      if (rng.chance(0.6)) {
        const double sp = rng.uniform(5, 25);
        w.v = {sp * std::cos(heading), sp * std::sin(heading), 0};
      }
    } else if (kind < 0.85) {
      w.cls = "building";
      w.model = cuboid_model(rng.uniform(8, 40), rng.uniform(6, 25), rng.uniform(3, 15));
    } else {
      w.cls = "mast";
      w.model = cuboid_model(rng.uniform(0.4, 1.5), rng.uniform(0.4, 1.5), rng.uniform(15, 60));
    }
    w.p0 = P - w.v * (k / c.fps);
    w.contrast = contrast();
    w.softness = 0;
    f.world_distractors.push_back(std::move(w));
    ++i;
  }
  // Cloud wisps: above the horizon, 1.5-5 km away, drifting.
  const int wisps = rng.poisson(dc.cloud_wisps_per_flight);
  for (int i = 0, tries = 0; i < wisps && tries < 20 * wisps; ++tries) {
    int k = 0;
    const cv::Vec3d d = random_view_ray(k);
    if (d[2] > -0.01 * cv::norm(d)) continue;  // not above the horizon
    WorldDistractor w;
    w.cls = "cloud_wisp";
    const double size = rng.uniform(30, 120), heading = rng.uniform(0, 2 * kPi);
    w.model = cuboid_model(size, size * rng.uniform(0.4, 0.9), size * rng.uniform(0.15, 0.35));
    w.R = rotation_zyx(heading, 0, 0);
    const double wind = rng.uniform(3, 10), wdir = rng.uniform(0, 2 * kPi);
    w.v = {wind * std::cos(wdir), wind * std::sin(wdir), 0};
    w.p0 = f.centre(k / c.fps) + d / cv::norm(d) * rng.uniform(1500, 5000) - w.v * (k / c.fps);
    const double m = rng.uniform(dc.min_contrast, dc.max_contrast);
    w.contrast = rng.chance(0.7) ? 0.5 * m : -0.3 * m;  // mostly brighter, always faint
    w.softness = rng.uniform(0.15, 0.35);
    f.world_distractors.push_back(std::move(w));
    ++i;
  }
  const int dust = rng.poisson(dc.lens_dust_per_flight);
  for (int i = 0; i < dust; ++i)
    f.image_distractors.push_back({"lens_dust",
                                   {rng.uniform(0, cam.width()), rng.uniform(0, cam.height())},
                                   rng.uniform(3, 12),
                                   -rng.uniform(0.04, 0.12)});
  if (rng.chance(dc.glare_probability))
    f.image_distractors.push_back(
        {"glare",
         {rng.uniform(0, cam.width()), rng.uniform(0, 0.6 * cam.height())},
         rng.uniform(5, 20),
         rng.uniform(0.25, 0.6)});
}

/// Flight `index`; on `footage` (when given) the camera turns as the footage's did, from the
/// planned attitude of frame 0, before anything is placed in view.
FlightPlan plan_flight(const GenerateConfig& c, std::uint64_t seed, int index,
                       const PinholeCamera& cam, const FootageClip* footage = nullptr) {
  Rng rng(mix(seed, std::uint64_t(index)));
  FlightPlan f;
  f.seed = mix(seed, 0x1000000ull + std::uint64_t(index));
  f.id = hex_id(rng);
  f.t0_ns = 1500000000000000000ll + std::int64_t(rng.uniform(0, 2e8)) * 1000000000ll;
  f.scene = plan_scene(c, rng, cam);
  const OwnshipConfig& oc = c.ownship;
  const double speed = rng.uniform(oc.speed_min_mps, oc.speed_max_mps);
  const double alt = rng.uniform(oc.altitude_min_m, oc.altitude_max_m);
  f.yaw0 = rng.uniform(0, 2 * kPi);
  f.pitch0 = rng.uniform(oc.pitch_min_deg, oc.pitch_max_deg) * kDeg;
  f.C0 = {rng.uniform(-5000, 5000), rng.uniform(-5000, 5000), -alt};
  f.v_own = {speed * std::cos(f.yaw0), speed * std::sin(f.yaw0), 0};
  const double amps[3] = {oc.yaw_amplitude_deg, oc.pitch_amplitude_deg, oc.roll_amplitude_deg};
  for (int i = 0; i < 3; ++i) {
    f.amp[i] = amps[i] * kDeg * rng.uniform(0.5, 1.0);
    f.omega[i] = 2 * kPi / rng.uniform(oc.period_min_s, oc.period_max_s);
    f.phase[i] = rng.uniform(0, 2 * kPi);
  }
  const int n = c.frames_per_flight;
  for (int k = 0; k < n; ++k) {
    const double j = oc.jitter_deg * kDeg;
    f.jitter.push_back({j * rng.normal(), j * rng.normal(), j * rng.normal()});
  }
  for (int k = 0; k < n; ++k) f.poses.push_back(f.pose_at(k / c.fps, k));
  if (footage) {
    for (int k = 1; k < n; ++k)
      f.poses[std::size_t(k)].R_wc =
          f.poses[std::size_t(k - 1)].R_wc * footage->rotations[std::size_t(k)].t();
    f.footage = *footage;
    f.background = footage->name();
  }

  // Sensor, fixed per flight.
  f.sensor.read_sigma = rng.uniform(c.noise.read_sigma_min, c.noise.read_sigma_max);
  f.sensor.shot_gain = c.noise.shot_gain;
  f.sensor.vignetting = footage ? 0.0 : c.noise.vignetting;  // footage has its own
  if (footage) f.sensor.read_sigma = topped_up_sigma(f.sensor.read_sigma, footage->noise_sigma);
  const int hot =
      int(std::lround(c.distractors.hot_pixels_per_mp * cam.width() * cam.height() / 1e6));
  for (int i = 0; i < hot; ++i)
    f.sensor.hot_pixels.push_back({rng.integer(0, cam.width() - 1),
                                   rng.integer(0, cam.height() - 1),
                                   std::uint8_t(rng.integer(120, 255))});

  // Intruders, numbered per class.
  std::map<ObjectClass, int> counts;
  const int count = rng.integer(c.intruders.min_per_flight, c.intruders.max_per_flight);
  for (int i = 0; i < count; ++i) {
    ObjectPlan o;
    o.cls = pick_class(c.intruders, rng);
    if (!plan_intruder(c, f, cam, o.cls, rng, o)) continue;
    // On footage, "Synth..." never collides with the ids of the source's own labels.
    o.id =
        std::string(footage ? "Synth" : "") + class_name(o.cls) + std::to_string(++counts[o.cls]);
    o.planned = o.cls != ObjectClass::kDrone || c.intruders.drones_planned;
    o.size_m = o.cls == ObjectClass::kAirplane     ? rng.uniform(9, 18)
               : o.cls == ObjectClass::kHelicopter ? rng.uniform(8, 14)
                                                   : rng.uniform(0.4, 1.5);
    o.heading = rng.uniform(0, 2 * kPi);
    o.bank = rng.uniform(-15, 15) * kDeg;
    const double mag = rng.uniform(c.intruders.min_contrast, c.intruders.max_contrast);
    o.contrast = rng.chance(0.75) ? -mag : 0.6 * mag;
    f.objects.push_back(o);
  }
  // Birds: slow, near, flapping; they cross the view quickly as the ownship flies past.
  const DistractorsConfig& dc = c.distractors;
  const int birds = rng.poisson(dc.birds_per_flight);
  for (int i = 0; i < birds; ++i) {
    ObjectPlan o;
    o.cls = ObjectClass::kBird;
    const double ts = rng.uniform(0, n / c.fps);
    const int k = std::min(n - 1, int(ts * c.fps));
    const cv::Point2d px(rng.uniform(0.05, 0.95) * cam.width(),
                         rng.uniform(0.05, 0.95) * cam.height());
    const cv::Vec3d d = f.poses[k].R_wc * cam.ray(px);
    const double r = rng.uniform(dc.bird_min_range_m, dc.bird_max_range_m);
    const double a = rng.uniform(0, 2 * kPi), sp = rng.uniform(5, 15);
    o.v_world = {sp * std::cos(a), sp * std::sin(a), rng.uniform(-1, 1)};
    o.v_rel = o.v_world - f.v_own;
    o.p0 = d * r - o.v_rel * ts;
    o.size_m = rng.uniform(dc.bird_min_span_m, dc.bird_max_span_m);
    o.contrast = -rng.uniform(0.3, 0.6);
    o.flap_hz = rng.uniform(2, 6);
    o.flap_phase = rng.uniform(0, 2 * kPi);
    o.bank = rng.uniform(-20, 20) * kDeg;
    if (-(f.centre(ts)[2] + d[2] * r) < 5) continue;
    o.id = std::string(footage ? "Synth" : "") + "Bird" + std::to_string(++counts[o.cls]);
    f.objects.push_back(o);
  }
  plan_distractors(c, cam, f);
  // Ground objects and cloud wisps would slide over real ground and clouds: footage has its own.
  if (footage) f.world_distractors.clear();
  return f;
}

// ---- Segments and their reference canvases ---------------------------------------------------

/// Frame pixels -> reference-camera pixels (reference K with the principal point unshifted); the
/// bounding box over the sky mapping and the ground mapping of every frame of [b, e).
cv::Rect2d segment_extent(const FlightPlan& f, const PinholeCamera& cam, int b, int e,
                          const Pose& ref) {
  const cv::Matx33d K = cam.K();
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  auto add = [&](const cv::Point2d& p) {
    x0 = std::min(x0, p.x), y0 = std::min(y0, p.y), x1 = std::max(x1, p.x), y1 = std::max(y1, p.y);
  };
  constexpr int kGrid = 12;
  for (int k = b; k < e; ++k) {
    const Pose& p = f.poses[k];
    const cv::Matx33d Hs = rotation_homography(K, p, K, ref);
    const cv::Matx33d Hg = ground_homography(K, p, K, ref);
    const cv::Vec3d hor = horizon_line(K, p);
    for (int i = 0; i <= kGrid; ++i)
      for (int j = 0; j <= kGrid; ++j) {
        const cv::Point2d q((cam.width() - 1) * i / double(kGrid),
                            (cam.height() - 1) * j / double(kGrid));
        add(apply_homography(Hs, q));
        // Ground points within ~60 px of the horizon are so far that both mappings agree.
        if (hor.dot(cv::Vec3d(q.x, q.y, 1)) > 2.0) add(apply_homography(Hg, q));
      }
  }
  return {x0 - 4, y0 - 4, x1 - x0 + 8, y1 - y0 + 8};
}

/// A photo flight: one canvas for every frame (the photo is at infinity, so the rotation
/// homography alone maps it), referenced to the middle frame's view.
void plan_photo_segment(const GenerateConfig& c, const PinholeCamera& cam, FlightPlan& f) {
  Segment s;
  s.begin = 0, s.end = c.frames_per_flight;
  s.pose = f.poses[(s.end - 1) / 2];
  const cv::Matx33d K = cam.K();
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  for (int k = s.begin; k < s.end; ++k) {
    const cv::Matx33d H = rotation_homography(K, f.poses[k], K, s.pose);
    for (double u : {0.0, double(cam.width() - 1)})
      for (double v : {0.0, double(cam.height() - 1)}) {
        const cv::Point2d q = apply_homography(H, {u, v});
        x0 = std::min(x0, q.x), y0 = std::min(y0, q.y);
        x1 = std::max(x1, q.x), y1 = std::max(y1, q.y);
      }
  }
  x0 = std::floor(x0 - 4), y0 = std::floor(y0 - 4);
  s.K = cv::Matx33d(cam.fx(), 0, cam.cx() - x0, 0, cam.fx(), cam.cy() - y0, 0, 0, 1);
  s.size = cv::Size(int(std::ceil(x1 + 4 - x0)), int(std::ceil(y1 + 4 - y0)));
  f.segments = {s};
}

void plan_segments(const GenerateConfig& c, const PinholeCamera& cam, FlightPlan& f) {
  if (f.at_infinity()) return plan_photo_segment(c, cam, f);
  // A segment spans 30 % of the nearest visible ground distance of travel; its reference is
  // the middle frame's view, so no frame magnifies (or shrinks) the ground by more than ~15 %,
  // which keeps the ground sharp and unaliased.
  const double alt = -f.C0[2];
  double down = 0;
  for (const Pose& p : f.poses)
    for (double u : {0.0, double(cam.width() - 1)}) {
      const cv::Vec3d d = p.R_wc * cam.ray({u, double(cam.height() - 1)});
      down = std::max(down, d[2]);
    }
  const double nearest = down > 1e-3 ? alt / down : 1e9;
  const double step = cv::norm(f.v_own) / c.fps;
  const int by_travel = step > 0 ? int(0.3 * nearest / step) : c.frames_per_flight;
  const int len = std::clamp(by_travel, 1, c.scene.max_segment_frames);
  const double max_area = 4.0 * cam.width() * cam.height();
  std::vector<std::pair<int, int>> todo;
  for (int b = 0; b < c.frames_per_flight; b += len)
    todo.emplace_back(b, std::min(c.frames_per_flight, b + len));
  while (!todo.empty()) {
    const auto [b, e] = todo.front();
    todo.erase(todo.begin());
    Segment s;
    s.begin = b, s.end = e;
    s.pose = f.poses[(b + e - 1) / 2];
    const cv::Rect2d r = segment_extent(f, cam, b, e, s.pose);
    if (r.area() > max_area && e - b > 1) {  // too much rotation for one canvas: split
      const int m = (b + e) / 2;
      todo.insert(todo.begin(), {{b, m}, {m, e}});
      continue;
    }
    const double x0 = std::floor(r.x), y0 = std::floor(r.y);
    s.K = cv::Matx33d(cam.fx(), 0, cam.cx() - x0, 0, cam.fx(), cam.cy() - y0, 0, 0, 1);
    s.size = cv::Size(int(std::ceil(r.x + r.width - x0)), int(std::ceil(r.y + r.height - y0)));
    f.segments.push_back(s);
  }
}

/// A photo flight's canvas (CV_16U) for its one segment, and its sensor: the read noise topped
/// up to the flight's target over the noise the photo already shows in a frame (measured on the
/// view of frame 0, after the fit and the warp have resampled it).
cv::Mat photo_reference(FlightPlan& f, const Segment& seg, const PinholeCamera& cam) {
  cv::Mat reference;
  photo_canvas(f.photo, seg.size).convertTo(reference, CV_16U, kLevelScale);
  const cv::Matx33d H = rotation_homography(seg.K, seg.pose, cam.K(), f.poses[0]);
  cv::Mat frame16, levels;
  compose_background(reference, H, H, cv::Vec3d(0, 0, 0), cv::Size(cam.width(), cam.height()),
                     frame16);
  frame16.convertTo(levels, CV_64F, 1.0 / kLevelScale);
  f.sensor.read_sigma = topped_up_sigma(f.sensor.read_sigma, estimate_noise_sigma(levels));
  return reference;
}

// ---- Frames ----------------------------------------------------------------------------------

struct FrameResult {
  Frame gt;
  FrameTruth truth;
};

struct Buffers {
  cv::Mat clean, out8;
  std::vector<uchar> png;
};

cv::Matx33d body_rotation(const ObjectPlan& o) {
  const cv::Vec3d& v = o.v_world;
  const double h = std::hypot(v[0], v[1]);
  const double yaw = h > 3 ? std::atan2(v[1], v[0]) : o.heading;
  const double pitch = h > 3 ? std::atan2(-v[2], h) : 0.0;
  return rotation_zyx(yaw, pitch, o.bank);
}

Model object_model(const ObjectPlan& o, double t) {
  switch (o.cls) {
    case ObjectClass::kAirplane:
      return airplane_model(o.size_m);
    case ObjectClass::kHelicopter:
      return helicopter_model(o.size_m);
    case ObjectClass::kDrone:
      return drone_model(o.size_m);
    default:
      return bird_model(o.size_m, 0.6 * std::sin(2 * kPi * o.flap_hz * t + o.flap_phase));
  }
}

Horizon horizon_label(const cv::Vec3d& l, const Box& b) {
  int above = 0, below = 0;
  for (double x : {b.x, b.right()})
    for (double y : {b.y, b.bottom()}) (l.dot(cv::Vec3d(x, y, 1)) > 0 ? below : above)++;
  return below == 0 ? Horizon::kAbove : above == 0 ? Horizon::kBelow : Horizon::kUnclear;
}

/// A level `contrast` away from `background`: towards white when > 0, towards black when < 0.
double signed_level(double background, double contrast) {
  return contrast < 0 ? background * (1 + contrast) : background + contrast * (255 - background);
}

/// Draws frame k's false-positive sources into `clean` (CV_16U) and records each one in view in
/// `tr.distractors`, the sensor's hot and dead pixels included.
void draw_distractors(const GenerateConfig& c, const FlightPlan& f, const PinholeCamera& cam, int k,
                      cv::Mat& clean, FrameTruth& tr) {
  const Pose& pose = f.poses[k];
  const double t = k / c.fps;
  const cv::Rect2d image(0, 0, cam.width(), cam.height());
  auto record = [&](const std::string& cls, const cv::Rect2d& box) {
    const cv::Rect2d b = box & image;
    if (b.area() > 0) tr.distractors.push_back({cls, {b.x, b.y, b.width, b.height}});
  };
  for (const WorldDistractor& w : f.world_distractors) {
    const cv::Vec3d P = w.p0 + w.v * t;
    const Silhouette sil = project_model(w.model, w.R, P, cam, pose);
    if (!sil.in_front || (sil.box & image).area() <= 0) continue;
    const double range = cv::norm(P - pose.C);
    const double level =
        signed_level(local_background(clean, sil.box), w.contrast * f.scene.transmission(range));
    const double psf =
        std::max(c.noise.psf_sigma_px, w.softness * std::max(sil.box.width, sil.box.height));
    draw_silhouette(clean, sil, {0, 0}, level, psf);
    record(w.cls, sil.box);
  }
  for (const ImageDistractor& d : f.image_distractors) {
    const double r = d.radius_px, s2 = 2 * (0.5 * r) * (0.5 * r);
    const cv::Rect2d box(d.centre.x - r, d.centre.y - r, 2 * r, 2 * r);
    const cv::Rect area = cv::Rect(int(std::floor(box.x)), int(std::floor(box.y)),
                                   int(std::ceil(box.width)) + 1, int(std::ceil(box.height)) + 1) &
                          cv::Rect(0, 0, clean.cols, clean.rows);
    for (int y = area.y; y < area.y + area.height; ++y) {
      auto* row = clean.ptr<std::uint16_t>(y);
      for (int x = area.x; x < area.x + area.width; ++x) {
        const double dx = x + 0.5 - d.centre.x, dy = y + 0.5 - d.centre.y;
        const double g = d.amplitude * std::exp(-(dx * dx + dy * dy) / s2);
        const double v = g < 0 ? row[x] * (1 + g) : row[x] + g * (255 * kLevelScale - row[x]);
        row[x] = std::uint16_t(std::clamp(v, 0.0, 255 * kLevelScale));
      }
    }
    record(d.cls, box);
  }
  for (const SensorModel::HotPixel& h : f.sensor.hot_pixels)
    record("hot_pixel", {double(h.x), double(h.y), 1, 1});
  for (const cv::Point& p : f.sensor.dead_pixels)
    record("dead_pixel", {double(p.x), double(p.y), 1, 1});
}

FrameResult render_frame(const GenerateConfig& c, const FlightPlan& f, const Segment& seg,
                         const cv::Mat& reference, const PinholeCamera& cam, int k,
                         const std::filesystem::path& image_dir, Buffers& buf) {
  const cv::Matx33d K = cam.K();
  const Pose& pose = f.poses[k];
  const double t = k / c.fps;
  const cv::Vec3d hor = horizon_line(K, pose);
  const cv::Size size(cam.width(), cam.height());
  const cv::Matx33d H_sky = rotation_homography(seg.K, seg.pose, K, pose);
  if (f.on_footage())  // the footage's own frame
    footage_frame(*f.footage, k, size).convertTo(buf.clean, CV_16U, kLevelScale);
  else if (f.on_photo())  // all of it at infinity: one mapping, no horizon split
    compose_background(reference, H_sky, H_sky, cv::Vec3d(0, 0, 0), size, buf.clean);
  else
    compose_background(reference, H_sky, ground_homography(seg.K, seg.pose, K, pose), hor, size,
                       buf.clean);

  FrameResult r;
  r.gt.index = k;
  r.gt.time_ns = f.t0_ns + std::llround(k * 1e9 / c.fps);
  r.gt.img_name = aot_img_name(r.gt.time_ns, f.id);
  FrameTruth& tr = r.truth;
  tr.frame = k;
  tr.time_ns = r.gt.time_ns;
  if (k > 0) {
    tr.homography_sky = rotation_homography(K, f.poses[k - 1], K, pose);
    tr.homography = f.on_footage() ? f.footage->motions[std::size_t(k)]
                    : f.on_photo() ? tr.homography_sky
                                   : ground_homography(K, f.poses[k - 1], K, pose);
  }
  tr.horizon = hor;
  tr.ownship_position_m = pose.C;
  tr.ownship_velocity_mps = f.v_own;
  const Attitude a = f.smooth(t), j = f.jitter[k];
  tr.yaw_deg = (a.yaw + j.yaw) / kDeg, tr.pitch_deg = (a.pitch + j.pitch) / kDeg;
  tr.roll_deg = (a.roll + j.roll) / kDeg;

  const cv::Rect2d image(0, 0, cam.width(), cam.height());
  // The footage's own labels, through the fit; a new object touching one is not drawn there.
  std::vector<cv::Rect2d> source_boxes;
  if (f.on_footage()) {
    const FootageClip& clip = *f.footage;
    for (const Object& so : clip.flight->frames[std::size_t(clip.start + k)].objects) {
      Object o = so;
      o.box = fit_box(so.box, clip.fit, size);
      if (o.box.w <= 0 || o.box.h <= 0) continue;
      r.gt.objects.push_back(o);
      source_boxes.emplace_back(o.box.x - 2, o.box.y - 2, o.box.w + 4, o.box.h + 4);
    }
  }
  const double half_exposure = 0.5e-3 * c.noise.exposure_ms;
  for (const ObjectPlan& o : f.objects) {
    const cv::Vec3d P = f.object_position(o, t);
    const cv::Matx33d R = body_rotation(o);
    const Silhouette sil = project_model(object_model(o, t), R, P, cam, pose);
    if (!sil.in_front || (sil.box & image).area() <= 0) continue;
    if (std::any_of(source_boxes.begin(), source_boxes.end(),
                    [&](const cv::Rect2d& b) { return (b & sil.box).area() > 0; }))
      continue;
    const cv::Vec3d p_rel = P - pose.C;
    const double range = cv::norm(p_rel);
    // Motion blur: where the object's centre moves in the image during the exposure.
    cv::Point2d blur(0, 0);
    if (half_exposure > 0) {
      const cv::Vec3d qa =
          f.pose_at(t + half_exposure, k).to_camera(f.object_position(o, t + half_exposure));
      const cv::Vec3d qb =
          f.pose_at(t - half_exposure, k).to_camera(f.object_position(o, t - half_exposure));
      if (qa[2] > 1 && qb[2] > 1) blur = cam.project(qa) - cam.project(qb);
    }
    // Apparent level: intrinsic contrast against the airlight, attenuated by the haze; on a
    // photo, against the background around the object (darker on bright, brighter on dark).
    const double airlight = f.scene.horizon_level;
    const double level = f.at_infinity()
                             ? composite_level(local_background(buf.clean, sil.box),
                                               std::abs(o.contrast), f.scene.transmission(range))
                             : airlight * (1.0 + o.contrast * f.scene.transmission(range));
    draw_silhouette(buf.clean, sil, blur, level, c.noise.psf_sigma_px);

    ObjectTruth ot;
    ot.id = o.id;
    ot.cls = o.cls;
    ot.planned = o.planned;
    ot.position_m = pose.to_camera(P);
    ot.velocity_mps = pose.R_wc.t() * o.v_rel;
    ot.range_m = range;
    ot.angular_rate_deg_s = cv::norm(p_rel.cross(o.v_rel)) / (range * range) / kDeg;
    const double vv = o.v_rel.dot(o.v_rel);
    ot.tcpa_s = vv > 0 ? -p_rel.dot(o.v_rel) / vv : 0.0;
    ot.cpa_distance_m = cv::norm(p_rel + o.v_rel * ot.tcpa_s);
    {
      const int k2 = k > 0 ? k - 1 : std::min(k + 1, c.frames_per_flight - 1);
      const cv::Vec3d q1 = pose.to_camera(P);
      const cv::Vec3d q2 = f.poses[k2].to_camera(f.object_position(o, k2 / c.fps));
      if (k2 != k && q2[2] > 1)
        ot.image_rate_deg_s =
            cv::norm(cam.project(q1) - cam.project(q2)) * c.fps * cam.deg_per_px();
    }
    ot.box = {sil.box.x, sil.box.y, sil.box.width, sil.box.height};
    const cv::Rect2d clipped = sil.box & image;
    const Box cb{clipped.x, clipped.y, clipped.width, clipped.height};
    // A photo's own horizon is not known: its objects are neither above nor below.
    ot.horizon = f.at_infinity() ? Horizon::kUnclear : horizon_label(hor, cb);
    const cv::Point2d centre(sil.box.x + sil.box.width / 2, sil.box.y + sil.box.height / 2);
    ot.labelled = std::max(clipped.width, 1.0) * std::max(clipped.height, 1.0) >=
                      c.intruders.min_box_area_px &&
                  image.contains(centre);
    if (ot.labelled) {
      Object gt;
      gt.id = o.id;
      gt.cls = o.cls;
      gt.box = cb;
      if (o.planned) gt.range_m = float(range);
      gt.horizon = ot.horizon;
      r.gt.objects.push_back(gt);
    }
    tr.objects.push_back(ot);
  }

  draw_distractors(c, f, cam, k, buf.clean, tr);
  apply_sensor(buf.clean, f.sensor, mix(f.seed, 0x2000000ull + std::uint64_t(k)), buf.out8);
  if (!cv::imencode(".png", buf.out8, buf.png,
                    {cv::IMWRITE_PNG_COMPRESSION, c.output.png_compression}))
    runtime_error("generate: PNG encoding failed for " + r.gt.img_name);
  write_file_atomic(image_dir / r.gt.img_name,
                    std::string_view(reinterpret_cast<const char*>(buf.png.data()), buf.png.size()),
                    /*durable=*/false);
  return r;
}

/// OpenCV's own threads off while our workers run (one frame a thread scales better), restored
/// after. Results do not depend on it either way: every pixel is computed independently.
struct SerialOpenCv {
  int previous = cv::getNumThreads();
  SerialOpenCv() { cv::setNumThreads(1); }
  ~SerialOpenCv() { cv::setNumThreads(previous); }
};

/// Flushes the images (written without fsync) before the index that points at them is written.
void sync_folder(const std::filesystem::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return;
  ::syncfs(fd);
  ::close(fd);
}

void check_pair(double lo, double hi, const char* a, const char* b) {
  if (lo > hi)
    config_error(std::string(a) + " (" + std::to_string(lo) + ") must not exceed " + b + " (" +
                 std::to_string(hi) + ")");
}

}  // namespace

void validate(const GenerateConfig& c) {
  if (c.version != GenerateConfig::kVersion)
    config_error("version: expected " + std::to_string(GenerateConfig::kVersion) + ", got " +
                 std::to_string(c.version));
  if (!(c.camera.hfov_deg > 0 && c.camera.hfov_deg < 150))
    config_error("camera.hfov_deg: expected a value in (0, 150), got " +
                 std::to_string(c.camera.hfov_deg));
  if (c.flights < 1) config_error("flights: expected >= 1, got " + std::to_string(c.flights));
  if (c.frames_per_flight < 1)
    config_error("frames_per_flight: expected >= 1, got " + std::to_string(c.frames_per_flight));
  const auto& o = c.ownship;
  check_pair(o.speed_min_mps, o.speed_max_mps, "ownship.speed_min_mps", "ownship.speed_max_mps");
  check_pair(o.altitude_min_m, o.altitude_max_m, "ownship.altitude_min_m",
             "ownship.altitude_max_m");
  check_pair(o.pitch_min_deg, o.pitch_max_deg, "ownship.pitch_min_deg", "ownship.pitch_max_deg");
  check_pair(o.period_min_s, o.period_max_s, "ownship.period_min_s", "ownship.period_max_s");
  const auto& i = c.intruders;
  check_pair(i.min_per_flight, i.max_per_flight, "intruders.min_per_flight",
             "intruders.max_per_flight");
  check_pair(i.min_range_m, i.max_range_m, "intruders.min_range_m", "intruders.max_range_m");
  check_pair(i.min_closing_mps, i.max_closing_mps, "intruders.min_closing_mps",
             "intruders.max_closing_mps");
  check_pair(i.drone_min_range_m, i.drone_max_range_m, "intruders.drone_min_range_m",
             "intruders.drone_max_range_m");
  check_pair(i.min_contrast, i.max_contrast, "intruders.min_contrast", "intruders.max_contrast");
  if (i.max_per_flight > 0 && i.airplane_weight + i.helicopter_weight + i.drone_weight <= 0)
    config_error("intruders: airplane_weight + helicopter_weight + drone_weight must be > 0");
  const auto& d = c.distractors;
  check_pair(d.bird_min_range_m, d.bird_max_range_m, "distractors.bird_min_range_m",
             "distractors.bird_max_range_m");
  check_pair(d.bird_min_span_m, d.bird_max_span_m, "distractors.bird_min_span_m",
             "distractors.bird_max_span_m");
  check_pair(d.min_contrast, d.max_contrast, "distractors.min_contrast",
             "distractors.max_contrast");
  check_pair(c.noise.read_sigma_min, c.noise.read_sigma_max, "noise.read_sigma_min",
             "noise.read_sigma_max");
  if (c.scene.good_weight + c.scene.medium_weight + c.scene.poor_weight <= 0)
    config_error("scene: good_weight + medium_weight + poor_weight must be > 0");
  if (c.seed < 0)
    config_error("seed: -1 (take --seed) must be resolved before generating; got " +
                 std::to_string(c.seed));
}

GenerateSummary generate_dataset(const GenerateConfig& c, const std::filesystem::path& out,
                                 bool overwrite) {
  validate(c);
  const auto start = std::chrono::steady_clock::now();
  const PinholeCamera cam(c.camera);
  const std::uint64_t seed = std::uint64_t(c.seed);
  std::vector<std::filesystem::path> photos;
  if (!c.background.photos.empty()) photos = list_photos(c.background.photos, "background.photos");
  // The footage: every clip a flight takes is read (and its motion estimated) now, before
  // anything is written; a frame that does not decode is an input Error naming it.
  Dataset footage;
  std::vector<const Flight*> sources;
  if (!c.background.footage.empty()) {
    // Writing into the footage's own folder would overwrite what it reads.
    const auto root = std::filesystem::weakly_canonical(c.background.footage);
    const auto target = std::filesystem::weakly_canonical(out);
    const auto rel = root.lexically_relative(target);
    if (!rel.empty() && *rel.begin() != "..")
      config_error("background.footage: " + c.background.footage + " is inside --out " +
                   out.string() + ": generate into another folder");
    ReaderConfig reader;
    reader.progress = false;
    footage = read_aot(c.background.footage, reader);
    sources = footage_flights(footage, c.frames_per_flight, "background.footage");
  }
  std::vector<FlightPlan> plans;
  for (int i = 0; i < c.flights; ++i) {
    std::optional<FootageClip> clip;
    if (!sources.empty()) {
      // A stream of its own, so that the other flights are the same with or without footage.
      Rng rng(mix(seed, 0x5000000ull + std::uint64_t(i)));
      if (rng.chance(c.background.footage_fraction)) {
        const Flight& src = *sources[std::size_t(rng.integer(0, int(sources.size()) - 1))];
        const int start = rng.integer(0, int(src.frames.size()) - c.frames_per_flight);
        clip = read_footage_clip(src, start, c.frames_per_flight, {cam.width(), cam.height()},
                                 cam.K(), c.background.footage_lk);
        if (clip->lk_failures)
          spdlog::warn(
              "generate: footage {}: no motion estimate for {} of {} frame pairs "
              "(taken as still)",
              clip->name(), clip->lk_failures, c.frames_per_flight - 1);
      }
    }
    plans.push_back(plan_flight(c, seed, i, cam, clip ? &*clip : nullptr));
    FlightPlan& f = plans.back();
    if (!photos.empty() && !f.on_footage()) {
      // A stream of its own, so that the procedural flights are the same with or without photos.
      Rng rng(mix(seed, 0x3000000ull + std::uint64_t(i)));
      if (rng.chance(c.background.photo_fraction)) {
        f.photo = photos[std::size_t(rng.integer(0, int(photos.size()) - 1))];
        f.background =
            "photo:" + std::filesystem::relative(f.photo, c.background.photos).generic_string();
      }
    }
    plan_segments(c, cam, f);
  }
  // Every photo a flight takes decodes (an input Error naming it), before anything is written.
  std::set<std::filesystem::path> used;
  for (const FlightPlan& f : plans)
    if (f.on_photo() && used.insert(f.photo).second) photo_canvas(f.photo, {2, 2});
  prepare_output_dir(out, overwrite, "generate");
  write_resolved_config(out, config::to_json(c));

  const int threads = c.output.threads > 0 ? c.output.threads : hardware_threads();
  SerialOpenCv serial;
  GenerateSummary sum;
  std::vector<Flight> flights;
  Progress progress("generate", std::int64_t(c.flights) * c.frames_per_flight, "frames");
  for (FlightPlan& f : plans) {
    Flight flight;
    flight.id = f.id;
    flight.image_dir = out / "Images" / f.id;
    flight.fps = c.fps;
    flight.width = cam.width();
    flight.height = cam.height();
    std::error_code ec;
    std::filesystem::create_directories(flight.image_dir, ec);
    if (ec) runtime_error(flight.image_dir.string() + ": cannot create folder: " + ec.message());
    std::vector<FrameResult> results(c.frames_per_flight);
    for (const Segment& seg : f.segments) {
      const cv::Mat reference = f.on_footage() ? cv::Mat()
                                : f.on_photo()
                                    ? photo_reference(f, seg, cam)
                                    : render_reference(f.scene, seg.K, seg.pose, seg.size, threads);
      std::atomic<int> next{seg.begin};
      std::exception_ptr error;
      std::mutex error_mutex;
      auto work = [&] {
        Buffers buf;
        for (int k = next++; k < seg.end; k = next++) {
          try {
            results[k] = render_frame(c, f, seg, reference, cam, k, flight.image_dir, buf);
            progress.advance();
          } catch (...) {
            std::lock_guard<std::mutex> lock(error_mutex);
            if (!error) error = std::current_exception();
            next = seg.end;
          }
        }
      };
      const int n = std::min(threads, seg.end - seg.begin);
      std::vector<std::thread> pool;
      for (int t = 1; t < n; ++t) pool.emplace_back(work);
      work();
      for (auto& th : pool) th.join();
      if (error) std::rethrow_exception(error);
    }
    FlightTruth truth;
    truth.flight_id = f.id;
    truth.width = cam.width(), truth.height = cam.height();
    truth.fx = truth.fy = cam.fx();
    truth.cx = cam.cx(), truth.cy = cam.cy();
    truth.hfov_deg = cam.hfov_deg(), truth.deg_per_px = cam.deg_per_px();
    truth.fps = c.fps;
    truth.visibility = visibility_name(f.scene.visibility);
    truth.visibility_m = f.scene.visibility_m;
    truth.background = f.background;
    for (FrameResult& r : results) {
      std::sort(r.gt.objects.begin(), r.gt.objects.end(),
                [](const Object& a, const Object& b) { return a.id < b.id; });
      sum.objects += std::int64_t(r.gt.objects.size());
      for (const Object& o : r.gt.objects) sum.aircraft += o.cls != ObjectClass::kBird;
      sum.empty_frames += r.gt.objects.empty();
      flight.frames.push_back(std::move(r.gt));
      truth.frames.push_back(std::move(r.truth));
    }
    failpoint("generate.frames");
    if (c.output.sidecar) {
      std::filesystem::create_directories(out / "Sidecar", ec);
      write_sidecar(sidecar_path(out, f.id), truth);
    }
    sum.frames += c.frames_per_flight;
    ++sum.flights;
    flights.push_back(std::move(flight));
  }
  progress.finish();
  sync_folder(out);
  Json meta;
  meta["generator"] = "airtrack generate";
  meta["config_version"] = GenerateConfig::kVersion;
  meta["seed"] = c.seed;
  meta["flights"] = c.flights;
  write_groundtruth(out, flights, meta);  // last: the file that says the dataset is complete
  finish_output_dir(out);
  sum.groundtruth = out / "ImageSets" / "groundtruth.json";
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return sum;
}

}  // namespace airtrack::data::synth
