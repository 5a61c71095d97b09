#include "data/synth/render_scene.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <thread>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace airtrack::data::synth {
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

/// floor() straight to the integer that lattice and cell indices need; valid for |x| < 2^62.
inline std::int64_t floor_i64(double x) {
  const auto i = std::int64_t(x);
  return i - (double(i) > x);
}

/// sin(2 pi p): a degree-9 Taylor polynomial after folding to a quarter turn (error < 4e-6),
/// several times cheaper than std::sin on the large arguments that crop rows have.
inline double sin_turns(double p) {
  double f = p - double(floor_i64(p));  // [0, 1)
  if (f > 0.5) f -= 1.0;                // [-0.5, 0.5]
  if (f > 0.25)
    f = 0.5 - f;
  else if (f < -0.25)
    f = -0.5 - f;  // sin(pi - a) = sin(a): now |2 pi f| <= pi / 2
  const double x = 6.283185307179586 * f, x2 = x * x;
  return x * (1 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 * (1.0 / 362880)))));
}

/// The four lattice values around the last cell a value noise was sampled in: neighbouring
/// pixels mostly share cells, and then skip the four hashes.
struct LatticeCache {
  std::int64_t ix = std::numeric_limits<std::int64_t>::min(), iy = 0;
  float a = 0, b = 0, c = 0, d = 0;
};

/// Value noise in [-1, 1], lattice spacing 1.
inline float value_noise(double x, double y, std::uint32_t seed, LatticeCache& cache) {
  const std::int64_t ix = floor_i64(x), iy = floor_i64(y);
  if (ix != cache.ix || iy != cache.iy) {
    cache.ix = ix, cache.iy = iy;
    cache.a = unit(hash2(ix, iy, seed)), cache.b = unit(hash2(ix + 1, iy, seed));
    cache.c = unit(hash2(ix, iy + 1, seed)), cache.d = unit(hash2(ix + 1, iy + 1, seed));
  }
  const float tx = smooth(float(x - double(ix))), ty = smooth(float(y - double(iy)));
  const float top = cache.a + (cache.b - cache.a) * tx;
  const float bottom = cache.c + (cache.d - cache.c) * tx;
  return 2.0f * (top + (bottom - top) * ty) - 1.0f;
}

constexpr int kMaxOctaves = 6;

/// Band-limited fBm: octaves whose lattice spacing is under about two footprints fade to their
/// mean (0) instead of aliasing, so far terrain and clouds near the horizon smooth out as they
/// should, and frames do not shimmer. `footprint` is one pixel's size in noise units.
///
/// Split in two for the row interpolation below: `sample` gives the raw octave values at a
/// point, `combine` weights them for a footprint; `value` takes the octaves that vary slowly over
/// an interval from its end nodes and samples only the others.
class Fbm {
 public:
  Fbm(int octaves, double gain, std::uint32_t seed) : octaves_(octaves), gain_(gain), seed_(seed) {}

  /// Octaves in use at this footprint (the rest would alias).
  int active(double footprint) const {
    int n = 0;
    for (double freq = 1; n < octaves_ && 2.0 - 4.0 * footprint * freq > 0; ++n) freq *= 2.0;
    return n;
  }
  void sample(double x, double y, int n, float* vn) {
    double freq = 1;
    for (int o = 0; o < n; ++o, freq *= 2.0)
      vn[o] = value_noise(x * freq + 17.1 * o, y * freq - 9.3 * o, seed_ + 101u * o, cache_[o]);
  }
  double combine(const float* vn, int n, double footprint) const {
    double sum = 0, amp = 0.5, freq = 1, norm = 0;
    for (int o = 0; o < n; ++o, amp *= gain_, freq *= 2.0) {
      sum += clamp01(2.0 - 4.0 * footprint * freq) * amp * vn[o];
      norm += amp;
    }
    return n > 0 ? sum / (norm > 0.5 ? norm : 0.5) : 0.0;
  }
  /// An interval between two nodes (raw octaves va[0, na) and vb[0, nb)): the octaves that
  /// vary slowly over it (Fbm::slow_octaves) are summed at both ends once, to be interpolated;
  /// the others are sampled at each pixel.
  struct Span {
    double slow_a = 0, slow_b = 0;       ///< weighted sums of the slow octaves at either end
    double inv_a = 0, inv_b = 0;         ///< 1 / normalisation at either end
    int first_fast = 0, end = 0;         ///< octaves [first_fast, end) are sampled
    double amp_fast = 0, freq_fast = 0;  ///< amplitude and frequency of octave first_fast
  };
  Span span(const float* va, int na, double fpa, const float* vb, int nb, double fpb,
            unsigned slow) const {
    Span sp;
    sp.end = std::max(na, nb);
    int f = 0;
    while (f < std::min(na, nb) && (slow >> f & 1u)) ++f;
    sp.first_fast = f;
    double amp = 0.5, freq = 1, norm_a = 0, norm_b = 0;
    for (int o = 0; o < sp.end; ++o, amp *= gain_, freq *= 2.0) {
      if (o < f) {
        sp.slow_a += clamp01(2.0 - 4.0 * fpa * freq) * amp * va[o];
        sp.slow_b += clamp01(2.0 - 4.0 * fpb * freq) * amp * vb[o];
      }
      if (o < na) norm_a += amp;
      if (o < nb) norm_b += amp;
      if (o == f) sp.amp_fast = amp, sp.freq_fast = freq;
    }
    sp.inv_a = na > 0 ? 1.0 / (norm_a > 0.5 ? norm_a : 0.5) : 0.0;
    sp.inv_b = nb > 0 ? 1.0 / (norm_b > 0.5 ? norm_b : 0.5) : 0.0;
    return sp;
  }
  /// The fBm at (x, y), footprint fp, a fraction t along span sp.
  double value(const Span& sp, double x, double y, double footprint, double t) {
    double sum = sp.slow_a + (sp.slow_b - sp.slow_a) * t;
    double amp = sp.amp_fast, freq = sp.freq_fast;
    for (int o = sp.first_fast; o < sp.end; ++o, amp *= gain_, freq *= 2.0) {
      const double w = 2.0 - 4.0 * footprint * freq;
      if (w <= 0) break;
      sum += std::min(w, 1.0) * amp *
             value_noise(x * freq + 17.1 * o, y * freq - 9.3 * o, seed_ + 101u * o, cache_[o]);
    }
    return sum * (sp.inv_a + (sp.inv_b - sp.inv_a) * t);
  }
  /// Octaves that an interval of `step` noise units may interpolate: linear interpolation of
  /// value noise over h lattice cells errs by at most ~1.5 h^2 of the octave's amplitude (the
  /// curvature of its smoothstep), so h <= 1/8 keeps every term under ~0.1 gray level typically
  /// and under one at the steepest cloud edge.
  unsigned slow_octaves(double step) const {
    unsigned mask = 0;
    double cells = step;
    for (int o = 0; o < octaves_ && cells <= 0.125; ++o, cells *= 2.0) mask |= 1u << o;
    return mask;
  }

 private:
  int octaves_;
  double gain_;
  std::uint32_t seed_;
  LatticeCache cache_[kMaxOctaves];
};

/// Coverage of a band |d| < half_width seen with a pixel footprint fp (box-filtered edge).
inline double band(double d, double half_width, double fp) {
  const double f = std::max(fp, 1e-6);
  return clamp01((half_width - std::abs(d)) / f + 0.5) * std::min(1.0, 2 * half_width / f);
}

double glare(const SceneParams& s, const cv::Vec3d& d) {
  if (s.sun_strength <= 0) return 0.0;
  // Angle to the sun from the chord length (exact enough for a glare profile, no acos).
  const double g = std::sqrt(std::max(0.0, 2.0 * (1.0 - d.dot(s.sun_dir))));
  return s.sun_strength * (std::exp(-g / 0.03) + 0.35 * std::exp(-g / 0.25));
}

// ---- Shading, split into slow terms and per-pixel detail ----------------------------------
//
// Most of a pixel's cost was in terms that vary over tens to hundreds of pixels: the sky
// gradient, glare, haze, and the coarse octaves of the cloud, terrain and forest fBm. Those are
// evaluated at nodes along each canvas row and interpolated linearly between them wherever the
// nodes show the error to be well under a gray level (`compatible`, Fbm::slow_octaves); near the
// horizon, the sun and the ground/sky edge the interval is halved down to exact pixels. Fine
// detail (fields, crop rows, fine octaves, roads, clutter) stays exact at every pixel.

class GroundShader {
 public:
  explicit GroundShader(const SceneParams& s)
      : s_(s),
        ca_(std::cos(s.field_angle)),
        sa_(std::sin(s.field_angle)),
        inv_size_(1.0 / s.field_size_m),
        half_road_(s.road_width_m / 2) {}

  /// Ground level at (X, Y) metres for a pixel footprint fp (m), given the fBm terms: terrain,
  /// forest mask (after its threshold) and canopy. The per-cell hashes are memoised (neighbouring
  /// pixels share cells), which changes nothing.
  double level(double X, double Y, double fp, double terrain, double forest, double canopy) {
    const SceneParams& s = s_;
    const double u = ca_ * X + sa_ * Y, v = -sa_ * X + ca_ * Y;
    const double size = s.field_size_m;
    const double uc = u * inv_size_, vc = v * inv_size_;  // in field cells
    const std::int64_t fu = floor_i64(uc), fv = floor_i64(vc);
    if (fu != cell_u_ || fv != cell_v_ || !cell_valid_) {
      cell_u_ = fu, cell_v_ = fv, cell_valid_ = true;
      const std::uint32_t cell = hash2(fu, fv, s.seed ^ 0xf1e1dU);
      cell_tone_ = 2 * unit(cell) - 1;
      const std::uint32_t rows = hash2(fu, fv, s.seed ^ 0x4077U);
      cell_rows_ = (rows & 3u) == 0;
      if (cell_rows_) {
        row_period_ = 4.0 + 6.0 * unit(rows);
        row_fade_ = 4.0 / row_period_;
        const double ang = 6.2831853 * unit(rows * 2654435761u);
        row_cos_ = std::cos(ang) / row_period_, row_sin_ = std::sin(ang) / row_period_;
      }
    }
    // Fields: one tone per cell, with crop rows in some; the tone contrast fades out once a field
    // is under a few pixels (it would alias).
    const double cell_fade = clamp01(1.5 - fp * inv_size_ * 4.0);
    double level = s.ground_level + s.field_contrast * cell_tone_ * cell_fade;
    if (cell_rows_) {
      const double rows_fade = clamp01(2.0 - fp * row_fade_);
      if (rows_fade > 0) level += 6.0 * sin_turns(row_cos_ * u + row_sin_ * v) * rows_fade;
    }
    // Forest: large-scale patches, darker and rough.
    if (forest > 0) level += forest * (0.55 * s.ground_level + 18.0 * canopy - level);
    // Gentle terrain-scale variation.
    level += 10.0 * terrain;
    // Roads along some field boundaries (whole grid lines, like section roads).
    const std::int64_t iu = floor_i64(uc + 0.5), iv = floor_i64(vc + 0.5);
    const double du = u - double(iu) * size, dv = v - double(iv) * size;
    if (iu != road_u_ || !road_valid_) {
      road_u_ = iu;
      road_on_u_ = unit(hash2(iu, 7, s.seed ^ 0x70adU)) < s.road_probability;
    }
    if (iv != road_v_ || !road_valid_) {
      road_v_ = iv;
      road_on_v_ = unit(hash2(iv, 11, s.seed ^ 0x70adU)) < s.road_probability;
    }
    road_valid_ = true;
    if (road_on_u_) level += (s.road_level - level) * band(du, half_road_, fp);
    if (road_on_v_) level += (s.road_level - level) * band(dv, half_road_, fp);
    // Clutter: buildings, trees, vehicles: small blobs that look like aircraft below the horizon.
    constexpr double kCell = 40.0;
    const std::int64_t cx = floor_i64(X * (1 / kCell)), cy = floor_i64(Y * (1 / kCell));
    if (cx != blob_x_ || cy != blob_y_ || !blob_valid_) {
      blob_x_ = cx, blob_y_ = cy, blob_valid_ = true;
      const std::uint32_t h = hash2(cx, cy, s.seed ^ 0xb10bU);
      blob_ = unit(h) < s.clutter_density;
      if (blob_) {
        const std::uint32_t h2 = h * 747796405u + 2891336453u;
        blob_cx_ = (double(cx) + 0.2 + 0.6 * unit(h2)) * kCell;
        blob_cy_ = (double(cy) + 0.2 + 0.6 * unit(h2 * 2654435761u)) * kCell;
        blob_r_ = 2.0 + 5.0 * unit(h2 ^ 0x55555555u);
        // Roofs brighter, trees and shadows darker than the fields.
        blob_tone_ = (h2 & 1u) ? 150.0 + 60.0 * unit(h2 >> 3) : 30.0 + 40.0 * unit(h2 >> 5);
      }
    }
    if (blob_) {
      const double dx = X - blob_cx_, dy = Y - blob_cy_;
      const double reach = blob_r_ + std::max(fp, 1e-6);  // band() is 0 beyond this
      if (dx * dx + dy * dy < reach * reach)
        level += (blob_tone_ - level) * band(std::sqrt(dx * dx + dy * dy), blob_r_, fp);
    }
    return level;
  }

 private:
  const SceneParams& s_;
  const double ca_, sa_, inv_size_, half_road_;
  bool cell_valid_ = false, road_valid_ = false, blob_valid_ = false;
  std::int64_t cell_u_ = 0, cell_v_ = 0, road_u_ = 0, road_v_ = 0, blob_x_ = 0, blob_y_ = 0;
  double cell_tone_ = 0, row_period_ = 1, row_fade_ = 4, row_cos_ = 0, row_sin_ = 0;
  bool cell_rows_ = false, road_on_u_ = false, road_on_v_ = false, blob_ = false;
  double blob_cx_ = 0, blob_cy_ = 0, blob_r_ = 0, blob_tone_ = 0;
};

/// fBm channels of a node. Ground: terrain, forest mask, canopy; sky: clouds, cloud shade.
constexpr int kChannels = 3;

/// One exactly evaluated pixel of a canvas row: its slow terms, the raw octaves of its fBm
/// channels, and what `compatible` needs to judge whether two nodes may be interpolated.
struct Node {
  bool ground = false, cloudy = false;
  double base = 0;        ///< ground: transmission; sky: gradient level
  double glare = 0;       ///< sun glare, gray levels
  double haze = 0;        ///< sky: transmission of the cloud layer
  double fp = 0;          ///< pixel footprint: metres (ground) or cloud-scale units (sky)
  double dist = 0;        ///< ground or cloud-layer distance, m
  double px = 0, py = 0;  ///< ground point (m) or cloud-layer point (cloud-scale units)
  double elevation = 0;   ///< sky: sine of the elevation
  double sun = 1;         ///< angle to the sun (chord), for the glare's cusp
  int n[kChannels] = {0, 0, 0};
  float vn[kChannels][kMaxOctaves] = {};
};

constexpr int kNodeStep = 16;  ///< pixels between the first nodes of a row
/// Noise units per metre (ground) or per cloud-scale unit (sky) of each channel.
constexpr double kGroundScale[kChannels] = {1 / 2500.0, 1 / 900.0, 1 / 12.0};
constexpr double kSkyScale[kChannels] = {1.0, 3.1, 0.0};

class RowRenderer {
 public:
  RowRenderer(const SceneParams& s, const cv::Matx33d& M, const Pose& pose)
      : s_(s),
        M_(M),
        C_(pose.C),
        altitude_(-pose.C[2]),
        ground_(s),
        terrain_(4, 0.5, s.seed ^ 0x2aU),
        forest_(3, 0.5, s.seed),
        canopy_(3, 0.5, s.seed ^ 0x7eeU),
        cloud_(6, 0.55, s.seed ^ 0xc10dU),
        shade_(3, 0.5, s.seed ^ 0x5adeU),
        cloud_k_(s.cloud_altitude_m / s.cloud_scale_m),
        forest_lo_(0.55 - s.forest_cover),
        forest_inv_(1.0 / 0.2),
        cloud_lo_(0.45 - 0.9 * s.cloud_cover - s.cloud_softness),
        cloud_inv_(1.0 / (2.0 * s.cloud_softness)) {}

  void render(int y, std::uint16_t* row, int width) {
    row_ = row;
    base_ = M_ * cv::Vec3d(0, y, 1.0);
    col_ = cv::Vec3d(M_(0, 0), M_(1, 0), M_(2, 0));
    Node a = node(0);
    for (int x = 0; x < width - 1;) {
      const int x1 = std::min(width - 1, x + kNodeStep);
      Node b = node(x1);
      fill(x, a, x1, b);
      a = b;
      x = x1;
    }
    row_[width - 1] = exact(width - 1, a);
  }

 private:
  static std::uint16_t to16(double level) {
    return std::uint16_t(std::clamp(level, 0.0, 255.0) * kLevelScale + 0.5);
  }

  cv::Vec3d ray(int x) const { return base_ + col_ * double(x); }
  // The ground point and the cloud-layer point of a ray (its norm cancels).
  cv::Point2d ground_point(const cv::Vec3d& r) const {
    return {C_[0] + r[0] * (altitude_ / r[2]), C_[1] + r[1] * (altitude_ / r[2])};
  }
  cv::Point2d cloud_point(const cv::Vec3d& r) const {
    return {r[0] * (cloud_k_ / -r[2]), r[1] * (cloud_k_ / -r[2])};
  }

  Node node(int x) {
    const SceneParams& s = s_;
    Node n;
    const cv::Vec3d r = ray(x);
    const double norm = cv::norm(r);
    const cv::Vec3d d = r / norm;
    n.sun = std::sqrt(std::max(0.0, 2.0 * (1.0 - d.dot(s.sun_dir))));
    n.glare = glare(s, d);
    if (d[2] > 1e-6 && altitude_ > 0) {
      n.ground = true;
      n.dist = altitude_ / d[2];
      n.base = s.transmission(n.dist);
      const cv::Point2d p = ground_point(r);
      n.px = p.x, n.py = p.y;
      // Pixel footprint grows off-axis on the wide reference canvas (1 / norm^2 per axis).
      n.fp = n.dist * (s.ifov_rad / norm) / std::sqrt(d[2]);
      if (n.base > 1e-4) {
        Fbm* ch[kChannels] = {&terrain_, &forest_, &canopy_};
        for (int k = 0; k < kChannels; ++k) {
          const double sc = kGroundScale[k];
          n.n[k] = ch[k]->active(n.fp * sc);
          ch[k]->sample(p.x * sc, p.y * sc, n.n[k], n.vn[k]);
        }
      }
      return n;
    }
    const double up = -d[2];
    // Brighter towards the horizon (more air along the ray), darker to the zenith; a function of
    // sin(elevation), which is all the gradient needs (no asin per pixel).
    n.elevation = std::max(up, 0.0);
    n.base = s.zenith_level + (s.horizon_level - s.zenith_level) * std::exp(-n.elevation / 0.3);
    // Clouds: fBm on a layer `cloud_altitude_m` above the ownship, drawn at infinity (no
    // parallax).
    if (s.cloud_cover > 0 && up > 0.004) {
      n.cloudy = true;
      n.dist = s.cloud_altitude_m / up;
      const cv::Point2d p = cloud_point(r);
      n.px = p.x, n.py = p.y;
      n.fp = n.dist * s.ifov_rad / std::sqrt(up) / s.cloud_scale_m;
      // Clouds fade into the haze near the horizon (air above the ownship is clearer: 3 V).
      n.haze = std::exp(-3.912 * n.dist / (3.0 * s.visibility_m));
      Fbm* ch[2] = {&cloud_, &shade_};
      for (int k = 0; k < 2; ++k) {
        const double sc = kSkyScale[k];
        n.n[k] = ch[k]->active(n.fp * sc);
        ch[k]->sample(p.x * sc, p.y * sc, n.n[k], n.vn[k]);
      }
    }
    return n;
  }

  /// Whether the slow terms between nodes a and b may be interpolated linearly.
  bool compatible(const Node& a, const Node& b) const {
    if (a.ground != b.ground || a.cloudy != b.cloudy) return false;
    if (std::min(a.sun, b.sun) < 0.02) return false;  // the glare's cusp at the sun
    if (std::abs(a.fp - b.fp) > 0.05 * std::min(a.fp, b.fp)) return false;
    // Haze exp(-3.912 d / V) within 1e-3 of linear.
    const double ddist = std::abs(a.dist - b.dist);
    if (a.ground) return 3.912 * ddist / s_.visibility_m <= 0.1;
    return std::abs(a.elevation - b.elevation) <= 0.03 &&
           3.912 * ddist / (3.0 * s_.visibility_m) <= 0.1;
  }

  Fbm* channel(bool ground, int k) {
    Fbm* g[kChannels] = {&terrain_, &forest_, &canopy_};
    Fbm* c[kChannels] = {&cloud_, &shade_, &shade_};
    return ground ? g[k] : c[k];
  }
  static double scale(bool ground, int k) { return ground ? kGroundScale[k] : kSkyScale[k]; }

  /// The spans of every channel between nodes a and b, octaves in slow[k] interpolated.
  void spans(const Node& a, const Node& b, const unsigned* slow, Fbm::Span* sp) {
    const int channels = a.ground ? 3 : 2;
    for (int k = 0; k < channels; ++k) {
      const double sc = scale(a.ground, k);
      sp[k] = channel(a.ground, k)
                  ->span(a.vn[k], a.n[k], a.fp * sc, b.vn[k], b.n[k], b.fp * sc, slow[k]);
    }
  }

  std::uint16_t exact(int x, const Node& a) {
    const unsigned all[kChannels] = {~0u, ~0u, ~0u};
    Fbm::Span sp[kChannels];
    spans(a, a, all, sp);
    return to16(level(x, a, a, 0.0, sp));
  }

  /// Level of pixel x from the terms interpolated at t in [0, 1) between nodes a and b, with the
  /// fBm spans sp.
  double level(int x, const Node& a, const Node& b, double t, const Fbm::Span* sp) {
    const SceneParams& s = s_;
    auto lerp = [t](double p, double q) { return p + (q - p) * t; };
    const double gl = lerp(a.glare, b.glare), fp = lerp(a.fp, b.fp);
    if (a.ground) {
      const double tr = lerp(a.base, b.base);
      double g = s.horizon_level;
      if (tr > 1e-4) {
        const cv::Point2d p = ground_point(ray(x));
        auto value = [&](Fbm& f, int k) {
          const double sc = kGroundScale[k];
          return f.value(sp[k], p.x * sc, p.y * sc, fp * sc, t);
        };
        const double terrain = value(terrain_, 0);
        const double forest = smoothstep(forest_lo_, forest_inv_, 0.5 + 0.5 * value(forest_, 1));
        const double canopy = forest > 0 ? value(canopy_, 2) : 0.0;
        g = ground_.level(p.x, p.y, fp, terrain, forest, canopy);
      }
      // Haze: the ground fades to the airlight, which is the horizon sky (seamless horizon).
      return g * tr + s.horizon_level * (1 - tr) + gl;
    }
    double level = lerp(a.base, b.base);
    if (a.cloudy) {
      const cv::Point2d p = cloud_point(ray(x));
      const double n = cloud_.value(sp[0], p.x, p.y, fp, t);
      const double cover = smoothstep(cloud_lo_, cloud_inv_, n);
      if (cover > 0) {
        const double sc = kSkyScale[1];
        const double sh = shade_.value(sp[1], p.x * sc, p.y * sc, fp * sc, t);
        const double shade = clamp01(0.5 + 0.8 * sh);
        const double lc = s.cloud_level + (s.cloud_shade - s.cloud_level) * shade;
        level += (lc - level) * cover * lerp(a.haze, b.haze);
      }
    }
    return level + gl;
  }

  /// smoothstep(lo, lo + 1 / inv, x) without the division.
  static double smoothstep(double lo, double inv, double x) {
    const double t = clamp01((x - lo) * inv);
    return t * t * (3 - 2 * t);
  }

  /// Pixels [xa, xb) between nodes a (at xa) and b (at xb): interpolated where `compatible`,
  /// else halved until exact.
  void fill(int xa, const Node& a, int xb, const Node& b) {
    if (xb - xa == 1) {
      row_[xa] = exact(xa, a);
      return;
    }
    if (compatible(a, b)) {
      const double step = std::hypot(a.px - b.px, a.py - b.py);
      unsigned slow[kChannels] = {0, 0, 0};
      for (int k = 0; k < (a.ground ? 3 : 2); ++k)
        slow[k] = channel(a.ground, k)->slow_octaves(step * scale(a.ground, k));
      Fbm::Span sp[kChannels];
      spans(a, b, slow, sp);
      const double inv = 1.0 / (xb - xa);
      for (int x = xa; x < xb; ++x) row_[x] = to16(level(x, a, b, (x - xa) * inv, sp));
      return;
    }
    const int xm = (xa + xb) / 2;
    const Node m = node(xm);
    fill(xa, a, xm, m);
    fill(xm, m, xb, b);
  }

  const SceneParams& s_;
  const cv::Matx33d M_;
  const cv::Vec3d C_;
  const double altitude_;
  GroundShader ground_;
  Fbm terrain_, forest_, canopy_, cloud_, shade_;
  const double cloud_k_;  ///< cloud altitude / cloud scale
  // The forest and cloud-cover thresholds: smoothstep(lo, lo + 1 / inv, fBm).
  const double forest_lo_, forest_inv_, cloud_lo_, cloud_inv_;
  std::uint16_t* row_ = nullptr;
  cv::Vec3d base_, col_;
};

/// Runs f(y) for every row on `threads` threads, rows handed out in small blocks so that
/// expensive (ground) and cheap (sky) rows spread evenly; results do not depend on who ran what.
template <class F>
void parallel_rows(int rows, int threads, F&& f) {
  constexpr int kBlock = 8;
  threads = std::max(1, std::min(threads, rows / 16 + 1));
  std::atomic<int> next{0};
  auto work = [&] {
    for (int y0 = next.fetch_add(kBlock); y0 < rows; y0 = next.fetch_add(kBlock))
      f(y0, std::min(rows, y0 + kBlock));
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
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

/// Bilinear sample of a CV_16U canvas at fixed-point (xf, yf) (kWarpBits fraction bits), the
/// right and lower neighbours existing. The values are halved to 15 bits and the intermediate
/// rows rounded down to 15 bits, so that the vector path below (SSE2 pmaddwd) computes exactly
/// the same integers; this costs under 0.01 gray level.
constexpr int kWarpBits = 7, kWarpOne = 1 << kWarpBits;
inline std::uint16_t bilinear(const std::uint16_t* p, std::size_t step, std::uint32_t ax,
                              std::uint32_t ay) {
  const std::uint32_t top = (p[0] >> 1) * (kWarpOne - ax) + (p[1] >> 1) * ax;
  const std::uint32_t bottom = (p[step] >> 1) * (kWarpOne - ax) + (p[step + 1] >> 1) * ax;
  return std::uint16_t(((top >> kWarpBits) * (kWarpOne - ay) + (bottom >> kWarpBits) * ay +
                        (1u << (kWarpBits - 2))) >>
                       (kWarpBits - 1));
}

/// Pixels [u0, u1) of frame row v, bilinearly sampled from `ref` at Hi * (u, v, 1) (frame ->
/// reference), with replicated borders. Coordinates are computed in float by vector code
/// (under 1e-3 px of error on a canvas this size) and quantised to 1/128 px; the interpolation
/// is integer arithmetic, so the result is the same on every machine.
void warp_span(const cv::Mat& ref, const cv::Matx33d& Hi, int v, int u0, int u1,
               std::uint16_t* dst) {
  constexpr int kBlock = 256;
  alignas(16) std::int32_t xs[kBlock], ys[kBlock];
  const float a0 = float(Hi(0, 0)), c0 = float(Hi(0, 1) * v + Hi(0, 2));
  const float a1 = float(Hi(1, 0)), c1 = float(Hi(1, 1) * v + Hi(1, 2));
  const float a2 = float(Hi(2, 0)), c2 = float(Hi(2, 1) * v + Hi(2, 2));
  // Clamping the coordinate is the replicated border for bilinear sampling (the canvas covers
  // the frames with a margin, so it hardly ever acts); one step short of the last pixel, so that
  // the right and lower neighbours always exist.
  const float xmax = float(ref.cols - 1) - 1.0f / kWarpOne;
  const float ymax = float(ref.rows - 1) - 1.0f / kWarpOne;
  const std::size_t step = ref.step1();
  const auto* base = ref.ptr<const std::uint16_t>(0);
  for (int ub = u0; ub < u1; ub += kBlock) {
    const int n = std::min(kBlock, u1 - ub);
    for (int i = 0; i < n; ++i) {
      const float u = float(ub + i);
      const float rw = 1.0f / (a2 * u + c2);
      float x = (a0 * u + c0) * rw, y = (a1 * u + c1) * rw;
      // The comparisons also send NaN (a point behind the camera) to 0.
      x = x > 0.0f ? x : 0.0f;
      y = y > 0.0f ? y : 0.0f;
      x = x < xmax ? x : xmax;
      y = y < ymax ? y : ymax;
      xs[i] = std::int32_t(x * float(kWarpOne));
      ys[i] = std::int32_t(y * float(kWarpOne));
    }
    std::uint16_t* out = dst + (ub - u0);
    int i = 0;
#if defined(__SSE2__)
    // Four pixels at a time: the two pixel pairs of each as 32-bit loads, both interpolation
    // steps as pmaddwd (16-bit pairs times 16-bit weights, summed in 32 bits).
    const __m128i mask = _mm_set1_epi32(kWarpOne - 1), one = _mm_set1_epi32(kWarpOne);
    const __m128i round = _mm_set1_epi32(1 << (kWarpBits - 2)), bias = _mm_set1_epi32(32768);
    auto pair = [](const std::uint16_t* q) {
      std::int32_t w;
      std::memcpy(&w, q, sizeof w);
      return w;
    };
    for (; i + 4 <= n; i += 4) {
      std::int32_t t[4], b[4];
      for (int j = 0; j < 4; ++j) {
        const std::uint16_t* p =
            base + std::size_t(ys[i + j] >> kWarpBits) * step + (xs[i + j] >> kWarpBits);
        t[j] = pair(p), b[j] = pair(p + step);
      }
      const __m128i ax =
          _mm_and_si128(_mm_load_si128(reinterpret_cast<const __m128i*>(xs + i)), mask);
      const __m128i ay =
          _mm_and_si128(_mm_load_si128(reinterpret_cast<const __m128i*>(ys + i)), mask);
      const __m128i wx = _mm_or_si128(_mm_sub_epi32(one, ax), _mm_slli_epi32(ax, 16));
      const __m128i wy = _mm_or_si128(_mm_sub_epi32(one, ay), _mm_slli_epi32(ay, 16));
      const __m128i top = _mm_srli_epi32(
          _mm_madd_epi16(_mm_srli_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(t)), 1),
                         wx),
          kWarpBits);
      const __m128i bottom = _mm_srli_epi32(
          _mm_madd_epi16(_mm_srli_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(b)), 1),
                         wx),
          kWarpBits);
      __m128i r = _mm_madd_epi16(_mm_or_si128(top, _mm_slli_epi32(bottom, 16)), wy);
      r = _mm_srli_epi32(_mm_add_epi32(r, round), kWarpBits - 1);
      // Unsigned 32 -> 16 bit without SSE4.1: offset into the signed range, pack, offset back.
      r = _mm_packs_epi32(_mm_sub_epi32(r, bias), _mm_sub_epi32(r, bias));
      r = _mm_xor_si128(r, _mm_set1_epi16(std::int16_t(0x8000)));
      _mm_storel_epi64(reinterpret_cast<__m128i*>(out + i), r);
    }
#endif
    for (; i < n; ++i) {
      const std::uint16_t* p = base + std::size_t(ys[i] >> kWarpBits) * step + (xs[i] >> kWarpBits);
      out[i] = bilinear(p, step, std::uint32_t(xs[i] & (kWarpOne - 1)),
                        std::uint32_t(ys[i] & (kWarpOne - 1)));
    }
  }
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
  parallel_rows(size.height, threads, [&](int y0, int y1) {
    RowRenderer renderer(s, M, pose);
    for (int y = y0; y < y1; ++y) renderer.render(y, out.ptr<std::uint16_t>(y), size.width);
  });
  return out;
}

void compose_background(const cv::Mat& reference, const cv::Matx33d& H_sky,
                        const cv::Matx33d& H_ground, const cv::Vec3d& horizon, cv::Size size,
                        cv::Mat& out) {
  CV_Assert(reference.type() == CV_16U && reference.cols >= 2 && reference.rows >= 2);
  out.create(size, CV_16U);
  const int W = size.width, H = size.height;
  const cv::Matx33d sky_inv = H_sky.inv(), ground_inv = H_ground.inv();  // frame -> reference
  for (int v = 0; v < H; ++v) {
    // Below the horizon (ground) where l(u) = a u + b v + c > 0: one interval of the row, found
    // with the very predicate (monotonic in u, rounding included) that defines it.
    const double l0 = horizon[1] * v + horizon[2], a = horizon[0];
    auto ground = [&](int u) { return l0 + a * u > 0; };
    int lo = 0, hi = W;  // ground pixels are [lo, hi)
    if (a == 0) {
      if (!ground(0)) lo = W;
    } else {
      int b = int(std::clamp(std::ceil(-l0 / a), 0.0, double(W)));
      if (a > 0) {  // ground to the right of b
        while (b > 0 && ground(b - 1)) --b;
        while (b < W && !ground(b)) ++b;
        lo = b;
      } else {  // ground to the left of b
        while (b > 0 && !ground(b - 1)) --b;
        while (b < W && ground(b)) ++b;
        hi = b;
      }
    }
    auto* o = out.ptr<std::uint16_t>(v);
    if (lo >= hi) {
      warp_span(reference, sky_inv, v, 0, W, o);
      continue;
    }
    if (lo > 0) warp_span(reference, sky_inv, v, 0, lo, o);
    warp_span(reference, ground_inv, v, lo, hi, o + lo);
    if (hi < W) warp_span(reference, sky_inv, v, hi, W, o + hi);
  }
}

void apply_sensor(const cv::Mat& clean16, const SensorModel& sensor, std::uint64_t seed,
                  cv::Mat& out8) {
  CV_Assert(clean16.type() == CV_16U);
  out8.create(clean16.size(), CV_8U);
  const int W = clean16.cols, H = clean16.rows;
  // Photon shot noise (variance shot_gain * level) plus Gaussian read noise.
  const float read2 = float(sensor.read_sigma * sensor.read_sigma);
  const float gain = float(sensor.shot_gain);
  // Vignetting as 1 - a(u) - b(v) with a + b = k r^2 / r_corner^2 (a radial quadratic fall-off).
  const double r2 = 0.25 * (double(W) * W + double(H) * H);
  std::vector<float> fu(W), fv(H), level(W + 4), noise(W + 4);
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
    // Passes over the row, so that all but the table look-ups are vector code.
    const float gv = 1.0f - fv[v];
    for (int u = 0; u < W; ++u) level[u] = float(in[u]) * (1.0f / 256.0f) * (gv - fu[u]);
    for (int u = 0; u < W; u += 4) {
      s ^= s >> 12;
      s ^= s << 25;
      s ^= s >> 27;
      const std::uint64_t bits = s * 0x2545f4914f6cdd1dull;
      noise[u] = table[bits & 0xffff], noise[u + 1] = table[bits >> 16 & 0xffff];
      noise[u + 2] = table[bits >> 32 & 0xffff], noise[u + 3] = table[bits >> 48];
    }
    int u = 0;
#if defined(__SSE2__)
    // sqrtps is correctly rounded like std::sqrt, so both paths give the same bytes.
    for (; u + 4 <= W; u += 4) {
      const __m128 l = _mm_loadu_ps(level.data() + u);
      const __m128 sigma =
          _mm_sqrt_ps(_mm_add_ps(_mm_set1_ps(read2), _mm_mul_ps(_mm_set1_ps(gain), l)));
      __m128 x = _mm_add_ps(_mm_add_ps(l, _mm_mul_ps(sigma, _mm_loadu_ps(noise.data() + u))),
                            _mm_set1_ps(0.5f));
      x = _mm_min_ps(_mm_max_ps(x, _mm_setzero_ps()), _mm_set1_ps(255.0f));
      const __m128i q = _mm_cvttps_epi32(x);
      const __m128i q16 = _mm_packs_epi32(q, q);
      const int packed = _mm_cvtsi128_si32(_mm_packus_epi16(q16, q16));
      std::memcpy(o + u, &packed, 4);
    }
#endif
    for (; u < W; ++u) {
      const float sigma = std::sqrt(read2 + gain * level[u]);
      const float x = std::min(std::max(level[u] + sigma * noise[u] + 0.5f, 0.0f), 255.0f);
      o[u] = std::uint8_t(int(x));
    }
  }
  for (const auto& hp : sensor.hot_pixels)
    if (hp.x >= 0 && hp.x < W && hp.y >= 0 && hp.y < H) {
      auto& p = out8.at<std::uint8_t>(hp.y, hp.x);
      p = std::max(p, hp.level);
    }
  for (const cv::Point& d : sensor.dead_pixels)
    if (d.x >= 0 && d.x < W && d.y >= 0 && d.y < H) out8.at<std::uint8_t>(d.y, d.x) = 0;
}

}  // namespace airtrack::data::synth
