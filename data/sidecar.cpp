#include "data/sidecar.hpp"

#include "core/error.hpp"
#include "core/fs.hpp"

namespace airtrack::data {
namespace {

Json vec(const cv::Vec3d& v) { return Json::array({v[0], v[1], v[2]}); }
Json mat(const cv::Matx33d& m) {
  Json a = Json::array();
  for (int i = 0; i < 9; ++i) a.push_back(m.val[i]);
  return a;
}

// Strict accessors: every failure names the file and the JSON path.
struct In {
  const std::string& where;
  /// `path/key`, or `key` at the top level.
  static std::string join(const std::string& path, const char* key) {
    return path.empty() ? std::string(key) : path + "/" + key;
  }
  [[noreturn]] void fail(const std::string& path, const std::string& what) const {
    input_error(where + ": " + path + ": " + what);
  }
  const Json& at(const Json& j, const char* key, const std::string& path) const {
    if (!j.is_object()) fail(path, "expected an object");
    auto it = j.find(key);
    if (it == j.end()) fail(join(path, key), "missing");
    return *it;
  }
  double num(const Json& j, const char* key, const std::string& path) const {
    const Json& v = at(j, key, path);
    if (!v.is_number()) fail(join(path, key), "expected a number, got " + v.dump());
    return v.get<double>();
  }
  /// An integer in [lo, hi] (found by fuzz/sidecar.cpp: a huge width cast to int was UB).
  int integer(const Json& j, const char* key, const std::string& path, int lo, int hi) const {
    const Json& v = at(j, key, path);
    if (!v.is_number_integer() || v.get<std::int64_t>() < lo || v.get<std::int64_t>() > hi)
      fail(join(path, key), "expected an integer in [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "], got " + v.dump());
    return int(v.get<std::int64_t>());
  }
  std::string str(const Json& j, const char* key, const std::string& path) const {
    const Json& v = at(j, key, path);
    if (!v.is_string()) fail(join(path, key), "expected a string, got " + v.dump());
    return v.get<std::string>();
  }
  bool boolean(const Json& j, const char* key, const std::string& path) const {
    const Json& v = at(j, key, path);
    if (!v.is_boolean()) fail(join(path, key), "expected true or false, got " + v.dump());
    return v.get<bool>();
  }
  std::vector<double> nums(const Json& j, const char* key, const std::string& path,
                           std::size_t n) const {
    const Json& v = at(j, key, path);
    if (!v.is_array() || v.size() != n)
      fail(join(path, key), "expected " + std::to_string(n) + " numbers, got " + v.dump());
    std::vector<double> out;
    for (const Json& e : v) {
      if (!e.is_number()) fail(join(path, key), "expected numbers, got " + v.dump());
      out.push_back(e.get<double>());
    }
    return out;
  }
  cv::Vec3d vec3(const Json& j, const char* key, const std::string& path) const {
    const auto v = nums(j, key, path, 3);
    return {v[0], v[1], v[2]};
  }
  cv::Matx33d mat3(const Json& j, const char* key, const std::string& path) const {
    const auto v = nums(j, key, path, 9);
    cv::Matx33d m;
    for (int i = 0; i < 9; ++i) m.val[i] = v[i];
    return m;
  }
};

}  // namespace

std::filesystem::path sidecar_path(const std::filesystem::path& root,
                                   const std::string& flight_id) {
  return root / "Sidecar" / (flight_id + ".json");
}

std::filesystem::path sidecar_path(const Flight& flight) {
  return sidecar_path(flight.image_dir.parent_path().parent_path(), flight.id);
}

std::optional<FlightTruth> read_flight_truth(const Flight& flight) {
  const std::filesystem::path file = sidecar_path(flight);
  if (!std::filesystem::exists(file)) return std::nullopt;
  return read_sidecar(file);
}

Json to_json(const FlightTruth& t) {
  Json j;
  j["version"] = FlightTruth::kVersion;
  j["flight_id"] = t.flight_id;
  j["camera"] = {{"width", t.width},
                 {"height", t.height},
                 {"fx", t.fx},
                 {"fy", t.fy},
                 {"cx", t.cx},
                 {"cy", t.cy},
                 {"hfov_deg", t.hfov_deg},
                 {"deg_per_px", t.deg_per_px}};
  j["fps"] = t.fps;
  j["visibility"] = t.visibility;
  j["visibility_m"] = t.visibility_m;
  j["background"] = t.background;
  j["conventions"] =
      "world NED metres; camera x right, y down, z forward; homography maps frame t-1 pixels to "
      "frame t (row-major): ground-plane-induced for the ground, homography_sky (rotation only) "
      "for sky and clouds; velocities relative to the ownship in camera axes";
  Json frames = Json::array();
  for (const FrameTruth& f : t.frames) {
    Json o = Json::array();
    for (const ObjectTruth& ob : f.objects)
      o.push_back({{"id", ob.id},
                   {"class", class_name(ob.cls)},
                   {"planned", ob.planned},
                   {"labelled", ob.labelled},
                   {"position_m", vec(ob.position_m)},
                   {"velocity_mps", vec(ob.velocity_mps)},
                   {"range_m", ob.range_m},
                   {"angular_rate_deg_s", ob.angular_rate_deg_s},
                   {"image_rate_deg_s", ob.image_rate_deg_s},
                   {"tcpa_s", ob.tcpa_s},
                   {"cpa_distance_m", ob.cpa_distance_m},
                   {"box", to_json(ob.box)},
                   {"is_above_horizon", int(ob.horizon)}});
    frames.push_back({{"frame", f.frame},
                      {"time", f.time_ns},
                      {"homography", mat(f.homography)},
                      {"homography_sky", mat(f.homography_sky)},
                      {"horizon", vec(f.horizon)},
                      {"ownship",
                       {{"position_m", vec(f.ownship_position_m)},
                        {"velocity_mps", vec(f.ownship_velocity_mps)},
                        {"yaw_deg", f.yaw_deg},
                        {"pitch_deg", f.pitch_deg},
                        {"roll_deg", f.roll_deg}}},
                      {"objects", std::move(o)}});
    Json d = Json::array();
    for (const DistractorTruth& x : f.distractors)
      d.push_back({{"class", x.cls}, {"box", to_json(x.box)}});
    frames.back()["distractors"] = std::move(d);
  }
  j["frames"] = std::move(frames);
  return j;
}

FlightTruth flight_truth_from_json(const Json& j, const std::string& where) {
  const In in{where};
  FlightTruth t;
  const int version = in.integer(j, "version", "", 0, 1 << 30);
  if (version != FlightTruth::kVersion)
    in.fail("version", "expected " + std::to_string(FlightTruth::kVersion) + ", got " +
                           std::to_string(version));
  t.flight_id = in.str(j, "flight_id", "");
  const Json& c = in.at(j, "camera", "");
  t.width = in.integer(c, "width", "camera", 1, 1 << 20);
  t.height = in.integer(c, "height", "camera", 1, 1 << 20);
  t.fx = in.num(c, "fx", "camera");
  t.fy = in.num(c, "fy", "camera");
  t.cx = in.num(c, "cx", "camera");
  t.cy = in.num(c, "cy", "camera");
  t.hfov_deg = in.num(c, "hfov_deg", "camera");
  t.deg_per_px = in.num(c, "deg_per_px", "camera");
  t.fps = in.num(j, "fps", "");
  t.visibility = in.str(j, "visibility", "");
  t.visibility_m = in.num(j, "visibility_m", "");
  if (j.contains("background")) t.background = in.str(j, "background", "");
  const Json& frames = in.at(j, "frames", "");
  if (!frames.is_array()) in.fail("frames", "expected a list");
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::string p = "frames/" + std::to_string(i);
    const Json& fj = frames[i];
    FrameTruth f;
    f.frame = in.integer(fj, "frame", p, 0, 1 << 30);
    const Json& time = in.at(fj, "time", p);
    if (!time.is_number_integer()) in.fail(p + "/time", "expected an integer, got " + time.dump());
    f.time_ns = time.get<std::int64_t>();
    f.homography = in.mat3(fj, "homography", p);
    f.homography_sky = in.mat3(fj, "homography_sky", p);
    f.horizon = in.vec3(fj, "horizon", p);
    const Json& own = in.at(fj, "ownship", p);
    f.ownship_position_m = in.vec3(own, "position_m", p + "/ownship");
    f.ownship_velocity_mps = in.vec3(own, "velocity_mps", p + "/ownship");
    f.yaw_deg = in.num(own, "yaw_deg", p + "/ownship");
    f.pitch_deg = in.num(own, "pitch_deg", p + "/ownship");
    f.roll_deg = in.num(own, "roll_deg", p + "/ownship");
    const Json& objs = in.at(fj, "objects", p);
    if (!objs.is_array()) in.fail(p + "/objects", "expected a list");
    for (std::size_t k = 0; k < objs.size(); ++k) {
      const std::string q = p + "/objects/" + std::to_string(k);
      const Json& oj = objs[k];
      ObjectTruth o;
      o.id = in.str(oj, "id", q);
      o.cls = class_from_id(o.id);
      o.planned = in.boolean(oj, "planned", q);
      o.labelled = in.boolean(oj, "labelled", q);
      o.position_m = in.vec3(oj, "position_m", q);
      o.velocity_mps = in.vec3(oj, "velocity_mps", q);
      o.range_m = in.num(oj, "range_m", q);
      o.angular_rate_deg_s = in.num(oj, "angular_rate_deg_s", q);
      o.image_rate_deg_s = in.num(oj, "image_rate_deg_s", q);
      o.tcpa_s = in.num(oj, "tcpa_s", q);
      o.cpa_distance_m = in.num(oj, "cpa_distance_m", q);
      o.box = box_from_json(in.at(oj, "box", q), where + ": " + q + "/box");
      const int h = in.integer(oj, "is_above_horizon", q, -1, 1);
      o.horizon = Horizon(h);
      f.objects.push_back(std::move(o));
    }
    if (fj.contains("distractors")) {
      const Json& ds = in.at(fj, "distractors", p);
      if (!ds.is_array()) in.fail(p + "/distractors", "expected a list");
      for (std::size_t k = 0; k < ds.size(); ++k) {
        const std::string q = p + "/distractors/" + std::to_string(k);
        DistractorTruth x;
        x.cls = in.str(ds[k], "class", q);
        x.box = box_from_json(in.at(ds[k], "box", q), where + ": " + q + "/box");
        f.distractors.push_back(std::move(x));
      }
    }
    t.frames.push_back(std::move(f));
  }
  return t;
}

void write_sidecar(const std::filesystem::path& file, const FlightTruth& truth) {
  write_json_atomic(file, to_json(truth), 1);
}

FlightTruth read_sidecar(const std::filesystem::path& file) {
  const std::string text = read_file(file);
  Json j;
  try {
    j = Json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    input_error(file.string() + ": not valid JSON: " + e.what());
  }
  return flight_truth_from_json(j, file.string());
}

}  // namespace airtrack::data
