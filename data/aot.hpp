#pragma once
// The AOT dataset reader: `<root>/ImageSets/groundtruth.json` plus
// `<root>/Images/<flight_id>/<img_name>` -> data::Dataset.
//
// A real part's groundtruth.json is hundreds of MB with about a million entities, so it is parsed
// streaming by a small hand-written pull parser (never a DOM of the whole file). The parser
// accepts what Python's json module writes and strict parsers reject: bare `NaN`, `Infinity` and
// `-Infinity`.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "data/dataset.hpp"

namespace airtrack::data {

/// How the reader and the image loader behave; a section of any config that reads data.
struct ReaderConfig {
  /// What loading a missing or unreadable frame image does: "error" throws an input Error naming
  /// flight, frame and path; "skip" counts it, logs it and hands back an empty image.
  std::string missing_images = "error";
  /// Show a progress bar while parsing a groundtruth.json (they take seconds on real parts).
  bool progress = true;

  template <class V>
  void fields(V& v) {
    v("missing_images", missing_images, config::one_of({"error", "skip"}));
    v("progress", progress);
  }
};

/// `<root>/ImageSets/groundtruth.json`.
std::filesystem::path groundtruth_path(const std::filesystem::path& root);

/// Reads one groundtruth.json (the part's folder is `root`; images are expected under
/// `<root>/Images/<flight_id>/`). Flights come in file order; frames of a flight are sorted by
/// time, one Frame per `blob.frame`, with every object of that frame. An entity without `id` and
/// `bb` makes a frame without objects. Boxes are `bb` as is: box: x_left, y_top, w, h in pixels.
/// A missing, NaN or infinite `range_distance_m` is no range (NaN).
///
/// Errors are input Errors with one line naming the file, the JSON path and the value, e.g.
/// `.../groundtruth.json: samples/abc/entities/17/bb: expected 4 numbers [x_left, y_top, w, h],
/// got 3: [1, 2, 3]`; a syntax error names line, column and byte offset. Images are not opened.
std::vector<Flight> read_groundtruth(const std::filesystem::path& json_file,
                                     const std::filesystem::path& root,
                                     const ReaderConfig& config = {});

/// Reads AOT parts (each a folder holding ImageSets/groundtruth.json) into one Dataset, flights
/// of the parts concatenated in order. A flight id that occurs in two parts is an input Error.
Dataset read_aot(const std::vector<std::filesystem::path>& roots, const ReaderConfig& config = {});
inline Dataset read_aot(const std::filesystem::path& root, const ReaderConfig& config = {}) {
  return read_aot(std::vector<std::filesystem::path>{root}, config);
}

}  // namespace airtrack::data
