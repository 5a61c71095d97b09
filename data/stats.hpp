#pragma once
// What is in a dataset: counts per class and horizon, range and box-area histograms, frames
// without objects (`airtrack data stats`), and a contact sheet of sample frames for a person to
// check the boxes by eye.

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "data/dataset.hpp"
#include "data/image.hpp"

namespace airtrack::data {

/// Counts of values in bins [edges[i], edges[i+1]); the last bin is open-ended, and values below
/// edges[0] count in the first bin.
struct Histogram {
  std::string unit;
  std::vector<double> edges;  ///< lower bin edges, ascending
  std::vector<std::int64_t> counts;

  Histogram() = default;
  Histogram(std::string unit, std::vector<double> edges);
  void add(double value);
  std::int64_t total() const;
};

struct DatasetStats {
  std::int64_t flights = 0, frames = 0, frames_without_objects = 0, objects = 0;
  std::array<std::int64_t, kNumObjectClasses> objects_by_class{};  ///< by ObjectClass
  std::int64_t objects_with_range = 0;
  std::int64_t above_horizon = 0, below_horizon = 0, unclear_horizon = 0;
  /// Objects with a range, in metres (the paper: 600-2000 m for the 25-75 percentiles).
  Histogram range_m;
  /// Box areas w * h in square pixels, every object (the paper: 4 to 1000 px^2).
  Histogram box_area_px;
};

DatasetStats compute_stats(const Dataset& dataset);

/// The keys flights, frames, frames_without_objects, objects, objects_by_class (class name ->
/// count, every class), objects_with_range, above_horizon, below_horizon, unclear_horizon,
/// range_histogram and box_area_histogram (`{"unit", "bins": [{"from", "to", "count"}]}`, `to`
/// null for the open last bin).
Json stats_to_json(const DatasetStats& stats);

/// A readable multi-line table of the same figures, with shares and histogram bars.
std::string format_stats(const DatasetStats& stats);

struct PreviewParams {
  int frames = 6;         ///< sample frames, one row each; frames with objects first
  int thumb_width = 640;  ///< width of each downscaled frame, pixels
  int crop = 24;          ///< side of the zoomed crop around an object, source pixels
  int zoom = 8;           ///< nearest-neighbour upscaling of the crops
  int max_objects = 4;    ///< crops per row; more are counted in the row label
};

/// The contact sheet, BGR 8-bit: per row a downscaled frame with its boxes drawn (enlarged to at
/// least a few pixels so tiny aircraft show) and a `crop * zoom` square crop of each object,
/// labelled with id and range. Frames are spread evenly over the dataset, deterministically.
/// Images go through `loader`, so a missing one is an error or a placeholder per its policy.
cv::Mat render_preview(const Dataset& dataset, ImageLoader& loader,
                       const PreviewParams& params = {});

/// `render_preview` written as PNG, atomically.
void write_preview(const std::filesystem::path& png, const Dataset& dataset, ImageLoader& loader,
                   const PreviewParams& params = {});

}  // namespace airtrack::data
