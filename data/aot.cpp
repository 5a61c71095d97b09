#include "data/aot.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <unordered_set>

#include <spdlog/spdlog.h>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "data/json_pull.hpp"

namespace airtrack::data {
namespace fs = std::filesystem;
namespace {

// Key matching with the literal's length known at compile time (a plain == costs a strlen and a
// library call per key, a tenth of the parse).
template <std::size_t N>
bool is(const std::string& key, const char (&literal)[N]) {
  return key.size() == N - 1 && std::memcmp(key.data(), literal, N - 1) == 0;
}

std::string format_double(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "Infinity" : "-Infinity";
  char b[32];
  auto r = std::to_chars(b, b + sizeof b, v);
  return std::string(b, r.ptr);
}

// ---- The groundtruth.json schema ---------------------------------------

// One entity as read, before entities are grouped into frames.
struct Pending {
  std::int64_t time_ns = 0;
  int frame = 0;
  std::uint32_t order = 0;  // position in the file, so a frame keeps its objects in file order
  bool has_object = false;
  std::string img_name;
  Object object;
};

class GroundtruthReader {
 public:
  GroundtruthReader(const fs::path& file, const fs::path& root, Progress* progress)
      : file_(file.string()), root_(root), json_(file, file_, progress) {
    json_.where = [this]() -> std::string {
      if (flight_ == nullptr) return {};
      if (entity_ < 0) return "samples/" + *flight_;
      return "samples/" + *flight_ + "/entities/" + std::to_string(entity_);
    };
  }

  std::vector<Flight> read() {
    if (json_.peek() != JsonPull::Kind::kObject) type_error("", "an object");
    json_.begin_object();
    bool first = true, saw_samples = false;
    while (json_.next_key(first, key_)) {
      if (is(key_, "samples")) {
        saw_samples = true;
        read_samples();
      } else {
        json_.skip_value();  // the top-level metadata holds nothing the reader needs
      }
    }
    json_.expect_end();
    if (!saw_samples) fail("samples", "missing (expected {\"samples\": {<flight_id>: ...}})");
    if (duplicates_ > 0)
      spdlog::warn("{}: {} entities repeat an earlier one (same frame, id and box); read once",
                   file_, duplicates_);
    return std::move(flights_);
  }

 private:
  [[noreturn]] void fail(const std::string& path, const std::string& what) {
    input_error(file_ + ": " + (path.empty() ? "(top level)" : path) + ": " + what);
  }
  // Reads the offending value so the message can show it.
  [[noreturn]] void type_error(const std::string& path, const char* expected) {
    const JsonPull::Kind k = json_.peek();
    const std::string value = json_.capture_value();
    fail(path, std::string("expected ") + expected + ", got " + kind_name(k) + " " + value);
  }

  std::string flight_path() const { return "samples/" + *flight_; }
  std::string entity_path(const char* key = nullptr) const {
    std::string p = flight_path() + "/entities/" + std::to_string(entity_);
    return key ? p + "/" + key : p;
  }

  void read_samples() {
    if (json_.peek() != JsonPull::Kind::kObject) type_error("samples", "an object");
    json_.begin_object();
    bool first = true;
    std::string id;
    while (json_.next_key(first, id)) {
      if (!seen_.insert(id).second) fail("samples/" + id, "flight listed twice");
      read_flight(id);
    }
  }

  void read_flight(const std::string& id) {
    Flight flight;
    flight.id = id;
    flight.image_dir = root_ / "Images" / id;
    flight_ = &flight.id;
    entity_ = -1;
    if (json_.peek() != JsonPull::Kind::kObject) type_error(flight_path(), "an object");
    json_.begin_object();
    bool first = true;
    std::vector<Pending> pending;
    while (json_.next_key(first, key_)) {
      if (is(key_, "metadata"))
        read_flight_metadata(flight);
      else if (is(key_, "entities"))
        read_entities(pending);
      else
        json_.skip_value();
    }
    build_frames(flight, pending);
    flight_ = nullptr;
    flights_.push_back(std::move(flight));
  }

  void read_flight_metadata(Flight& flight) {
    const std::string path = flight_path() + "/metadata";
    if (json_.peek() != JsonPull::Kind::kObject) type_error(path, "an object");
    json_.begin_object();
    bool first = true;
    std::string key;
    while (json_.next_key(first, key)) {
      if (is(key, "fps")) {
        flight.fps = read_double(path + "/fps");
        if (!(flight.fps > 0) || !std::isfinite(flight.fps))
          fail(path + "/fps", "expected a positive frame rate, got " + format_double(flight.fps));
      } else if (is(key, "resolution")) {
        read_resolution(flight, path + "/resolution");
      } else if (is(key, "data_path")) {
        // Where the challenge's bucket kept the images; locally they are always under
        // <root>/Images/<flight_id>, so only its type is checked.
        if (json_.peek() != JsonPull::Kind::kString) type_error(path + "/data_path", "a string");
        json_.read_string(key_);
      } else {
        json_.skip_value();
      }
    }
  }

  void read_resolution(Flight& flight, const std::string& path) {
    if (json_.peek() != JsonPull::Kind::kObject) type_error(path, "an object");
    json_.begin_object();
    bool first = true;
    std::string key;
    while (json_.next_key(first, key)) {
      if (is(key, "width") || is(key, "height")) {
        const std::int64_t v = read_int(path + "/" + key);
        if (v <= 0 || v > 1 << 20)
          fail(path + "/" + key, "expected a positive image size, got " + std::to_string(v));
        (is(key, "width") ? flight.width : flight.height) = int(v);
      } else {
        json_.skip_value();
      }
    }
  }

  void read_entities(std::vector<Pending>& pending) {
    const std::string path = flight_path() + "/entities";
    if (json_.peek() != JsonPull::Kind::kArray) type_error(path, "a list");
    json_.begin_array();
    bool first = true;
    entity_ = 0;
    while (json_.next_element(first)) {
      Pending p;
      p.order = std::uint32_t(pending.size());
      read_entity(p);
      pending.push_back(std::move(p));
      ++entity_;
    }
    entity_ = -1;
  }

  void read_entity(Pending& p) {
    if (json_.peek() != JsonPull::Kind::kObject)
      type_error(flight_path() + "/entities/" + std::to_string(entity_), "an object");
    json_.begin_object();
    bool first = true, has_time = false, has_frame = false, has_id = false, has_bb = false;
    while (json_.next_key(first, key_)) {
      if (is(key_, "time")) {
        p.time_ns = read_int("time");
        has_time = true;
      } else if (is(key_, "blob")) {
        read_blob(p, has_frame);
      } else if (is(key_, "id")) {
        if (json_.peek() != JsonPull::Kind::kString) type_error(entity_path("id"), "a string");
        json_.read_string(p.object.id);
        has_id = true;
      } else if (is(key_, "bb")) {
        p.object.box = read_box("bb");
        has_bb = true;
      } else if (is(key_, "labels")) {
        read_labels(p);
      } else if (is(key_, "img_name")) {
        if (json_.peek() != JsonPull::Kind::kString)
          type_error(entity_path("img_name"), "a string");
        json_.read_string(p.img_name);
      } else if (is(key_, "flight_id")) {
        if (json_.peek() != JsonPull::Kind::kString)
          type_error(entity_path("flight_id"), "a string");
        json_.read_string(value_);
        if (value_ != *flight_)
          fail(entity_path("flight_id"), "\"" + value_ + "\" differs from the flight it is in");
      } else {
        json_.skip_value();
      }
    }
    if (!has_time) fail(entity_path(), "missing time");
    if (!has_frame) fail(entity_path(), "missing blob/frame");
    if (has_id != has_bb)
      fail(entity_path(),
           has_id ? "has an id (\"" + p.object.id + "\") but no bb" : "has a bb but no id");
    p.has_object = has_id;
    if (p.has_object) p.object.cls = class_from_id(p.object.id);
    // AOT names images <19-digit time><flight id>.png; older files sometimes leave it out.
    if (p.img_name.empty()) p.img_name = std::to_string(p.time_ns) + *flight_ + ".png";
  }

  void read_blob(Pending& p, bool& has_frame) {
    if (json_.peek() != JsonPull::Kind::kObject) type_error(entity_path("blob"), "an object");
    json_.begin_object();
    bool first = true;
    std::string& key = blob_key_;
    while (json_.next_key(first, key)) {
      if (is(key, "frame")) {
        const std::int64_t f = read_int("blob/frame");
        if (f < 0 || f > std::numeric_limits<int>::max())
          fail(entity_path("blob/frame"), "expected a frame number >= 0, got " + std::to_string(f));
        p.frame = int(f);
        has_frame = true;
      } else if (is(key, "range_distance_m")) {
        // NaN (Python's token), null or missing all mean: no range (not a planned aircraft).
        if (json_.peek() == JsonPull::Kind::kNull) {
          json_.skip_value();
          continue;
        }
        const double r = read_double("blob/range_distance_m");
        if (r < 0)
          fail(entity_path("blob/range_distance_m"),
               "expected a range >= 0 m, got " + format_double(r));
        if (std::isfinite(r)) p.object.range_m = float(r);
      } else {
        json_.skip_value();
      }
    }
  }

  void read_labels(Pending& p) {
    if (json_.peek() != JsonPull::Kind::kObject) type_error(entity_path("labels"), "an object");
    json_.begin_object();
    bool first = true;
    std::string& key = blob_key_;
    while (json_.next_key(first, key)) {
      if (is(key, "is_above_horizon")) {
        const std::int64_t h = read_int("labels/is_above_horizon");
        if (h < -1 || h > 1)
          fail(entity_path("labels/is_above_horizon"),
               "expected 1 (above), 0 (unclear) or -1 (below), got " + std::to_string(h));
        p.object.horizon = Horizon(h);
      } else {
        json_.skip_value();
      }
    }
  }

  // Paths are given as a string, or as a key under the current entity, so the hot loop never
  // builds one unless it reports an error.
  std::string path_of(const std::string& path) const { return path; }
  std::string path_of(const char* entity_key) const { return entity_path(entity_key); }

  template <class P>
  double read_double(const P& path) {
    if (json_.peek() != JsonPull::Kind::kNumber) type_error(path_of(path), "a number");
    return json_.read_number().value;
  }

  template <class P>
  std::int64_t read_int(const P& path) {
    if (json_.peek() != JsonPull::Kind::kNumber) type_error(path_of(path), "an integer");
    const JsonPull::Number n = json_.read_number();
    if (n.is_integer) return n.integer;
    // Python writes 480.0 for a float that holds a whole number; accept it exactly.
    if (std::isfinite(n.value) && n.value == std::floor(n.value) && std::fabs(n.value) < 9e15)
      return std::int64_t(n.value);
    fail(path_of(path), "expected an integer, got " + std::string(n.text));
  }

  // `bb`: [x_left, y_top, w, h]; anything else is an error, never a silently wrong box.
  Box read_box(const char* key) {
    if (json_.peek() != JsonPull::Kind::kArray)
      type_error(path_of(key), "a list of 4 numbers [x_left, y_top, w, h]");
    json_.begin_array();
    double v[4];
    std::string& shown = box_text_;  // a member: its capacity is reused, entity after entity
    shown.assign("[");
    int count = 0;
    bool first = true, bad = false;
    while (json_.next_element(first)) {
      if (count > 0) shown += ", ";
      if (json_.peek() != JsonPull::Kind::kNumber) {
        shown += json_.capture_value(20);
        bad = true;
      } else {
        const JsonPull::Number n = json_.read_number();
        shown += n.text;
        if (count < 4) v[count] = n.value;
        if (!std::isfinite(n.value)) bad = true;
      }
      ++count;
    }
    shown += "]";
    if (count != 4)
      fail(path_of(key),
           "expected 4 numbers [x_left, y_top, w, h], got " + std::to_string(count) + ": " + shown);
    if (bad) fail(path_of(key), "expected 4 finite numbers [x_left, y_top, w, h], got " + shown);
    if (v[2] < 0 || v[3] < 0) fail(path_of(key), "negative width or height: " + shown);
    return Box{v[0], v[1], v[2], v[3]};
  }

  void build_frames(Flight& flight, std::vector<Pending>& pending) {
    // Entities are not sorted by time in real files; group by blob.frame, keeping file order
    // within a frame. Sorting 64-bit keys (frame, position) instead of the entities themselves
    // is several times faster.
    std::vector<std::uint64_t> keys(pending.size());
    for (std::size_t i = 0; i < pending.size(); ++i)
      keys[i] = (std::uint64_t(std::uint32_t(pending[i].frame)) << 32) | pending[i].order;
    std::sort(keys.begin(), keys.end());
    auto at = [&](std::size_t k) -> Pending& { return pending[keys[k] & 0xffffffffu]; };
    std::size_t i = 0;
    flight.frames.reserve(pending.size());
    while (i < keys.size()) {
      const Pending& head = at(i);
      std::size_t j = i;
      std::size_t with_objects = 0;
      for (; j < keys.size() && at(j).frame == head.frame; ++j) {
        const Pending& e = at(j);
        if (e.time_ns != head.time_ns)
          fail(flight_path() + "/entities/" + std::to_string(e.order) + "/time",
               "frame " + std::to_string(head.frame) +
                   " has two times: " + std::to_string(head.time_ns) + " (entity " +
                   std::to_string(head.order) + ") and " + std::to_string(e.time_ns));
        with_objects += e.has_object;
      }
      Frame frame;
      frame.time_ns = head.time_ns;
      frame.index = head.frame;
      frame.img_name = std::move(at(i).img_name);
      frame.objects.reserve(with_objects);
      for (std::size_t k = i; k < j; ++k) {
        if (!at(k).has_object) continue;
        // One object, one box a frame: an entity repeated exactly is dropped (counted), the same
        // id with another box contradicts the first (found by fuzz/groundtruth.cpp).
        const Object& o = at(k).object;
        auto same = std::find_if(frame.objects.begin(), frame.objects.end(),
                                 [&](const Object& p) { return p.id == o.id; });
        if (same == frame.objects.end()) {
          frame.objects.push_back(std::move(at(k).object));
        } else if (same->box == o.box) {
          ++duplicates_;
        } else {
          fail(flight_path() + "/entities/" + std::to_string(at(k).order) + "/id",
               "\"" + o.id + "\" is in frame " + std::to_string(head.frame) +
                   " twice, with two boxes");
        }
      }
      flight.frames.push_back(std::move(frame));
      i = j;
    }
    flight.frames.shrink_to_fit();
    std::stable_sort(flight.frames.begin(), flight.frames.end(),
                     [](const Frame& a, const Frame& b) { return a.time_ns < b.time_ns; });
  }

  std::string file_;
  fs::path root_;
  JsonPull json_;
  std::vector<Flight> flights_;
  std::unordered_set<std::string> seen_;
  std::int64_t duplicates_ = 0;                    // exact repeats of an entity, dropped
  const std::string* flight_ = nullptr;            // the flight being read, for messages
  std::int64_t entity_ = -1;                       // the entity being read, or -1
  std::string key_, value_, blob_key_, box_text_;  // reused so the hot loop does not allocate
};

}  // namespace

fs::path groundtruth_path(const fs::path& root) { return root / "ImageSets" / "groundtruth.json"; }

std::vector<Flight> read_groundtruth(const fs::path& json_file, const fs::path& root,
                                     const ReaderConfig& config) {
  std::error_code ec;
  if (!fs::is_regular_file(json_file, ec))
    input_error(json_file.string() +
                ": missing (an AOT part folder holds ImageSets/groundtruth.json)");
  const auto size = std::int64_t(fs::file_size(json_file, ec));
  // A bar only where reading takes long enough to watch (real parts: hundreds of MB).
  std::unique_ptr<Progress> progress;
  if (config.progress && !ec && size > (64 << 20))
    progress =
        std::make_unique<Progress>("reading " + json_file.filename().string(), size, "bytes");
  const auto start = std::chrono::steady_clock::now();
  GroundtruthReader reader(json_file, root, progress.get());
  std::vector<Flight> flights = reader.read();
  if (progress) progress->finish();
  std::size_t frames = 0, objects = 0;
  for (const auto& f : flights) {
    frames += f.frames.size();
    for (const auto& fr : f.frames) objects += fr.objects.size();
  }
  spdlog::debug("{}: {} flights, {} frames, {} objects in {:.2f} s", json_file.string(),
                flights.size(), frames, objects,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return flights;
}

Dataset read_aot(const std::vector<fs::path>& roots, const ReaderConfig& config) {
  if (roots.empty()) input_error("no AOT part folder given");
  Dataset dataset;
  std::unordered_set<std::string> seen;
  for (const fs::path& given : roots) {
    std::error_code ec;
    fs::path root = given, file;
    // Also accept the groundtruth.json itself: <root>/ImageSets/groundtruth.json.
    if (fs::is_regular_file(given, ec)) {
      file = given;
      root = given.parent_path().parent_path();
    } else {
      if (!fs::is_directory(given, ec)) input_error(given.string() + ": no such folder");
      file = groundtruth_path(given);
    }
    std::vector<Flight> flights = read_groundtruth(file, root, config);
    for (Flight& f : flights) {
      if (!seen.insert(f.id).second)
        input_error(file.string() + ": samples/" + f.id + ": flight also in an earlier part");
      dataset.flights.push_back(std::move(f));
    }
    dataset.roots.push_back(root);
  }
  return dataset;
}

}  // namespace airtrack::data
