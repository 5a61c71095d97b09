#include "core/config.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>

namespace airtrack::config {
namespace {

// Levenshtein distance, for "did you mean" hints on misspelled keys.
std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diag = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diag = up;
    }
  }
  return row[b.size()];
}

std::string list(const std::vector<std::string>& keys) {
  std::string s;
  for (const auto& k : keys) s += (s.empty() ? "" : ", ") + k;
  return s;
}

std::string unknown_key_message(const std::string& key, const std::vector<std::string>& known) {
  std::string best;
  std::size_t best_d = 3;  // suggest only close matches
  for (const auto& k : known) {
    const std::size_t d = edit_distance(key, k);
    if (d < best_d) best_d = d, best = k;
  }
  std::string m = "unknown key";
  if (!best.empty()) m += " (did you mean '" + best + "'?)";
  return m + "; expected one of: " + list(known);
}

}  // namespace

std::string OneOf::check(const std::string& v) const {
  if (std::find(values.begin(), values.end(), v) != values.end()) return {};
  return "expected one of " + list(values);
}

Reader::Reader(const Json& object, std::string source, std::string path)
    : object_(object), source_(std::move(source)), path_(std::move(path)) {}

void Reader::finish() const {
  for (auto it = object_.begin(); it != object_.end(); ++it) {
    if (std::find(known_.begin(), known_.end(), it.key()) == known_.end())
      fail(source_, join(it.key()), unknown_key_message(it.key(), known_));
  }
}

void Reader::fail(const std::string& source, const std::string& path, const std::string& what) {
  config_error(source + ": " + (path.empty() ? "(top level)" : path) + ": " + what);
}

std::string Reader::describe(const Json& j) {
  // Invalid UTF-8 in a string is shown replaced (U+FFFD), not thrown from dump().
  std::string text = j.dump(-1, ' ', false, Json::error_handler_t::replace);
  if (text.size() > 40) text = text.substr(0, 37) + "...";
  const char* type = j.is_string()           ? "a string"
                     : j.is_boolean()        ? "a boolean"
                     : j.is_number_integer() ? "an integer"
                     : j.is_number()         ? "a number"
                     : j.is_array()          ? "a list"
                     : j.is_object()         ? "an object"
                                             : "null";
  return text + " (" + type + ")";
}

Json read_json_file(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) config_error(path.string() + ": cannot open config file");
  try {
    return Json::parse(in, nullptr, true, /*ignore_comments=*/true);
  } catch (const Json::exception& e) {
    // nlohmann's message reads "[json.exception.parse_error.101] parse error at line 3, ..."
    // (or out_of_range.406 for a number like 1e999).
    std::string what = e.what();
    const auto pos = what.find("] ");
    config_error(path.string() + ": " + (pos == std::string::npos ? what : what.substr(pos + 2)));
  }
}

void apply_override(Json& tree, const std::string& assignment) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    usage_error("--set " + assignment + ": expected key.path=value");
  const std::string path = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);

  Json* node = &tree;
  std::string walked;
  std::size_t start = 0;
  while (true) {
    const auto dot = path.find('.', start);
    const std::string key = path.substr(start, dot == std::string::npos ? dot : dot - start);
    walked += (walked.empty() ? "" : ".") + key;
    if (!node->is_object()) config_error("--set " + path + ": " + walked + " is not a section");
    auto it = node->find(key);
    if (it == node->end()) {
      std::vector<std::string> known;
      for (auto k = node->begin(); k != node->end(); ++k) known.push_back(k.key());
      config_error("--set " + path + ": " + walked + ": " + unknown_key_message(key, known));
    }
    node = &*it;
    if (dot == std::string::npos) break;
    start = dot + 1;
  }
  Json value;
  try {
    value = Json::parse(text);
  } catch (const Json::exception&) {
    value = text;  // a bare word is a string
  }
  *node = std::move(value);
}

void check_version(const Json& tree, int expected, const std::string& source) {
  if (!tree.is_object())
    Reader::fail(source, "", "expected an object, got " + Reader::describe(tree));
  auto it = tree.find("version");
  if (it == tree.end()) return;
  if (!it->is_number_integer() || it->get<std::int64_t>() != expected)
    Reader::fail(source, "version",
                 "this build reads config version " + std::to_string(expected) + ", got " +
                     Reader::describe(*it));
}

}  // namespace airtrack::config

namespace airtrack {

Json number_or_null(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

}  // namespace airtrack
