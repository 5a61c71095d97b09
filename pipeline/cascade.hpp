#pragma once
// The cascaded detector of paper section III-B / IV-B: the primary detector runs on the full
// aligned frame pair, crop_size x crop_size crops (512 in the paper) around its top K = 4 heatmap
// peaks form the batch of the heavier secondary detector, and the secondary's detections, mapped
// back to the frame and merged across overlapping crops, are the output.
//
// Coordinates: frame pixels, box x_left, y_top, w, h (core/types.hpp); a crop is a cv::Rect in
// frame pixels whose origin is added to its detections.

#include <vector>

#include <c10/core/Device.h>
#include <torch/types.h>
#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"
#include "models/decode.hpp"
#include "models/detector.hpp"
#include "models/inference.hpp"

namespace airtrack::pipeline {

struct CascadeOptions {
  int crop_size = 512;                     ///< side of the secondary's square crops, px
  int top_k = 4;                           ///< primary peaks that get a crop
  double primary_threshold = 0.05;         ///< minimum primary heatmap probability for a crop
  models::DecodeOptions secondary_decode;  ///< decoding of each crop's maps
  double merge_iou = 0.5;  ///< detections from overlapping crops with IoU >= this are one

  template <class V>
  void fields(V& v) {
    v("crop_size", crop_size, config::in_range(8, 16384));
    v("top_k", top_k, config::in_range(1, 1024));
    v("primary_threshold", primary_threshold, config::in_range(0.0, 1.0));
    v("secondary_decode", secondary_decode);
    v("merge_iou", merge_iou, config::in_range(0.0, 1.0));
  }
};

/// The crop_size x crop_size crop centred on `centre` (frame px; origin = round(centre -
/// crop_size / 2)), shifted to lie inside `frame` in each dimension where the frame is at least
/// crop_size long. Where the frame is shorter, the crop starts at 0 and runs past the frame's
/// far edge; the secondary sees zeros there.
cv::Rect cascade_crop(cv::Point2d centre, cv::Size frame, int crop_size);

/// Detections of crop k (crop px) moved to frame px by `crops[k]`'s origin; those whose centre
/// falls outside `frame` ([0, width) x [0, height)) dropped; then greedy merging by descending
/// score: a detection is kept unless its IoU with a kept one is >= merge_iou. Returns the kept
/// detections by descending score.
std::vector<Detection> map_crop_detections(const std::vector<std::vector<Detection>>& per_crop,
                                           const std::vector<cv::Rect>& crops, cv::Size frame,
                                           double merge_iou);

class CascadeDetector {
 public:
  /// Both networks (any presets) are prepared for `inference` (device, memory format, eval
  /// mode) and run in its precision; their maps are decoded in fp32.
  CascadeDetector(models::Detector primary, models::Detector secondary, CascadeOptions options = {},
                  const models::Inference& inference = {});

  /// `input`: [1, 2, H, W] float in [0, 1] (I_t, I_{t-1} warped onto I_t), any device; moved to
  /// the networks' device. Detections in frame px, by descending secondary score; empty when no
  /// primary peak reaches primary_threshold. Track offsets are px, range in metres
  /// (models/decode.hpp).
  std::vector<Detection> detect(const torch::Tensor& input);

  /// The crops `detect` cuts for the primary's output on one frame of size `frame` (image 0 of
  /// `primary_out`): one per peak among the top_k over primary_threshold, centred on the decoded
  /// centre (peak cell + offset), by descending peak score.
  std::vector<cv::Rect> crops_for(const models::DetectorOutput& primary_out, cv::Size frame) const;

  const CascadeOptions& options() const { return options_; }

 private:
  models::Detector primary_, secondary_;
  CascadeOptions options_;
  models::Inference inference_;
};

}  // namespace airtrack::pipeline
