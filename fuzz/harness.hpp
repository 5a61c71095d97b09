#pragma once
// What every fuzz target shares: the input written to a file under a per-process scratch folder
// (the parsers read files, as users hand them files), and the rule for what counts as a finding.
//
// The rule: a parser may reject an input only with an airtrack::Error (a one-line message naming
// the file and the field, exit 1 or 2). Any other exception escaping it (a JSON type error, a
// std::out_of_range, a bad_alloc), a sanitizer report or a broken round trip is a finding:
// libFuzzer stops and saves the input.

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <spdlog/spdlog.h>

#include "core/config.hpp"
#include "core/error.hpp"

namespace airtrack::fuzz {

/// `<tmp>/airtrack-fuzz-<pid>/`, made once.
inline const std::filesystem::path& scratch() {
  static const std::filesystem::path dir = [] {
    auto d =
        std::filesystem::temp_directory_path() / ("airtrack-fuzz-" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

/// Writes `size` bytes to `scratch()/relative` (its folders made) and returns the path.
inline std::filesystem::path write_input(const std::string& relative, const std::uint8_t* data,
                                         std::size_t size) {
  const auto path = scratch() / relative;
  std::filesystem::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), std::streamsize(size));
  return path;
}

/// A tree as text, for round-trip comparisons (NaN != NaN as numbers; both print as null).
inline std::string text(const airtrack::Json& j) {
  return j.dump(-1, ' ', false, airtrack::Json::error_handler_t::replace);
}

/// A broken invariant: print it and abort (libFuzzer saves the input).
[[noreturn]] inline void broken(const char* what) {
  std::fprintf(stderr, "fuzz invariant broken: %s\n", what);
  std::abort();
}

/// Runs `parse`; an airtrack::Error is an accepted rejection, anything else escapes.
template <class F>
void expect_clean(F&& parse) {
  try {
    parse();
  } catch (const airtrack::Error&) {
  }
}

}  // namespace airtrack::fuzz

/// Warnings (a truncated bank tail, an entity without a box) are expected on almost every input;
/// printing them would cost most of the time.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  spdlog::set_level(spdlog::level::off);
  return 0;
}
