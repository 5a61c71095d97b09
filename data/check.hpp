#pragma once
// `airtrack data check`: what in an AOT-layout dataset would stop or silently weaken a long run,
// found before it starts. Per frame: the image exists, is a PNG whose header (IHDR) gives the
// size the groundtruth's metadata says and 8-bit grayscale, ends with its IEND chunk (a
// truncated file does not), and, in the full check, decodes; every box is finite, non-negative
// in size and inside its frame (1 px of slack for rounding). Per flight: a sidecar, when there
// is one, parses and describes the same flight (id, size, frames and their times).
//
// The cheap part (the image headers and ends only: two small reads per frame) is the preflight
// that `train`, `mine`, `track` and `eval` run on their frames before their first step.

#include <cstdint>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "data/aot.hpp"
#include "data/dataset.hpp"

namespace airtrack::data {

/// One thing wrong: the file, what is wrong, and the value that is.
struct Problem {
  std::string file;
  std::string what;
  std::string value;  ///< may be empty
};

/// "<file>: <what>[: <value>]".
std::string describe(const Problem& p);

struct CheckOptions {
  bool decode = true;    ///< decode every image (the full check); false: headers only
  bool boxes = true;     ///< check the groundtruth's boxes
  bool sidecars = true;  ///< read and compare the sidecars
  int threads = 0;       ///< 0 = all hardware threads
  bool progress = true;  ///< a progress bar over the frames
};

struct CheckReport {
  std::int64_t flights = 0, frames = 0, boxes = 0, sidecars = 0;
  double seconds = 0;
  std::vector<Problem> problems;  ///< sorted by file, then what
  bool ok() const { return problems.empty(); }
};

/// The header checks of one image file (exists, PNG signature and IHDR, 8-bit grayscale, ends
/// with its IEND chunk, and its size when `width` and `height` are > 0); empty when it passes.
std::vector<Problem> check_image_file(const std::filesystem::path& path, int width = 0,
                                      int height = 0);

/// Checks every frame and box of `dataset` (and its sidecars). Never throws for a bad file: each
/// one is a Problem.
CheckReport check_dataset(const Dataset& dataset, const CheckOptions& options = {});

/// {flights, frames, boxes, sidecars, seconds, ok, problems: [{file, what, value}]}.
Json to_json(const CheckReport& report);

/// A summary line, then one line per problem (at most `max_problems`, then how many more).
std::string format_report(const CheckReport& report, std::size_t max_problems = 50);

/// The cheap check of `dataset`'s images before a long run of `job` ("train detect", ...). Under
/// `reader.missing_images` "error": an input Error naming the first bad file, what is wrong and
/// how many more there are. Under "skip": those frames are dropped from `dataset` (pairs then
/// form around them, as around any gap), with a warning that counts them. Returns the number of
/// frames dropped.
std::int64_t preflight(Dataset& dataset, const ReaderConfig& reader, const std::string& job);

}  // namespace airtrack::data
