#include "eval/match.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

/// The evaluator's `_extend_bounding_boxes`: area `min_area`, same centre and aspect ratio.
Box grow_to_area(const Box& b, double min_area) {
  if (b.w <= 0 || b.h <= 0) return b;
  const double w = std::sqrt(min_area * b.w / b.h);
  return Box::from_center(b.cx(), b.cy(), w, min_area / w);
}

// The evaluator grows a detection only when its area is below min_area by more than this.
constexpr double kAreaEpsilon = 1e-6;

}  // namespace

void validate(const MatchParams& params) {
  if (params.fp_iou > params.match_iou)
    config_error("match: fp_iou (" + std::to_string(params.fp_iou) +
                 ") must not exceed match_iou (" + std::to_string(params.match_iou) + ")");
}

double extended_iou(const Box& truth, const Box& detection, double min_area) {
  const double truth_area = truth.area();
  if (!(truth_area > 0 && truth_area < min_area)) return iou(truth, detection);
  const Box grown_detection =
      detection.area() < min_area - kAreaEpsilon ? grow_to_area(detection, min_area) : detection;
  return iou(grow_to_area(truth, min_area), grown_detection);
}

FrameMatch match_frame(const std::vector<Detection>& detections, const std::vector<Box>& truth,
                       const MatchParams& params) {
  const std::size_t nd = detections.size(), nt = truth.size();
  FrameMatch m;
  m.detection.assign(nd, MatchStatus::kNeither);
  m.detection_gt.assign(nd, -1);
  m.gt_detection.assign(nt, -1);

  // eIoU[d][t], row-major; every entry is needed for the false-positive test anyway.
  std::vector<double> eiou(nd * nt);
  for (std::size_t d = 0; d < nd; ++d)
    for (std::size_t t = 0; t < nt; ++t)
      eiou[d * nt + t] = extended_iou(truth[t], detections[d].box, params.min_area);

  std::vector<std::size_t> order(nd);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return detections[a].score > detections[b].score;
  });

  for (const std::size_t d : order) {
    const double* row = eiou.data() + d * nt;
    int best = -1;
    double best_iou = -1;
    for (std::size_t t = 0; t < nt; ++t)
      if (m.gt_detection[t] < 0 && row[t] >= params.match_iou && row[t] > best_iou)
        best = int(t), best_iou = row[t];
    if (best >= 0) {
      m.detection[d] = MatchStatus::kTruePositive;
      m.detection_gt[d] = best;
      m.gt_detection[best] = int(d);
    } else if (std::all_of(row, row + nt, [&](double v) { return v < params.fp_iou; })) {
      m.detection[d] = MatchStatus::kFalsePositive;
    }
  }
  return m;
}

}  // namespace airtrack::eval
