#pragma once
// `airtrack generate`: synthetic flight sequences written in exactly the AOT layout
// (data/aot.hpp), so every later stage runs on them unchanged, plus a per-flight truth sidecar that
// AOT does not have (homographies, 3-D intruder states, angular rates, tCPA).
//
// What is modelled, and why (paper section IV-A describes the AOT data it stands in for):
// - a pinhole camera on an ownship that translates and turns (bounded sinusoidal yaw, pitch and
//   roll plus vibration jitter), so frames shift by several to tens of pixels and need the
//   frame alignment of section III-A;
// - sky (gradient, fBm clouds of several scales, sun glare) above a tilting horizon, textured
//   ground (fields, roads, forest, clutter) below, haze by distance, visibility good / medium /
//   poor at 69 / 26 / 5 %;
// - the background moves exactly by homographies: the sky by the rotation homography K R K^-1
//   (it is at infinity), the ground by its plane-induced homography (exact for any translation;
//   the two are written separately to the sidecar);
// - intruders (airplanes, helicopters, drones) with physical sizes on 3-D straight trajectories,
//   about 55 % on collision or near-collision courses and 1/5 below the horizon, rendered with
//   sub-pixel accuracy, motion blur, a PSF and contrast falling with range;
// - distractors: birds (labelled BirdN without a range, as AOT does), ground clutter, cloud
//   edges, shot + read noise and hot pixels, so there are false positives to mine;
// - or, per flight, a real photograph instead of the procedural sky and ground
//   (BackgroundConfig, data/synth/photo_background.hpp).
//
// Deterministic: the same config (seed included) gives byte-identical files whatever the number
// of threads (every random draw is seeded by flight and frame, never by thread).

#include <cstdint>
#include <filesystem>
#include <string>

#include "core/config.hpp"
#include "data/align_samples.hpp"
#include "data/camera.hpp"

namespace airtrack::data::synth {

/// The ownship's motion. Attitude = mean + one sinusoid per axis (amplitude, random period and
/// phase) + per-frame jitter; the flight path is straight and level along the mean heading.
struct OwnshipConfig {
  double speed_min_mps = 25, speed_max_mps = 60;
  double altitude_min_m = 300, altitude_max_m = 1500;
  /// Mean camera pitch (negative looks down, putting the horizon above the image centre).
  double pitch_min_deg = -5, pitch_max_deg = 1;
  double yaw_amplitude_deg = 6, pitch_amplitude_deg = 1, roll_amplitude_deg = 5;
  double period_min_s = 8, period_max_s = 25;
  double jitter_deg = 0.02;  ///< per-frame attitude noise (vibration), standard deviation

  template <class V>
  void fields(V& v) {
    v("speed_min_mps", speed_min_mps, config::in_range(0.0, 300.0));
    v("speed_max_mps", speed_max_mps, config::in_range(0.0, 300.0));
    v("altitude_min_m", altitude_min_m, config::in_range(20.0, 10000.0));
    v("altitude_max_m", altitude_max_m, config::in_range(20.0, 10000.0));
    v("pitch_min_deg", pitch_min_deg, config::in_range(-45.0, 45.0));
    v("pitch_max_deg", pitch_max_deg, config::in_range(-45.0, 45.0));
    v("yaw_amplitude_deg", yaw_amplitude_deg, config::in_range(0.0, 45.0));
    v("pitch_amplitude_deg", pitch_amplitude_deg, config::in_range(0.0, 20.0));
    v("roll_amplitude_deg", roll_amplitude_deg, config::in_range(0.0, 45.0));
    v("period_min_s", period_min_s, config::in_range(0.5, 1000.0));
    v("period_max_s", period_max_s, config::in_range(0.5, 1000.0));
    v("jitter_deg", jitter_deg, config::in_range(0.0, 2.0));
  }
};

/// Weather and landscape.
struct SceneConfig {
  /// Visibility classes, relative weights (AOT: 69 / 26 / 5 %).
  double good_weight = 0.69, medium_weight = 0.26, poor_weight = 0.05;
  double cloud_cover_max = 0.7;   ///< per flight cover drawn from [0, max] (poor: overcast)
  double clutter_density = 0.08;  ///< share of 40 m ground cells with a building / tree blob
  /// Frames per reference canvas at most (the scene is re-rendered per segment).
  int max_segment_frames = 50;

  template <class V>
  void fields(V& v) {
    v("good_weight", good_weight, config::at_least(0.0));
    v("medium_weight", medium_weight, config::at_least(0.0));
    v("poor_weight", poor_weight, config::at_least(0.0));
    v("cloud_cover_max", cloud_cover_max, config::in_range(0.0, 1.0));
    v("clutter_density", clutter_density, config::in_range(0.0, 1.0));
    v("max_segment_frames", max_segment_frames, config::in_range(1, 10000));
  }
};

/// Intruders: the planned aircraft of AOT encounters, plus drones.
struct IntrudersConfig {
  int min_per_flight = 1, max_per_flight = 2;
  double airplane_weight = 0.6, helicopter_weight = 0.25, drone_weight = 0.15;
  /// Share on collision or near-collision courses (miss distance under 150 m; AOT: 55 %).
  double collision_fraction = 0.55;
  /// Share that start below the horizon (AOT: 19 % below, 1 % on it).
  double below_horizon_fraction = 0.2;
  /// Range when an aircraft first appears, log-uniform (AOT: 600-2000 m for the 25-75 %).
  double min_range_m = 400, max_range_m = 3000;
  double min_closing_mps = 20, max_closing_mps = 120;
  double drone_min_range_m = 30, drone_max_range_m = 200;
  /// Drones as planned objects (with a range) or unplanned (NaN range, like AOT's "other").
  bool drones_planned = false;
  /// Intrinsic contrast against the airlight, |c0| drawn from [min, max]; 75 % darker.
  double min_contrast = 0.15, max_contrast = 0.5;
  /// Objects whose box, each side taken as at least 1 px (the PSF spreads anything over a
  /// pixel), is smaller than this are drawn but not labelled (AOT's smallest boxes: 4 px^2).
  double min_box_area_px = 3;

  template <class V>
  void fields(V& v) {
    v("min_per_flight", min_per_flight, config::in_range(0, 50));
    v("max_per_flight", max_per_flight, config::in_range(0, 50));
    v("airplane_weight", airplane_weight, config::at_least(0.0));
    v("helicopter_weight", helicopter_weight, config::at_least(0.0));
    v("drone_weight", drone_weight, config::at_least(0.0));
    v("collision_fraction", collision_fraction, config::in_range(0.0, 1.0));
    v("below_horizon_fraction", below_horizon_fraction, config::in_range(0.0, 1.0));
    v("min_range_m", min_range_m, config::in_range(20.0, 50000.0));
    v("max_range_m", max_range_m, config::in_range(20.0, 50000.0));
    v("min_closing_mps", min_closing_mps, config::in_range(1.0, 500.0));
    v("max_closing_mps", max_closing_mps, config::in_range(1.0, 500.0));
    v("drone_min_range_m", drone_min_range_m, config::in_range(5.0, 10000.0));
    v("drone_max_range_m", drone_max_range_m, config::in_range(5.0, 10000.0));
    v("drones_planned", drones_planned);
    v("min_contrast", min_contrast, config::in_range(0.0, 1.0));
    v("max_contrast", max_contrast, config::in_range(0.0, 1.0));
    v("min_box_area_px", min_box_area_px, config::in_range(0.0, 1e6));
  }
};

/// Things that are not aircraft.
struct DistractorsConfig {
  double birds_per_flight = 1.0;  ///< Poisson mean
  double bird_min_range_m = 40, bird_max_range_m = 250;
  double bird_min_span_m = 0.3, bird_max_span_m = 1.2;
  double hot_pixels_per_mp = 10;
  double dead_pixels_per_mp = 4;
  /// False-positive sources, recorded per frame in the sidecar (`distractors`), never labelled.
  /// Ground objects in view (Poisson mean per flight): vehicles (60 % of them driving),
  /// buildings and masts, a few pixels wide at a few km, like aircraft below the horizon.
  double ground_objects_per_flight = 40;
  double cloud_wisps_per_flight = 3;  ///< small soft clouds, 30-120 m, drifting with the wind
  double lens_dust_per_flight = 1.5;  ///< soft dark spots fixed in the image
  double glare_probability = 0.15;    ///< share of flights with a lens-flare ghost
  /// Contrast magnitude of ground objects and wisps against the local background.
  double min_contrast = 0.1, max_contrast = 0.45;

  template <class V>
  void fields(V& v) {
    v("birds_per_flight", birds_per_flight, config::in_range(0.0, 100.0));
    v("bird_min_range_m", bird_min_range_m, config::in_range(5.0, 5000.0));
    v("bird_max_range_m", bird_max_range_m, config::in_range(5.0, 5000.0));
    v("bird_min_span_m", bird_min_span_m, config::in_range(0.05, 5.0));
    v("bird_max_span_m", bird_max_span_m, config::in_range(0.05, 5.0));
    v("hot_pixels_per_mp", hot_pixels_per_mp, config::in_range(0.0, 10000.0));
    v("dead_pixels_per_mp", dead_pixels_per_mp, config::in_range(0.0, 10000.0));
    v("ground_objects_per_flight", ground_objects_per_flight, config::in_range(0.0, 10000.0));
    v("cloud_wisps_per_flight", cloud_wisps_per_flight, config::in_range(0.0, 1000.0));
    v("lens_dust_per_flight", lens_dust_per_flight, config::in_range(0.0, 1000.0));
    v("glare_probability", glare_probability, config::in_range(0.0, 1.0));
    v("min_contrast", min_contrast, config::in_range(0.0, 1.0));
    v("max_contrast", max_contrast, config::in_range(0.0, 1.0));
  }
};

/// Sensor and optics.
struct NoiseConfig {
  double read_sigma_min = 1.0, read_sigma_max = 2.5;  ///< gray levels, per flight
  double shot_gain = 0.02;                            ///< shot-noise variance per gray level
  double vignetting = 0.08;                           ///< relative fall-off at the corners
  double psf_sigma_px = 0.6;                          ///< optics blur
  double exposure_ms = 8;                             ///< motion blur of moving objects

  template <class V>
  void fields(V& v) {
    v("read_sigma_min", read_sigma_min, config::in_range(0.0, 50.0));
    v("read_sigma_max", read_sigma_max, config::in_range(0.0, 50.0));
    v("shot_gain", shot_gain, config::in_range(0.0, 10.0));
    v("vignetting", vignetting, config::in_range(0.0, 0.9));
    v("psf_sigma_px", psf_sigma_px, config::in_range(0.0, 10.0));
    v("exposure_ms", exposure_ms, config::in_range(0.0, 100.0));
  }
};

/// Real imagery instead of the procedural sky and ground.
///
/// Photographs (data/synth/photo_background.hpp): a photo flight takes one photo, fitted to
/// cover every view of the flight and taken to be at infinity: its frames are exact rotation
/// homographies of it (the sidecar's `homography` and `homography_sky` are both that one, its
/// `background` names the photo). Intruders and birds are drawn into it at physical size with a
/// level taken from the local background, and the sensor's read noise is topped up to the
/// flight's target over the photo's own noise.
///
/// Footage (data/synth/footage_background.hpp): the frames of real flights in the AOT layout,
/// e.g. hours of intruder-free footage of your own. A footage flight takes frames_per_flight
/// consecutive frames of a source flight (chosen at random among those long enough), fitted to
/// the camera; the camera's motion is the footage's own (LK + RANSAC between consecutive frames,
/// read as a rotation with the camera's K: set camera.hfov_deg to the footage's over the crop),
/// so the new intruders move with the background and the sidecar's homographies are that
/// motion; the source's labelled objects are kept (boxes through the fit) beside the new ones,
/// whose ids begin with "Synth". No ground objects or cloud wisps are added (the footage has
/// its own clutter; the image-fixed and sensor distractors are), no vignetting is added, and
/// the read noise is topped up over the footage's own.
struct BackgroundConfig {
  /// A folder of photos (searched recursively, sorted by path); "" = no photos.
  std::string photos;
  /// Share of flights drawn on a photo when `photos` is set (the rest stay procedural).
  double photo_fraction = 1.0;
  /// An AOT-layout dataset root whose flights are the footage; "" = no footage.
  std::string footage;
  /// Share of flights drawn on footage when `footage` is set (before photos are drawn for the
  /// rest).
  double footage_fraction = 1.0;
  LkParams footage_lk;  ///< how the footage's motion is estimated

  template <class V>
  void fields(V& v) {
    v("photos", photos);
    v("photo_fraction", photo_fraction, config::in_range(0.0, 1.0));
    v("footage", footage);
    v("footage_fraction", footage_fraction, config::in_range(0.0, 1.0));
    v("footage_lk", footage_lk);
  }
};

struct GenerateOutputConfig {
  int png_compression = 1;  ///< zlib level 0-9 (OpenCV's default is 1: fastest)
  int threads = 0;          ///< 0 = all hardware threads
  bool sidecar = true;      ///< write <out>/Sidecar/<flight_id>.json

  template <class V>
  void fields(V& v) {
    v("png_compression", png_compression, config::in_range(0, 9));
    v("threads", threads, config::in_range(0, 1024));
    v("sidecar", sidecar);
  }
};

/// The whole generator config. The defaults are a small, fast dataset for a CPU demo.
struct GenerateConfig {
  static constexpr int kVersion = 1;
  int version = kVersion;
  /// Random seed; -1 takes the command's `--seed` instead (the command resolves it, and the
  /// resolved config holds the seed used).
  std::int64_t seed = 1;
  int flights = 3;
  int frames_per_flight = 40;
  double fps = 10;  ///< AOT: 10 Hz
  CameraConfig camera;
  OwnshipConfig ownship;
  SceneConfig scene;
  IntrudersConfig intruders;
  DistractorsConfig distractors;
  NoiseConfig noise;
  BackgroundConfig background;
  GenerateOutputConfig output;

  template <class V>
  void fields(V& v) {
    v("version", version);
    v("seed", seed, config::at_least<std::int64_t>(-1));
    v("flights", flights, config::in_range(1, 100000));
    v("frames_per_flight", frames_per_flight, config::in_range(1, 100000));
    v("fps", fps, config::in_range(0.1, 1000.0));
    v("camera", camera);
    v("ownship", ownship);
    v("scene", scene);
    v("intruders", intruders);
    v("distractors", distractors);
    v("noise", noise);
    v("background", background);
    v("output", output);
  }
};

/// Cross-field checks the per-field ranges cannot express (min <= max pairs, weights); a config
/// Error naming the fields.
void validate(const GenerateConfig& config);

struct GenerateSummary {
  int flights = 0;
  std::int64_t frames = 0;
  std::int64_t objects = 0;   ///< labelled boxes, all classes
  std::int64_t aircraft = 0;  ///< labelled boxes of airplanes, helicopters and drones
  std::int64_t empty_frames = 0;
  double seconds = 0;
  std::filesystem::path groundtruth;  ///< <out>/ImageSets/groundtruth.json
};

/// Writes the dataset under `out`: Images/<flight_id>/<img_name>.png, Sidecar/<flight_id>.json,
/// config.resolved.json, and ImageSets/groundtruth.json last (atomically, durably), so a killed
/// run never leaves an index pointing at missing images. The config is validated and `out` is
/// checked (an existing non-empty folder needs `overwrite`) before any file is written. A
/// config seed of -1 is an error here: resolve it first.
GenerateSummary generate_dataset(const GenerateConfig& config, const std::filesystem::path& out,
                                 bool overwrite);

}  // namespace airtrack::data::synth
