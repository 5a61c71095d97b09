#pragma once
// The per-flight truth file of generated data, `<root>/Sidecar/<flight_id>.json` (AOT has none):
// camera intrinsics, per-frame homographies and ownship state, and every object's 3-D state.
// Later stages use it to check frame alignment (section III-A), angular rate error and tCPA
// (section III-D). Strict JSON (no NaN): every number is finite.
//
// Frames of reference: world NED (metres), camera OpenCV axes (x right, y down, z forward), see
// data/camera.hpp. Homographies map pixel coordinates of frame t-1 to frame t (identity for
// frame 0), 3x3 row-major in the file.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"
#include "data/dataset.hpp"

namespace airtrack::data {

struct ObjectTruth {
  std::string id;  ///< AOT id ("Airplane1", "Bird2")
  ObjectClass cls = ObjectClass::kOther;
  bool planned = false;   ///< has a range in groundtruth.json
  bool labelled = false;  ///< has a box in groundtruth.json in this frame
  cv::Vec3d position_m;   ///< camera frame, metres
  /// Velocity relative to the ownship, in the current camera axes (the rotation of the camera
  /// itself is not included), m/s.
  cv::Vec3d velocity_mps;
  double range_m = 0;
  /// Line-of-sight rate, inertial: |p x v| / |p|^2 in deg/s.
  double angular_rate_deg_s = 0;
  /// deg/px times the object's pixel speed between frames (what an image tracker measures,
  /// ego-rotation included), deg/s.
  double image_rate_deg_s = 0;
  /// Time from this frame to the closest point of approach, s (negative: already past), and the
  /// miss distance there (constant-velocity relative motion, exact for these trajectories).
  double tcpa_s = 0;
  double cpa_distance_m = 0;
  Box box;                              ///< projected extent, unclipped; box: x_left, y_top, w, h
  Horizon horizon = Horizon::kUnclear;  ///< as in groundtruth.json
};

/// Something drawn that is not an aircraft or a bird and is never in groundtruth.json: the
/// false-positive sources a detector must learn to ignore. Classes: "vehicle", "building",
/// "mast", "cloud_wisp" (in the world, moving with it), "lens_dust", "glare" (fixed in the
/// image), "hot_pixel", "dead_pixel" (sensor defects).
struct DistractorTruth {
  std::string cls;
  Box box;  ///< clipped to the image; box: x_left, y_top, w, h
};

struct FrameTruth {
  int frame = 0;
  std::int64_t time_ns = 0;
  /// Ground (below the horizon): the ground-plane-induced homography t-1 -> t. The alignment
  /// crop (centre-bottom) sees mostly ground, so this is "the" frame homography.
  cv::Matx33d homography = cv::Matx33d::eye();
  /// Sky and clouds (at infinity): the rotation homography K R_t^T R_{t-1} K^-1.
  cv::Matx33d homography_sky = cv::Matx33d::eye();
  /// Horizon line (a, b, c), a u + b v + c > 0 below it, unit (a, b) so the value is pixels.
  cv::Vec3d horizon;
  cv::Vec3d ownship_position_m;  ///< world NED
  cv::Vec3d ownship_velocity_mps;
  double yaw_deg = 0, pitch_deg = 0, roll_deg = 0;
  std::vector<ObjectTruth> objects;  ///< every object in front of the camera and in the image
  std::vector<DistractorTruth> distractors;  ///< optional when read (older sidecars: none)
};

struct FlightTruth {
  static constexpr int kVersion = 1;
  std::string flight_id;
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double hfov_deg = 0, deg_per_px = 0;
  double fps = 10;
  std::string visibility;   ///< good | medium | poor
  double visibility_m = 0;  ///< meteorological visibility
  /// What the frames are drawn on: "procedural" (the generator's sky and ground) or
  /// "photo:<file>" (a real photograph, relative to background.photos); optional when read.
  std::string background = "procedural";
  std::vector<FrameTruth> frames;

  cv::Matx33d K() const { return {fx, 0, cx, 0, fy, cy, 0, 0, 1}; }
};

/// `<root>/Sidecar/<flight_id>.json`.
std::filesystem::path sidecar_path(const std::filesystem::path& root, const std::string& flight_id);
/// The sidecar of a flight read from an AOT root (`<root>/Images/<flight_id>/`): beside its
/// Images folder.
std::filesystem::path sidecar_path(const Flight& flight);
/// The flight's sidecar, or nothing when it has none (real data); a sidecar that exists and
/// does not parse is an input Error naming it.
std::optional<FlightTruth> read_flight_truth(const Flight& flight);

Json to_json(const FlightTruth& truth);
/// Strict: missing keys or wrong types are input Errors naming `where` and the JSON path.
FlightTruth flight_truth_from_json(const Json& j, const std::string& where);

/// Atomic write.
void write_sidecar(const std::filesystem::path& file, const FlightTruth& truth);
FlightTruth read_sidecar(const std::filesystem::path& file);

}  // namespace airtrack::data
