// The export bundle manifest reader (export/manifest.cpp). Invariants of a manifest that reads:
// names are unique, every file it names stays inside the bundle folder, every model has a
// 4-dimensional positive input shape.
#include <set>

#include "export/manifest.hpp"
#include "fuzz/harness.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace airtrack;
  const auto file = fuzz::write_input("bundle/manifest.json", data, size);
  fuzz::expect_clean([&] {
    const exporter::Manifest m = exporter::read_manifest(file.parent_path());
    std::set<std::string> names;
    for (const exporter::ManifestModel& e : m.models) {
      if (!names.insert(e.name).second) fuzz::broken("a model name twice");
      if (e.input_shape.size() != 4) fuzz::broken("an input shape that is not 4-d");
      for (std::int64_t d : e.input_shape)
        if (d <= 0) fuzz::broken("an input dimension <= 0");
      const std::filesystem::path ts(e.torchscript);
      if (ts.is_absolute()) fuzz::broken("a torchscript path outside the bundle");
      for (const auto& part : ts)
        if (part == "..") fuzz::broken("a torchscript path outside the bundle");
      if (!e.config.is_object()) fuzz::broken("a config that is not an object");
    }
  });
  return 0;
}
