#include "data/render_scene.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <thread>

#include <opencv2/imgproc.hpp>

namespace airtrack::data {
namespace {

// ---- Procedural noise (hash-based, so every texel is a pure function of its position) ----

inline std::uint32_t hash2(std::int64_t x, std::int64_t y, std::uint32_t seed) {
  std::uint32_t h = seed * 0x9e3779b9u + 0x7f4a7c15u;
  h ^= std::uint32_t(x) * 0x85ebca6bu;
  h = (h << 13) | (h >> 19);
  h *= 0xc2b2ae35u;
  h ^= std::uint32_t(y) * 0x27d4eb2fu;
  h = (h << 15) | (h >> 17);
  h *= 0x165667b1u;
  h ^= h >> 16;
  h *= 0x85ebca6bu;
  h ^= h >> 13;
  return h;
}
inline float unit(std::uint32_t h) { return float(h >> 8) * (1.0f / 16777216.0f); }

inline float smooth(float t) { return t * t * (3.0f - 2.0f * t); }
inline double clamp01(double x) { return x < 0 ? 0 : (x > 1 ? 1 : x); }
inline double smoothstep(double a, double b, double x) {
  const double t = clamp01((x - a) / (b - a));
  return t * t * (3 - 2 * t);
}

/// Value noise in [-1, 1], lattice spacing 1.
inline float value_noise(double x, double y, std::uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const auto ix = std::int64_t(fx), iy = std::int64_t(fy);
  const float tx = smooth(float(x - fx)), ty = smooth(float(y - fy));
  const float a = unit(hash2(ix, iy, seed)), b = unit(hash2(ix + 1, iy, seed));
  const float c = unit(hash2(ix, iy + 1, seed)), d = unit(hash2(ix + 1, iy + 1, seed));
  const float top = a + (b - a) * tx, bottom = c + (d - c) * tx;
  return 2.0f * (top + (bottom - top) * ty) - 1.0f;
}

/// Band-limited fBm: octaves whose lattice spacing is under about two footprints fade to their
/// mean (0) instead of aliasing, so far terrain and clouds near the horizon smooth out as they
/// should, and frames do not shimmer. `footprint` is one pixel's size in noise units.
inline double fbm(double x, double y, int octaves, double footprint, std::uint32_t seed,
                  double gain = 0.5) {
  double sum = 0, amp = 0.5, freq = 1, norm = 0;
  for (int o = 0; o < octaves; ++o) {
    const double w = clamp01(2.0 - 4.0 * footprint * freq);
    if (w <= 0) break;
    sum += w * amp * value_noise(x * freq + 17.1 * o, y * freq - 9.3 * o, seed + 101u * o);
    norm += amp;
    amp *= gain;
    freq *= 2.0;
  }
  return norm > 0 ? sum / (norm > 0.5 ? norm : 0.5) : 0.0;
}

/// Coverage of a band |d| < half_width seen with a pixel footprint fp (box-filtered edge).
inline double band(double d, double half_width, double fp) {
  const double f = std::max(fp, 1e-6);
  return clamp01((half_width - std::abs(d)) / f + 0.5) * std::min(1.0, 2 * half_width / f);
}

double sky_level(const SceneParams& s, const cv::Vec3d& d) {
  const double up = -d[2];
  // Brighter towards the horizon (more air along the ray), darker to the zenith; a function of
  // sin(elevation), which is all the gradient needs (no asin per pixel).
  const double e = std::max(up, 0.0);
  double level = s.zenith_level + (s.horizon_level - s.zenith_level) * std::exp(-e / 0.3);
  // Clouds: fBm on a layer `cloud_altitude_m` above the ownship, drawn at infinity (no parallax).
  if (s.cloud_cover > 0 && up > 0.004) {
    const double dist = s.cloud_altitude_m / up;
    const double X = d[0] * dist / s.cloud_scale_m, Y = d[1] * dist / s.cloud_scale_m;
    const double fp = dist * s.ifov_rad / std::sqrt(up) / s.cloud_scale_m;
    const double n = fbm(X, Y, 6, fp, s.seed ^ 0xc10dU, 0.55);
    const double threshold = 0.45 - 0.9 * s.cloud_cover;
    const double cover = smoothstep(threshold - s.cloud_softness, threshold + s.cloud_softness, n);
    if (cover > 0) {
      const double shade =
          clamp01(0.5 + 0.8 * fbm(X * 3.1, Y * 3.1, 3, fp * 3.1, s.seed ^ 0x5adeU));
      const double lc = s.cloud_level + (s.cloud_shade - s.cloud_level) * shade;
      // Clouds fade into the haze near the horizon (air above the ownship is clearer: 3 V).
      const double t = std::exp(-3.912 * dist / (3.0 * s.visibility_m));
      level += (lc - level) * cover * t;
    }
  }
  return level;
}

double glare(const SceneParams& s, const cv::Vec3d& d) {
  if (s.sun_strength <= 0) return 0.0;
  // Angle to the sun from the chord length (exact enough for a glare profile, no acos).
  const double g = std::sqrt(std::max(0.0, 2.0 * (1.0 - d.dot(s.sun_dir))));
  return s.sun_strength * (std::exp(-g / 0.03) + 0.35 * std::exp(-g / 0.25));
}

double ground_level(const SceneParams& s, double X, double Y, double fp) {
  const double ca = std::cos(s.field_angle), sa = std::sin(s.field_angle);
  const double u = ca * X + sa * Y, v = -sa * X + ca * Y;
  const double size = s.field_size_m;
  const double fu = std::floor(u / size), fv = std::floor(v / size);
  const std::uint32_t cell = hash2(std::int64_t(fu), std::int64_t(fv), s.seed ^ 0xf1e1dU);
  // Fields: one tone per cell, with crop rows in some; the tone contrast fades out once a field
  // is under a few pixels (it would alias).
  const double cell_fade = clamp01(1.5 - fp / size * 4.0);
  double level = s.ground_level + s.field_contrast * (2 * unit(cell) - 1) * cell_fade;
  const std::uint32_t rows = hash2(std::int64_t(fu), std::int64_t(fv), s.seed ^ 0x4077U);
  if ((rows & 3u) == 0) {
    const double period = 4.0 + 6.0 * unit(rows);
    const double ang = 6.2831853 * unit(rows * 2654435761u);
    const double p = (std::cos(ang) * u + std::sin(ang) * v) / period;
    level += 6.0 * std::sin(6.2831853 * p) * clamp01(2.0 - 4.0 * fp / period);
  }
  // Forest: large-scale patches, darker and rough.
  const double forest = smoothstep(0.55 - s.forest_cover, 0.75 - s.forest_cover,
                                   0.5 + 0.5 * fbm(X / 900.0, Y / 900.0, 3, fp / 900.0, s.seed));
  if (forest > 0) {
    const double canopy = fbm(X / 12.0, Y / 12.0, 3, fp / 12.0, s.seed ^ 0x7eeU);
    level += forest * (0.55 * s.ground_level + 18.0 * canopy - level);
  }
  // Gentle terrain-scale variation.
  level += 10.0 * fbm(X / 2500.0, Y / 2500.0, 4, fp / 2500.0, s.seed ^ 0x2aU);
  // Roads along some field boundaries (whole grid lines, like section roads).
  const double iu = std::round(u / size), iv = std::round(v / size);
  const double du = u - iu * size, dv = v - iv * size;
  if (unit(hash2(std::int64_t(iu), 7, s.seed ^ 0x70adU)) < s.road_probability)
    level += (s.road_level - level) * band(du, s.road_width_m / 2, fp);
  if (unit(hash2(std::int64_t(iv), 11, s.seed ^ 0x70adU)) < s.road_probability)
    level += (s.road_level - level) * band(dv, s.road_width_m / 2, fp);
  // Clutter: buildings, trees, vehicles: small blobs that look like aircraft below the horizon.
  constexpr double kCell = 40.0;
  const double cx = std::floor(X / kCell), cy = std::floor(Y / kCell);
  const std::uint32_t h = hash2(std::int64_t(cx), std::int64_t(cy), s.seed ^ 0xb10bU);
  if (unit(h) < s.clutter_density) {
    const std::uint32_t h2 = h * 747796405u + 2891336453u;
    const double bx = (cx + 0.2 + 0.6 * unit(h2)) * kCell;
    const double by = (cy + 0.2 + 0.6 * unit(h2 * 2654435761u)) * kCell;
    const double r = 2.0 + 5.0 * unit(h2 ^ 0x55555555u);
    const double dist = std::hypot(X - bx, Y - by);
    // Roofs brighter, trees and shadows darker than the fields.
    const double tone = (h2 & 1u) ? 150.0 + 60.0 * unit(h2 >> 3) : 30.0 + 40.0 * unit(h2 >> 5);
    level += (tone - level) * band(dist, r, fp);
  }
  return level;
}

template <class F>
void parallel_rows(int rows, int threads, F&& f) {
  threads = std::max(1, std::min(threads, rows / 16 + 1));
  if (threads == 1) {
    f(0, rows);
    return;
  }
  std::vector<std::thread> pool;
  const int chunk = (rows + threads - 1) / threads;
  for (int t = 0; t < threads; ++t) {
    const int a = t * chunk, b = std::min(rows, a + chunk);
    if (a < b) pool.emplace_back([&f, a, b] { f(a, b); });
  }
  for (auto& th : pool) th.join();
}

// Fixed table of normal deviates, indexed by 16 random bits: much cheaper than a generator's
// normal() per pixel, and the same on every platform.
const float* normal_table() {
  static const std::vector<float> table = [] {
    std::vector<float> t(65536);
    std::uint64_t s = 0x9e3779b97f4a7c15ull;
    auto next = [&s] {
      s ^= s >> 12;
      s ^= s << 25;
      s ^= s >> 27;
      return (s * 0x2545f4914f6cdd1dull >> 11) * (1.0 / 9007199254740992.0);
    };
    for (std::size_t i = 0; i < t.size(); i += 2) {
      const double u1 = std::max(next(), 1e-12), u2 = next();
      const double r = std::sqrt(-2 * std::log(u1));
      t[i] = float(r * std::cos(6.283185307179586 * u2));
      t[i + 1] = float(r * std::sin(6.283185307179586 * u2));
    }
    return t;
  }();
  return table.data();
}

}  // namespace

const char* visibility_name(Visibility v) {
  switch (v) {
    case Visibility::kGood:
      return "good";
    case Visibility::kMedium:
      return "medium";
    default:
      return "poor";
  }
}

double SceneParams::transmission(double distance_m) const {
  return std::exp(-3.912 * distance_m / visibility_m);
}

cv::Mat render_reference(const SceneParams& s, const cv::Matx33d& K, const Pose& pose,
                         cv::Size size, int threads) {
  cv::Mat out(size, CV_16U);
  const cv::Matx33d M = pose.R_wc * K.inv();  // pixel -> world ray
  const double altitude = -pose.C[2];
  parallel_rows(size.height, threads, [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      auto* row = out.ptr<std::uint16_t>(y);
      for (int x = 0; x < size.width; ++x) {
        cv::Vec3d d = M * cv::Vec3d(x, y, 1.0);
        const double norm = cv::norm(d);
        d /= norm;
        // Pixel footprint grows off-axis on the wide reference canvas (1 / norm^2 per axis).
        const double ifov = s.ifov_rad / norm;
        double level;
        if (d[2] > 1e-6 && altitude > 0) {
          const double dist = altitude / d[2];
          const double tr = s.transmission(dist);
          double g = s.horizon_level;
          if (tr > 1e-4) {
            const double X = pose.C[0] + d[0] * dist, Y = pose.C[1] + d[1] * dist;
            const double fp = dist * ifov / std::sqrt(d[2]);
            g = ground_level(s, X, Y, fp);
          }
          // Haze: the ground fades to the airlight, which is the horizon sky (seamless horizon).
          level = g * tr + s.horizon_level * (1 - tr);
        } else {
          level = sky_level(s, d);
        }
        level += glare(s, d);
        row[x] = std::uint16_t(std::clamp(level, 0.0, 255.0) * kLevelScale + 0.5);
      }
    }
  });
  return out;
}

void compose_background(const cv::Mat& reference, const cv::Matx33d& H_sky,
                        const cv::Matx33d& H_ground, const cv::Vec3d& horizon, cv::Size size,
                        cv::Mat& out, cv::Mat& scratch) {
  out.create(size, CV_16U);
  const int W = size.width, H = size.height;
  // Rows with any sky, rows with any ground: l(u, v) = a u + b v + c, linear along a row.
  auto row_min = [&](int v) {
    const double l0 = horizon[1] * v + horizon[2];
    return std::min(l0, l0 + horizon[0] * (W - 1));
  };
  auto row_max = [&](int v) {
    const double l0 = horizon[1] * v + horizon[2];
    return std::max(l0, l0 + horizon[0] * (W - 1));
  };
  int sky0 = H, sky1 = 0, gnd0 = H, gnd1 = 0;
  for (int v = 0; v < H; ++v) {
    if (row_min(v) <= 0) sky0 = std::min(sky0, v), sky1 = v + 1;
    if (row_max(v) > 0) gnd0 = std::min(gnd0, v), gnd1 = v + 1;
  }
  auto warp_rows = [&](const cv::Matx33d& Hm, int y0, int y1, cv::Mat& dst) {
    if (y0 >= y1) return;
    const cv::Matx33d shift(1, 0, 0, 0, 1, -double(y0), 0, 0, 1);
    cv::Mat roi = dst.rowRange(y0, y1);
    cv::warpPerspective(reference, roi, cv::Mat(shift * Hm), roi.size(), cv::INTER_LINEAR,
                        cv::BORDER_REPLICATE);
  };
  warp_rows(H_sky, sky0, sky1, out);
  if (gnd0 >= gnd1) return;
  if (sky0 >= sky1) {
    warp_rows(H_ground, gnd0, gnd1, out);
    return;
  }
  scratch.create(size, CV_16U);
  warp_rows(H_ground, gnd0, gnd1, scratch);
  for (int v = gnd0; v < gnd1; ++v) {
    auto* o = out.ptr<std::uint16_t>(v);
    const auto* g = scratch.ptr<const std::uint16_t>(v);
    if (row_min(v) > 0) {
      std::memcpy(o, g, sizeof(std::uint16_t) * W);
      continue;
    }
    const double l0 = horizon[1] * v + horizon[2];
    for (int u = 0; u < W; ++u)
      if (l0 + horizon[0] * u > 0) o[u] = g[u];
  }
}

void apply_sensor(const cv::Mat& clean16, const SensorModel& sensor, std::uint64_t seed,
                  cv::Mat& out8) {
  CV_Assert(clean16.type() == CV_16U);
  out8.create(clean16.size(), CV_8U);
  const int W = clean16.cols, H = clean16.rows;
  float sigma[256];
  for (int i = 0; i < 256; ++i)
    sigma[i] = float(std::sqrt(sensor.read_sigma * sensor.read_sigma + sensor.shot_gain * i));
  // Vignetting as 1 - a(u) - b(v) with a + b = k r^2 / r_corner^2 (a radial quadratic fall-off).
  const double r2 = 0.25 * (double(W) * W + double(H) * H);
  std::vector<float> fu(W), fv(H);
  for (int u = 0; u < W; ++u)
    fu[u] = float(sensor.vignetting * std::pow(u - (W - 1) / 2.0, 2) / r2);
  for (int v = 0; v < H; ++v)
    fv[v] = float(sensor.vignetting * std::pow(v - (H - 1) / 2.0, 2) / r2);
  const float* table = normal_table();
  std::uint64_t s = seed * 0x9e3779b97f4a7c15ull + 0x632be59bd9b4e019ull;
  if (s == 0) s = 1;
  for (int v = 0; v < H; ++v) {
    const auto* in = clean16.ptr<const std::uint16_t>(v);
    auto* o = out8.ptr<std::uint8_t>(v);
    std::uint64_t bits = 0;
    for (int u = 0; u < W; ++u) {
      if ((u & 3) == 0) {
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        bits = s * 0x2545f4914f6cdd1dull;
      }
      const float level = in[u] * (1.0f / 256.0f) * (1.0f - fu[u] - fv[v]);
      const float n = table[bits & 0xffff];
      bits >>= 16;
      const float x = level + sigma[std::min(255, int(level))] * n + 0.5f;
      o[u] = std::uint8_t(x <= 0 ? 0 : (x >= 255 ? 255 : int(x)));
    }
  }
  for (const auto& hp : sensor.hot_pixels)
    if (hp.x >= 0 && hp.x < W && hp.y >= 0 && hp.y < H) {
      auto& p = out8.at<std::uint8_t>(hp.y, hp.x);
      p = std::max(p, hp.level);
    }
}

}  // namespace airtrack::data
