#include "export/manifest.hpp"

#include <set>

#include "core/error.hpp"

namespace airtrack::exporter {
namespace {

/// Reads one entry; `at` is "<file>: models/<i>".
class EntryReader {
 public:
  EntryReader(const Json& e, std::string at) : e_(e), at_(std::move(at)) {}

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    input_error(at_ + "/" + field + ": " + what);
  }
  const Json* get(const std::string& field) const {
    auto it = e_.find(field);
    return it == e_.end() ? nullptr : &*it;
  }
  std::string string(const std::string& field, bool nullable) const {
    const Json* j = get(field);
    if (nullable && (!j || j->is_null())) return "";
    if (!j || !j->is_string() || j->get_ref<const std::string&>().empty())
      fail(field, "expected a non-empty string, got " + shown(j));
    return *j;
  }
  const Json& object(const std::string& field) const {
    const Json* j = get(field);
    if (!j || !j->is_object()) fail(field, "expected an object, got " + shown(j));
    return *j;
  }
  static std::string shown(const Json* j) { return j ? config::Reader::describe(*j) : "nothing"; }

 private:
  const Json& e_;
  std::string at_;
};

/// A path that stays inside the bundle folder: relative, no `..`, no empty or `.` parts.
bool inside_bundle(const std::string& file) {
  const std::filesystem::path p(file);
  if (p.is_absolute() || p.has_root_name() || p.has_root_directory()) return false;
  for (const auto& part : p)
    if (part == ".." || part == "." || part.empty()) return false;
  return true;
}

ManifestModel read_entry(const Json& e, const std::string& at) {
  if (!e.is_object()) input_error(at + ": expected an object, got " + config::Reader::describe(e));
  const EntryReader r(e, at);
  ManifestModel m;
  m.entry = e;
  m.name = r.string("name", false);
  m.kind = r.string("kind", false);
  if (m.kind != "detector" && m.kind != "flownet" && m.kind != "classifier")
    r.fail("kind", "expected one of detector, flownet, classifier, got " + r.shown(r.get("kind")));

  m.torchscript = r.string("torchscript", true);
  for (const char* field : {"torchscript", "onnx"}) {
    const std::string file = r.string(field, true);
    if (file.empty()) continue;
    if (!inside_bundle(file))
      r.fail(field, "expected a file inside the bundle folder, got \"" + file + "\"");
    const Json& files = r.object("files");
    auto it = files.find(file);
    if (it == files.end() || !it->is_object())
      r.fail("files/" + file, "expected an object with sha256 and bytes, got " +
                                  r.shown(it == files.end() ? nullptr : &*it));
    auto sha = it->find("sha256");
    if (sha == it->end() || !sha->is_string() || sha->get_ref<const std::string&>().size() != 64)
      r.fail("files/" + file + "/sha256",
             "expected 64 hex digits, got " + r.shown(sha == it->end() ? nullptr : &*sha));
    if (std::string(field) == "torchscript") m.sha256 = *sha;
  }

  const Json* inputs = r.get("inputs");
  if (!inputs || !inputs->is_array() || inputs->empty() || !(*inputs)[0].is_object())
    r.fail("inputs", "expected a list of inputs, got " + r.shown(inputs));
  const Json& first = (*inputs)[0];
  auto shape = first.find("shape");
  bool ok = shape != first.end() && shape->is_array() && shape->size() == 4;
  if (ok)
    for (const Json& d : *shape) ok = ok && d.is_number_integer() && d.get<std::int64_t>() > 0;
  if (!ok)
    r.fail("inputs/0/shape", "expected 4 positive integers [N, C, H, W], got " +
                                 r.shown(shape == first.end() ? nullptr : &*shape));
  m.input_shape = shape->get<std::vector<std::int64_t>>();

  m.config = r.object("config");
  const Json* t = r.get("thresholds");
  m.thresholds = t ? r.object("thresholds") : Json::object();
  for (const char* key : {"score", "confidence", "operating"}) {
    auto it = m.thresholds.find(key);
    if (it != m.thresholds.end() && !it->is_number())
      r.fail(std::string("thresholds/") + key, "expected a number, got " + r.shown(&*it));
  }
  return m;
}

}  // namespace

std::optional<double> ManifestModel::threshold(const std::string& key) const {
  auto it = thresholds.find(key);
  if (it == thresholds.end()) return std::nullopt;
  return it->get<double>();
}

const ManifestModel* Manifest::find(const std::string& name) const {
  for (const ManifestModel& m : models)
    if (m.name == name) return &m;
  return nullptr;
}

std::vector<std::string> Manifest::names() const {
  std::vector<std::string> n;
  for (const ManifestModel& m : models) n.push_back(m.name);
  return n;
}

Manifest manifest_from_json(const Json& j, const std::string& where) {
  if (!j.is_object())
    input_error(where + ": expected an object, got " + config::Reader::describe(j));
  auto models = j.find("models");
  if (models == j.end() || !models->is_array())
    input_error(where + ": models: expected a list, got " +
                (models == j.end() ? std::string("nothing") : config::Reader::describe(*models)));
  Manifest m;
  std::set<std::string> seen;
  for (std::size_t i = 0; i < models->size(); ++i) {
    const std::string at = where + ": models/" + std::to_string(i);
    m.models.push_back(read_entry((*models)[i], at));
    if (!seen.insert(m.models.back().name).second)
      input_error(at + "/name: \"" + m.models.back().name + "\" is already an earlier model's");
  }
  return m;
}

Manifest read_manifest(const std::filesystem::path& bundle_dir) {
  const auto file = bundle_dir / "manifest.json";
  if (!std::filesystem::is_regular_file(file))
    input_error(file.string() + ": no such file (not an airtrack export bundle)");
  Json j;
  try {
    j = config::read_json_file(file);
  } catch (const Error& e) {
    input_error(e.what());  // a bundle is data, not a config: exit 1
  }
  return manifest_from_json(j, file.string());
}

}  // namespace airtrack::exporter
