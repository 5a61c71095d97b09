// The config parser with `--set` overrides (core/config.hpp), through the largest config that
// needs no LibTorch: the generator's. The input is the config file, then `--set` assignments,
// each after a NUL byte. Invariant: a config that loads writes out (to_json) a tree that reads
// back to the same tree, as a resolved config next to an output must.
#include <cstring>
#include <vector>

#include "data/synth/generator.hpp"
#include "fuzz/harness.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace airtrack;
  const char* text = reinterpret_cast<const char*>(data);
  const char* end = text + size;
  const char* nul = static_cast<const char*>(std::memchr(text, '\0', size));
  const std::size_t file_size = nul ? std::size_t(nul - text) : size;
  std::vector<std::string> overrides;
  for (const char* p = nul ? nul + 1 : end; p < end;) {
    const char* q = static_cast<const char*>(std::memchr(p, '\0', std::size_t(end - p)));
    if (!q) q = end;
    overrides.emplace_back(p, q);
    p = q + 1;
  }
  const auto file = fuzz::write_input("generate.json", data, file_size);
  fuzz::expect_clean([&] {
    const auto config = config::load<data::synth::GenerateConfig>(file, overrides);
    const Json tree = config::to_json(config);
    const auto again = config::from_json<data::synth::GenerateConfig>(tree, "round trip");
    if (fuzz::text(config::to_json(again)) != fuzz::text(tree))
      fuzz::broken("a resolved config does not read back");
  });
  return 0;
}
