#pragma once
// Backgrounds for synthetic AOT sequences: sky (gradient, fBm clouds, sun glare) above a
// textured ground plane (fields, roads, forest, clutter) fading into haze, plus the sensor model
// (shot + read noise, vignetting, hot pixels).
//
// Why a reference canvas: procedural texture costs ~60 ns a pixel even with the row
// interpolation of its slow terms (render_scene.cpp), too much per 5 MP frame. The scene is
// rendered once per segment of frames into a wider "reference" view (same rotation as a key
// frame, principal point shifted so that every frame of the segment fits), and each frame is a
// projective warp of that canvas: the sky part by the rotation homography (sky and clouds are at
// infinity), the ground part by the ground-plane-induced homography. Frame pixels are therefore
// exactly consistent with the homographies written to the sidecar.

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "data/camera.hpp"

namespace airtrack::data::synth {

/// Images in the renderer are CV_16U holding gray level * 256 (8-bit output after noise).
constexpr double kLevelScale = 256.0;

/// Visibility classes of AOT (paper section IV-A: 69 % good, 26 % medium, 5 % poor).
enum class Visibility { kGood = 0, kMedium = 1, kPoor = 2 };
const char* visibility_name(Visibility v);

/// One flight's sampled scene; all levels are 8-bit gray levels.
struct SceneParams {
  Visibility visibility = Visibility::kGood;
  double visibility_m = 20000;  ///< meteorological visibility (Koschmieder: contrast 2 %)
  double ifov_rad = 0.001;      ///< angle of one pixel, for band-limiting textures
  // sky
  double horizon_level = 215, zenith_level = 150;
  cv::Vec3d sun_dir = {1, 0, -0.5};  ///< unit, world NED
  double sun_strength = 30;
  double cloud_cover = 0.3;        ///< 0..1
  double cloud_altitude_m = 1500;  ///< above the ownship
  double cloud_scale_m = 1500;     ///< largest cloud scale
  double cloud_level = 240, cloud_shade = 180, cloud_softness = 0.12;
  // ground
  double ground_level = 110, field_contrast = 25;
  double field_size_m = 250, field_angle = 0.3;
  double road_probability = 0.15, road_level = 150, road_width_m = 8;
  double forest_cover = 0.3, clutter_density = 0.08;
  std::uint32_t seed = 1;

  /// Atmospheric transmission over `distance_m` (Koschmieder: exp(-3.912 d / V)).
  double transmission(double distance_m) const;
};

/// Renders the scene as seen by a camera with intrinsics K and pose `pose` (the sky for rays
/// above the horizon, the ground plane below, haze by distance) into a CV_16U canvas of `size`.
/// Deterministic: a pure function of its inputs whatever `threads` is.
cv::Mat render_reference(const SceneParams& scene, const cv::Matx33d& K, const Pose& pose,
                         cv::Size size, int threads);

/// The background of one frame: the reference canvas warped by `H_sky` (reference pixel ->
/// frame pixel) above the horizon `horizon` (horizon_line of the frame) and by `H_ground` below.
/// One pass: each pixel is sampled (bilinear, 1/128 px, replicated border) by the one mapping
/// of its side of the horizon. Result CV_16U, frame size.
void compose_background(const cv::Mat& reference, const cv::Matx33d& H_sky,
                        const cv::Matx33d& H_ground, const cv::Vec3d& horizon, cv::Size size,
                        cv::Mat& out);

/// The sensor: photon shot noise (variance shot_gain * level) plus Gaussian read noise,
/// vignetting (relative fall-off at the corners), hot and dead pixels.
struct SensorModel {
  double read_sigma = 1.5;   ///< gray levels
  double shot_gain = 0.02;   ///< variance per gray level
  double vignetting = 0.08;  ///< fall-off at the image corner
  struct HotPixel {
    int x, y;
    std::uint8_t level;
  };
  std::vector<HotPixel> hot_pixels;    ///< fixed per flight (a sensor defect)
  std::vector<cv::Point> dead_pixels;  ///< fixed per flight: always 0
};

/// 16-bit clean image -> 8-bit noisy frame. `seed` decides the noise (one per frame).
void apply_sensor(const cv::Mat& clean16, const SensorModel& sensor, std::uint64_t seed,
                  cv::Mat& out8);

}  // namespace airtrack::data::synth
