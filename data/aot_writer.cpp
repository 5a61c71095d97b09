#include "data/aot_writer.hpp"

#include <charconv>
#include <cmath>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace airtrack::data {
namespace {

/// Shortest round-trip text of a number; NaN / Infinity as Python's json writes them.
void number(std::string& out, double v) {
  if (std::isnan(v)) {
    out += "NaN";
    return;
  }
  if (std::isinf(v)) {
    out += v > 0 ? "Infinity" : "-Infinity";
    return;
  }
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

/// Pixel and metre values are rounded to 1/100: more digits only add bytes.
double cents(double v) { return std::isfinite(v) ? std::round(v * 100.0) / 100.0 : v; }

void string(std::string& out, const std::string& s) { out += Json(s).dump(); }

}  // namespace

std::string aot_img_name(std::int64_t time_ns, const std::string& flight_id) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%019lld", static_cast<long long>(time_ns));
  return buf + flight_id + ".png";
}

std::string groundtruth_text(const std::vector<Flight>& flights, const Json& metadata) {
  std::string out;
  out.reserve(1 << 20);
  out += "{\"metadata\": ";
  out += metadata.dump();
  out += ", \"samples\": {";
  for (std::size_t fi = 0; fi < flights.size(); ++fi) {
    const Flight& f = flights[fi];
    if (fi) out += ", ";
    out += "\n";
    string(out, f.id);
    out += ": {\"metadata\": {\"data_path\": ";
    string(out, "Images/" + f.id + "/");
    out += ", \"fps\": ";
    number(out, f.fps);
    out += ", \"number_of_frames\": " + std::to_string(f.frames.size());
    out += ", \"duration\": ";
    number(out, double(f.frames.size()) / f.fps);
    out += ", \"resolution\": {\"height\": " + std::to_string(f.height) +
           ", \"width\": " + std::to_string(f.width) + "}}, \"entities\": [";
    bool first = true;
    auto begin_entity = [&](const Frame& fr) {
      out += first ? "\n" : ",\n";
      first = false;
      out += "{\"time\": " + std::to_string(fr.time_ns) +
             ", \"blob\": {\"frame\": " + std::to_string(fr.index) + ", \"range_distance_m\": ";
    };
    auto end_entity = [&](const Frame& fr) {
      out += ", \"flight_id\": ";
      string(out, f.id);
      out += ", \"img_name\": ";
      string(out, fr.img_name);
      out += "}";
    };
    for (const Frame& fr : f.frames) {
      if (fr.objects.empty()) {
        begin_entity(fr);
        out += "NaN}";
        end_entity(fr);
        continue;
      }
      for (const Object& o : fr.objects) {
        begin_entity(fr);
        number(out, cents(o.range_m));
        out += "}, \"id\": ";
        string(out, o.id);
        out += ", \"bb\": [";
        number(out, cents(o.box.x));
        out += ", ";
        number(out, cents(o.box.y));
        out += ", ";
        number(out, cents(o.box.w));
        out += ", ";
        number(out, cents(o.box.h));
        out += "], \"labels\": {\"is_above_horizon\": " + std::to_string(int(o.horizon)) + "}";
        end_entity(fr);
      }
    }
    out += "]}";
  }
  out += "}}\n";
  return out;
}

void write_groundtruth(const std::filesystem::path& root, const std::vector<Flight>& flights,
                       const Json& metadata) {
  const auto dir = root / "ImageSets";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) runtime_error(dir.string() + ": cannot create folder: " + ec.message());
  write_file_atomic(dir / "groundtruth.json", groundtruth_text(flights, metadata), true);
}

}  // namespace airtrack::data
