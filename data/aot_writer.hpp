#pragma once
// Writes an AOT `groundtruth.json` exactly as the challenge's files are:
// Python-json style, bare `NaN` for unknown ranges (nlohmann would write null), one entity per
// object per frame and one entity without `id` and `bb` for a frame without objects.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/config.hpp"
#include "data/dataset.hpp"

namespace airtrack::data {

/// `<19-digit ns timestamp><32-hex flight id>.png`.
std::string aot_img_name(std::int64_t time_ns, const std::string& flight_id);

/// The file's text. `metadata` is the top-level "metadata" object. Per flight: "metadata"
/// {data_path, fps, number_of_frames, duration (s), resolution {height, width}} and entities in
/// frame order, objects of a frame in the order given.
std::string groundtruth_text(const std::vector<Flight>& flights, const Json& metadata);

/// Writes `<root>/ImageSets/groundtruth.json` atomically and durably.
void write_groundtruth(const std::filesystem::path& root, const std::vector<Flight>& flights,
                       const Json& metadata);

}  // namespace airtrack::data
