#include "data/dataset.hpp"

#include <cctype>

namespace airtrack::data {

const char* class_name(ObjectClass c) {
  switch (c) {
    case ObjectClass::kAirplane:
      return "Airplane";
    case ObjectClass::kHelicopter:
      return "Helicopter";
    case ObjectClass::kBird:
      return "Bird";
    case ObjectClass::kDrone:
      return "Drone";
    case ObjectClass::kFlock:
      return "Flock";
    case ObjectClass::kAirborne:
      return "Airborne";
    case ObjectClass::kOther:
      return "Other";
  }
  return "Other";
}

ObjectClass class_from_id(const std::string& id) {
  std::string name;
  for (char ch : id) {
    if (!std::isalpha(static_cast<unsigned char>(ch))) break;
    name += char(std::tolower(static_cast<unsigned char>(ch)));
  }
  // Case-insensitive, so the real data's "BIrd" is a Bird.
  if (name == "airplane") return ObjectClass::kAirplane;
  if (name == "helicopter") return ObjectClass::kHelicopter;
  if (name == "bird") return ObjectClass::kBird;
  if (name == "drone") return ObjectClass::kDrone;
  if (name == "flock") return ObjectClass::kFlock;
  if (name == "airborne") return ObjectClass::kAirborne;
  return ObjectClass::kOther;
}

std::size_t Dataset::num_frames() const {
  std::size_t n = 0;
  for (const auto& f : flights) n += f.frames.size();
  return n;
}

std::size_t Dataset::num_objects() const {
  std::size_t n = 0;
  for (const auto& f : flights)
    for (const auto& fr : f.frames) n += fr.objects.size();
  return n;
}

int Dataset::find_flight(const std::string& id) const {
  for (std::size_t i = 0; i < flights.size(); ++i)
    if (flights[i].id == id) return int(i);
  return -1;
}

}  // namespace airtrack::data
