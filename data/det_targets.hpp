#pragma once
// Detector training targets for one crop (paper III-B), in the
// CenterNet / CenterTrack form: a Gaussian centre heatmap at output stride 8 and, per object
// slot, the heatmap index with size, sub-cell offset, track offset and log range to regress
// there. Plain OpenCV and std; the integrator stacks the slots of a batch into tensors.
//
// Conventions (the decoder inverts exactly these; all target values are in OUTPUT CELLS):
// - Input pixels are continuous: pixel (i, j) covers [j, j + 1) x [i, i + 1); a box is
//   x_left, y_top, w, h; its centre c = (x + w / 2, y + h / 2).
// - cell = floor(c / stride); offset = c / stride - cell, in [0, 1) per axis;
//   index = cell.y * W8 + cell.x with W8 = ceil(W / stride).
// - size = (max(w, min_box_px), max(h, min_box_px)) / stride: boxes under the minimum box are
//   regressed, and rendered, as the minimum box (paper III-B: "a minimum box size of 3x3 is used
//   for center rendering").
// - track = (prev_centre - c) / stride: previous centre minus current (CenterTrack), in this
//   crop's aligned frame.
// - log_range = log(range_m), metres.

#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"

namespace airtrack::data {

/// CenterNet's Gaussian radius for a box of `height` x `width` (any unit; the result is in the
/// same unit): the smallest of the three corner-displacement radii at which a box shifted by
/// the radius still has IoU >= min_overlap with the original. This is the variant CenterNet
/// (and CenterTrack) ship, `r = (b + sqrt(b^2 - 4ac)) / 2` in all three cases, not the
/// textbook quadratic root `/ (2a)`; it is what the published models were trained with.
double gaussian_radius(double height, double width, double min_overlap = 0.7);

/// Renders a Gaussian of radius `radius` (diameter 2r + 1, sigma = (2r + 1) / 6, value exactly
/// 1 at `centre`) into `heatmap` (CV_32FC1, [rows, cols], pixel (x, y) = (col, row)) by the
/// element-wise max with what is there; the part outside the map is clipped. A negative radius
/// draws nothing.
void draw_gaussian(cv::Mat& heatmap, cv::Point centre, int radius);

/// The same with a radius per axis (TTFNet's elliptical Gaussian): sigma_x = (2 rx + 1) / 6 over
/// columns centre.x +- rx, sigma_y = (2 ry + 1) / 6 over rows centre.y +- ry. rx == ry is the
/// round one above; a negative radius draws nothing.
void draw_gaussian(cv::Mat& heatmap, cv::Point centre, int radius_x, int radius_y);

struct TargetParams {
  int stride = 8;            ///< output stride of the heatmap, px
  double min_overlap = 0.7;  ///< IoU of gaussian_radius
  double min_box_px = 3;     ///< boxes narrower / shorter are rendered and regressed as this
  /// Gaussian radius floor, cells. 0 = CenterNet's (a 3x3 px box at stride 8 gets radius 0, a
  /// single-cell peak); 1 renders every object at least 3x3 cells, the other reading of the
  /// paper's "minimum box size of 3x3 ... for center rendering".
  int min_radius = 0;
  /// The peak's shape: "round" (CenterNet, CenterTrack: one radius, gaussian_radius of the box,
  /// set by its shorter side) or "elliptical" (TTFNet: radius floor(alpha * w / 2) across and
  /// floor(alpha * h / 2) down, in cells, each at least min_radius). With "round" all but the
  /// centre cell of a near aircraft are focal-loss negatives; "elliptical" did not raise the
  /// scores of big aircraft on val, though (README, `targets.shape`).
  std::string shape = "round";
  double alpha = 0.54;   ///< the elliptical radius' share of the box (TTFNet's 0.54)
  int max_objects = 32;  ///< regression slots per crop

  template <class V>
  void fields(V& v) {
    v("stride", stride, config::in_range(1, 64));
    v("min_overlap", min_overlap, config::in_range(0.01, 0.99));
    v("min_box_px", min_box_px, config::in_range(0.0, 1000.0));
    v("min_radius", min_radius, config::in_range(0, 64));
    v("shape", shape, config::one_of({"round", "elliptical"}));
    v("alpha", alpha, config::in_range(0.01, 4.0));
    v("max_objects", max_objects, config::in_range(1, 4096));
  }
};

/// One ground-truth object in crop coordinates.
struct TargetObject {
  Box box;  ///< crop pixels: x_left, y_top, w, h
  /// The same object's centre in the previous frame, already mapped into this crop's (aligned)
  /// pixels; nullopt when it is not in the previous frame.
  std::optional<cv::Point2d> prev_centre;
  float range_m = std::numeric_limits<float>::quiet_NaN();  ///< metres; NaN when unknown
};

/// Targets of one crop. Slot k < count holds the k-th rendered object; slots >= count are zero
/// with zero masks.
struct DetTargets {
  cv::Mat heatmap;  ///< CV_32FC1 [ceil(H / stride), ceil(W / stride)], 1 at object centres
  int count = 0;    ///< slots filled, <= max_objects
  std::vector<std::int64_t> index;  ///< [max_objects]: cell.y * W8 + cell.x
  std::vector<float> size;          ///< [max_objects * 2]: (w, h) per slot, cells, min box applied
  std::vector<float> offset;        ///< [max_objects * 2]: (x, y) per slot, c / stride - cell
  std::vector<float> track;         ///< [max_objects * 2]: (x, y) per slot, (prev - c) / stride
  std::vector<float> log_range;     ///< [max_objects]: log(range_m), 0 when unmasked
  std::vector<std::uint8_t> reg_mask;    ///< [max_objects]: 1 for slots < count
  std::vector<std::uint8_t> track_mask;  ///< [max_objects]: 1 where prev_centre was given
  std::vector<std::uint8_t> range_mask;  ///< [max_objects]: 1 where range_m is finite and > 0
};

/// Renders the targets of one crop of `crop_size` (W x H input px). Objects are taken in order;
/// one whose centre lies outside [0, W) x [0, H) is skipped. Objects past `max_objects` still
/// get their Gaussian in the heatmap (so the focal loss does not push their centres down as
/// negatives) but no regression slot.
DetTargets render_targets(const std::vector<TargetObject>& objects, cv::Size crop_size,
                          const TargetParams& params);

}  // namespace airtrack::data
