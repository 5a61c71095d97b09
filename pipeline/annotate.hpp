#pragma once
// Annotated frames of the chain, like the paper's Fig. 1: the frame (scaled), a box and id per
// tracked intruder (aircraft are a few pixels wide, so each box is drawn at least
// `min_box_px` wide around its centre), the ground-truth boxes, a zoomed crop of each intruder
// along the top edge joined to it by a line, and an info box with range, angular rate and
// tCPA per track.

#include <vector>

#include <opencv2/core.hpp>

#include "core/config.hpp"
#include "core/types.hpp"
#include "pipeline/intruder_state.hpp"

namespace airtrack::pipeline {

struct AnnotateParams {
  int every = 0;          ///< annotate every this many frames of a flight; 0 = off
  int max_frames = 300;   ///< per flight, at most this many annotated frames
  double scale = 0.5;     ///< output size / frame size
  int zoom_px = 40;       ///< side of the crop around an intruder, frame px
  int zoom_size = 160;    ///< side of its inset, output px
  int max_insets = 4;     ///< highest-scoring tracks get an inset
  bool truth = true;      ///< draw the ground-truth boxes
  bool video = true;      ///< also an MJPG .avi per flight of the annotated frames
  double video_fps = 10;  ///< frames per second of the video
  int jpeg_quality = 90;

  template <class V>
  void fields(V& v) {
    v("every", every, config::in_range(0, 1000000));
    v("max_frames", max_frames, config::in_range(1, 10000000));
    v("scale", scale, config::in_range(0.05, 4.0));
    v("zoom_px", zoom_px, config::in_range(4, 4096));
    v("zoom_size", zoom_size, config::in_range(16, 4096));
    v("max_insets", max_insets, config::in_range(0, 64));
    v("truth", truth);
    v("video", video);
    v("video_fps", video_fps, config::in_range(0.1, 1000.0));
    v("jpeg_quality", jpeg_quality, config::in_range(1, 100));
  }
};

/// The annotated frame, BGR, of size round(frame size x scale). `frame`: CV_8UC1 (or BGR);
/// `tracked`: detections in frame px (those with track_id < 0 are drawn grey, without an id);
/// `estimates`: the intruder state of each tracked one (matched by track_id; may be empty);
/// `truth`: ground-truth boxes (frame px); `caption`: a line at the bottom (flight, time).
cv::Mat annotate_frame(const cv::Mat& frame, const std::vector<Detection>& tracked,
                       const std::vector<IntruderEstimate>& estimates,
                       const std::vector<Box>& truth, const std::string& caption,
                       const AnnotateParams& params);

}  // namespace airtrack::pipeline
