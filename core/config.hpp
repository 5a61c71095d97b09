#pragma once
// Configs: one struct per component, defaults in the struct, strict JSON parsing, `--set`
// overrides, and the resolved config written next to every output (STYLE.md, "Configs").
//
// A config struct lists its fields once, in a `fields` template that both the reader and the
// writer walk:
//
//   struct CameraConfig {
//     int width = 2448;
//     double hfov_deg = 37.0;
//     template <class V> void fields(V& v) {
//       v("width", width, at_least(16));
//       v("hfov_deg", hfov_deg, in_range(1.0, 179.0));
//     }
//   };
//
// A top-level config also has `static constexpr int kVersion` and an `int version` field; a file
// whose version differs is rejected. Field types: bool, integers, float, double, std::string,
// std::vector<T>, and nested structs with `fields`.

#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/error.hpp"

namespace airtrack {

/// JSON with key order preserved, so resolved configs read in declaration order.
using Json = nlohmann::ordered_json;

/// `v`, or null where JSON has no number for it (NaN, +-infinity).
Json number_or_null(double v);

namespace config {

// ---- Constraints on a field's value ------------------------------------------------------

/// Inclusive range; either bound may be absent.
template <class T>
struct Range {
  std::optional<T> lo, hi;
  std::string check(T v) const {
    if ((lo && v < *lo) || (hi && v > *hi)) {
      std::ostringstream s;
      s << "expected a value";
      if (lo && hi)
        s << " in [" << *lo << ", " << *hi << "]";
      else if (lo)
        s << " >= " << *lo;
      else
        s << " <= " << *hi;
      return s.str();
    }
    return {};
  }
};
template <class T>
Range<T> in_range(T lo, T hi) {
  return {lo, hi};
}
template <class T>
Range<T> at_least(T lo) {
  return {lo, std::nullopt};
}
template <class T>
Range<T> at_most(T hi) {
  return {std::nullopt, hi};
}

/// A string field restricted to a set of values.
struct OneOf {
  std::vector<std::string> values;
  std::string check(const std::string& v) const;
};
inline OneOf one_of(std::vector<std::string> values) { return {std::move(values)}; }

/// No constraint.
struct Any {
  template <class T>
  std::string check(const T&) const {
    return {};
  }
};

// ---- Walkers -----------------------------------------------------------------------------

template <class T, class = void>
struct HasFields : std::false_type {};

class Reader;
template <class T>
struct HasFields<T, std::void_t<decltype(std::declval<T&>().fields(std::declval<Reader&>()))>>
    : std::true_type {};

/// Reads a JSON object into a struct strictly: every key must be a known field, every value of
/// the field's type and within its constraint. Missing keys keep their defaults. Errors are
/// config errors `<source>: <dotted.path>: <what>`.
class Reader {
 public:
  Reader(const Json& object, std::string source, std::string path);

  template <class T, class C = Any>
  void operator()(const char* key, T& value, const C& check = {}) {
    known_.emplace_back(key);
    auto it = object_.find(key);
    if (it == object_.end()) return;
    read(*it, join(key), value, check);
  }

  /// Rejects keys that no field claimed; called after `fields`.
  void finish() const;

  /// Reads `j` into `value` (a struct with `fields`) at `path`.
  template <class T>
  static void read_struct(const Json& j, const std::string& source, const std::string& path,
                          T& value) {
    if (!j.is_object()) fail(source, path, "expected an object, got " + describe(j));
    Reader r(j, source, path);
    value.fields(r);
    r.finish();
  }

  [[noreturn]] static void fail(const std::string& source, const std::string& path,
                                const std::string& what);
  /// A short rendering of a JSON value for error messages: `"abc" (a string)`.
  static std::string describe(const Json& j);

 private:
  std::string join(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }

  template <class T, class C>
  void read(const Json& j, const std::string& path, T& value, const C& check) {
    if constexpr (HasFields<T>::value) {
      read_struct(j, source_, path, value);
    } else if constexpr (std::is_same_v<T, bool>) {
      if (!j.is_boolean()) fail(source_, path, "expected true or false, got " + describe(j));
      value = j.get<bool>();
    } else if constexpr (std::is_integral_v<T>) {
      if (!j.is_number_integer()) fail(source_, path, "expected an integer, got " + describe(j));
      if (j.is_number_unsigned() ? j.get<std::uint64_t>() > std::uint64_t(INT64_MAX) : false)
        fail(source_, path, "integer out of range: " + j.dump());
      const std::int64_t v = j.get<std::int64_t>();
      if (v < std::int64_t(std::numeric_limits<T>::min()) ||
          (v > 0 && std::uint64_t(v) > std::uint64_t(std::numeric_limits<T>::max())))
        fail(source_, path, "integer out of range: " + j.dump());
      value = T(v);
      constrain(j, path, value, check);
    } else if constexpr (std::is_floating_point_v<T>) {
      if (!j.is_number()) fail(source_, path, "expected a number, got " + describe(j));
      value = j.get<T>();
      constrain(j, path, value, check);
    } else if constexpr (std::is_same_v<T, std::string>) {
      if (!j.is_string()) fail(source_, path, "expected a string, got " + describe(j));
      value = j.get<std::string>();
      constrain(j, path, value, check);
    } else {
      read_vector(j, path, value, check);
    }
  }

  template <class E, class C>
  void read_vector(const Json& j, const std::string& path, std::vector<E>& value, const C& check) {
    if (!j.is_array()) fail(source_, path, "expected a list, got " + describe(j));
    std::vector<E> out(j.size());
    for (std::size_t i = 0; i < j.size(); ++i)
      read(j[i], path + "[" + std::to_string(i) + "]", out[i], check);
    value = std::move(out);
  }

  template <class T, class C>
  void constrain(const Json& j, const std::string& path, const T& value, const C& check) {
    const std::string problem = check.check(value);
    if (!problem.empty()) fail(source_, path, problem + ", got " + describe(j));
  }

  const Json& object_;
  std::string source_, path_;
  std::vector<std::string> known_;
};

/// Writes a struct's fields to JSON, in declaration order.
class Writer {
 public:
  template <class T, class C = Any>
  void operator()(const char* key, const T& value, const C& = {}) {
    out_[key] = write(value);
  }
  Json& json() { return out_; }

  template <class T>
  static Json write(const T& value) {
    if constexpr (HasFields<T>::value) {
      Writer w;
      const_cast<T&>(value).fields(w);  // `fields` only reads through the Writer.
      return w.out_;
    } else if constexpr (std::is_arithmetic_v<T> || std::is_same_v<T, std::string>) {
      return Json(value);
    } else {
      Json a = Json::array();
      for (const auto& e : value) a.push_back(write(e));
      return a;
    }
  }

 private:
  Json out_ = Json::object();
};

// ---- Loading -----------------------------------------------------------------------------

/// Parses a JSON file; a syntax error is a config error naming the file, line and column.
Json read_json_file(const std::filesystem::path& path);

/// Applies one `a.b.c=value` assignment to `tree`. The path must already exist in `tree` (which
/// holds every field with its default), so a misspelled key is an error naming it. The value is
/// read as JSON when it parses as JSON, else as a string (`--set camera.mode=fast`).
void apply_override(Json& tree, const std::string& assignment);

/// Checks `tree`'s top-level `version` against `expected` (a missing version means current).
void check_version(const Json& tree, int expected, const std::string& source);

template <class C>
Json to_json(const C& config) {
  return Writer::write(config);
}

/// Strictly reads `tree` into a config that starts from its defaults.
template <class C>
C from_json(const Json& tree, const std::string& source) {
  check_version(tree, C::kVersion, source);
  C config;
  Reader::read_struct(tree, source, "", config);
  return config;
}

/// Strictly reads a section of a config (no version of its own) into `C` from its defaults;
/// errors name `source` and the section's key path `path` ("model.trunk.blocks").
template <class C>
C section_from_json(const Json& tree, const std::string& source, const std::string& path) {
  C section;
  Reader::read_struct(tree, source, path, section);
  return section;
}

/// defaults <- file (if any) <- `--set` overrides, each layer strictly checked and errors
/// attributed to where the value came from.
template <class C>
C load(const std::optional<std::filesystem::path>& file,
       const std::vector<std::string>& overrides = {}) {
  C config;
  if (file) config = from_json<C>(read_json_file(*file), file->string());
  if (overrides.empty()) return config;
  Json tree = to_json(config);
  for (const auto& o : overrides) apply_override(tree, o);
  return from_json<C>(tree, "--set");
}

}  // namespace config
}  // namespace airtrack
