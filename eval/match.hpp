#pragma once
// Matching detections to ground truth with the AOT challenge's extended IoU (paper IV). The rule is
// the challenge evaluator's, Amazon's `airborne_metrics` package (airborne-detection-starter-kit,
// core/metrics/match_groundtruth_results.py):
// - `extend_bounding_boxes_based_on_gt_area`: only when the GROUND-TRUTH box has area in
//   (0, min_area) is anything grown. Then the truth box is grown to exactly min_area, and the
//   detection box too if its own area is under min_area (less 1e-6); a small detection against
//   a large truth is not grown.
// - `_extend_bounding_boxes`: growing keeps the centre and the aspect ratio:
//   w' = sqrt(min_area * w / h), h' = min_area / w'. Boxes with a zero side are rejected by the
//   evaluator; here they are left as they are (their IoU is 0).
// - `augment_with_iou_match`: a pair matches when eIoU >= 0.2; a detection is "no match" for a
//   truth when eIoU < 0.02, and a false positive when it is "no match" for every truth of its
//   frame (compute_airborne_metrics.py, `_calc_num_no_match_detections`). In between it is
//   neither.
// The evaluator does not assign detections to truths one-to-one; match_frame does (greedy by
// score), and a second detection on an already matched truth is then neither a true positive
// nor, having eIoU >= match_iou >= fp_iou, a false positive — as in the evaluator's FPPI.

#include <vector>

#include "core/config.hpp"
#include "core/types.hpp"

namespace airtrack::eval {

struct MatchParams {
  /// Ground-truth boxes under this area (px^2) are grown to it before the IoU (AOT: 100).
  double min_area = 100;
  /// eIoU at or above which a detection matches a truth (AOT: 0.2).
  double match_iou = 0.2;
  /// A detection whose eIoU is below this against every truth of its frame is a false positive
  /// (AOT: 0.02). Must not exceed match_iou.
  double fp_iou = 0.02;

  template <class V>
  void fields(V& v) {
    v("min_area", min_area, config::at_least(0.0));
    v("match_iou", match_iou, config::in_range(0.0, 1.0));
    v("fp_iou", fp_iou, config::in_range(0.0, 1.0));
  }
};

/// A config error when fp_iou > match_iou (the evaluator's `get_matching_params` rejects it).
void validate(const MatchParams& params);

/// The AOT extended IoU of a ground-truth box and a detection box (both box: x_left, y_top, w,
/// h, pixels). Asymmetric: whether anything is grown depends on the truth's area only (see the
/// file comment). Equals iou() when the truth's area is at least min_area.
double extended_iou(const Box& truth, const Box& detection, double min_area = 100);

enum class MatchStatus { kTruePositive, kFalsePositive, kNeither };

/// The outcome of matching one frame; indices refer to the vectors passed to match_frame.
struct FrameMatch {
  std::vector<MatchStatus> detection;  ///< per detection
  std::vector<int> detection_gt;       ///< per detection: the matched truth, or -1
  std::vector<int> gt_detection;       ///< per truth: the matching detection, or -1
};

/// Greedy one-to-one matching of one frame. Detections are taken by descending score (ties:
/// lower index first); each takes the unmatched truth of highest eIoU (ties: lower index) if
/// that eIoU >= match_iou, becoming a true positive. A detection left unmatched is a false
/// positive when its eIoU with every truth (matched or not) is < fp_iou, else neither.
///
/// Because the order is by score alone, the outcome for the detections scoring >= t is the same
/// whether or not those scoring < t are present; DetectionCounter relies on this to sweep
/// score thresholds without rematching.
FrameMatch match_frame(const std::vector<Detection>& detections, const std::vector<Box>& truth,
                       const MatchParams& params);

}  // namespace airtrack::eval
