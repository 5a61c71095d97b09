#pragma once
// The in-memory form of an AOT-layout dataset: flights -> frames ->
// objects. Every later stage reads data only through these types, so the same code runs on the
// real Amazon AOT dataset and on `airtrack generate` output.

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "core/types.hpp"

namespace airtrack::data {

/// Object classes as AOT names them in ids ("Airplane1", "Bird3"; the real data also has the
/// misspelling "BIrd", which is a Bird).
enum class ObjectClass : std::uint8_t {
  kAirplane,
  kHelicopter,
  kBird,
  kDrone,
  kFlock,
  kAirborne,
  kOther,
};
constexpr int kNumObjectClasses = 7;

/// "Airplane", "Helicopter", "Bird", ...
const char* class_name(ObjectClass c);
/// The class of an AOT object id: its leading letters, case-insensitive ("BIrd2" -> kBird);
/// kOther for an unknown name.
ObjectClass class_from_id(const std::string& id);

/// AOT `labels.is_above_horizon`: 1 above, -1 below, 0 unclear.
enum class Horizon : std::int8_t { kBelow = -1, kUnclear = 0, kAbove = 1 };

struct Object {
  std::string id;  ///< AOT id, e.g. "Airplane1"; unique within a flight
  ObjectClass cls = ObjectClass::kOther;
  Box box;                                                  ///< box: x_left, y_top, w, h in pixels
  float range_m = std::numeric_limits<float>::quiet_NaN();  ///< NaN when unknown
  Horizon horizon = Horizon::kUnclear;

  bool has_range() const { return !std::isnan(range_m); }
  /// AOT gives a range only for planned aircraft (the encounters it was recorded for).
  bool planned() const { return has_range(); }
};

struct Frame {
  std::int64_t time_ns = 0;     ///< AOT `time`, nanoseconds
  int index = 0;                ///< AOT `blob.frame`
  std::string img_name;         ///< file name under the flight's image folder
  std::vector<Object> objects;  ///< empty for a frame without objects
};

struct Flight {
  std::string id;                   ///< 32-hex AOT flight id
  std::filesystem::path image_dir;  ///< <root>/Images/<flight_id>
  double fps = 10.0;
  int width = 2448, height = 2048;
  std::vector<Frame> frames;  ///< sorted by time

  std::filesystem::path image_path(const Frame& f) const { return image_dir / f.img_name; }
};

struct Dataset {
  std::vector<std::filesystem::path> roots;  ///< the AOT part folders read
  std::vector<Flight> flights;               ///< in the order of the files, parts concatenated

  std::size_t num_frames() const;
  std::size_t num_objects() const;
  /// Index into `flights`, or -1.
  int find_flight(const std::string& id) const;
};

}  // namespace airtrack::data
