#include "core/types.hpp"

#include <algorithm>
#include <cmath>

#include "core/error.hpp"

namespace airtrack {

double iou(const Box& a, const Box& b) {
  const double iw = std::min(a.right(), b.right()) - std::max(a.x, b.x);
  const double ih = std::min(a.bottom(), b.bottom()) - std::max(a.y, b.y);
  if (iw <= 0 || ih <= 0) return 0.0;
  const double inter = iw * ih;
  const double uni = a.area() + b.area() - inter;
  return uni > 0 ? inter / uni : 0.0;
}

Json to_json(const Box& b) { return Json::array({b.x, b.y, b.w, b.h}); }

Box box_from_json(const Json& j, const std::string& where) {
  if (!j.is_array() || j.size() != 4 ||
      !std::all_of(j.begin(), j.end(), [](const Json& v) { return v.is_number(); }))
    input_error(where + ": expected 4 numbers [x_left, y_top, w, h], got " + j.dump());
  Box b{j[0].get<double>(), j[1].get<double>(), j[2].get<double>(), j[3].get<double>()};
  if (b.w < 0 || b.h < 0) input_error(where + ": negative box size in " + j.dump());
  return b;
}

Json to_json(const Detection& d) {
  Json j;
  j["x"] = d.box.cx();
  j["y"] = d.box.cy();
  j["w"] = d.box.w;
  j["h"] = d.box.h;
  j["s"] = d.score;
  j["n"] = d.label;
  j["track_id"] = d.track_id;
  if (std::isfinite(d.range_m)) j["range_m"] = d.range_m;
  if (std::isfinite(d.angular_rate_deg_s)) j["angular_rate_deg_s"] = d.angular_rate_deg_s;
  return j;
}

Detection detection_from_json(const Json& j, const std::string& where) {
  auto number = [&](const char* key) {
    auto it = j.find(key);
    if (it == j.end() || !it->is_number())
      input_error(where + "/" + key + ": expected a number, got " +
                  (it == j.end() ? std::string("nothing") : it->dump()));
    return it->get<double>();
  };
  if (!j.is_object()) input_error(where + ": expected a detection object, got " + j.dump());
  Detection d;
  const double w = number("w"), h = number("h");
  if (w < 0 || h < 0) input_error(where + ": negative box size " + j.dump());
  d.box = Box::from_center(number("x"), number("y"), w, h);
  d.score = float(number("s"));
  if (auto it = j.find("n"); it != j.end() && it->is_string()) d.label = it->get<std::string>();
  if (auto it = j.find("track_id"); it != j.end() && it->is_number_integer())
    d.track_id = it->get<std::int64_t>();
  if (j.contains("range_m")) d.range_m = float(number("range_m"));
  if (j.contains("angular_rate_deg_s")) d.angular_rate_deg_s = float(number("angular_rate_deg_s"));
  return d;
}

}  // namespace airtrack
