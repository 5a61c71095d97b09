#include "pipeline/pipeline.hpp"

#include <chrono>
#include <cmath>
#include <limits>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"

namespace airtrack::pipeline {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

StageTimes& StageTimes::operator+=(const StageTimes& o) {
  decode += o.decode;
  align += o.align;
  detect += o.detect;
  classifier += o.classifier;
  tracking += o.tracking;
  return *this;
}

Pipeline::Pipeline(PipelineParams params, DetectFn detect, const Aligner* aligner,
                   SecondaryFilter* classifier)
    : params_(std::move(params)),
      detect_(std::move(detect)),
      aligner_(aligner),
      classifier_(classifier),
      tracker_off_(params_.tracker),
      tracker_on_(params_.tracker),
      intruder_off_(params_.intruder),
      intruder_on_(params_.intruder) {
  if (!detect_) usage_error("Pipeline: no detector");
}

void Pipeline::reset() {
  prev_.release();
  tracker_off_.reset();
  tracker_on_.reset();
  intruder_off_.reset();
  intruder_on_.reset();
  times_ = {};
}

std::vector<Detection> Pipeline::track(OffsetTracker& tracker, IntruderState& state, double t_s,
                                       const std::vector<Detection>& dets,
                                       const cv::Matx33d& prev_to_cur, bool has_pair,
                                       std::vector<IntruderEstimate>& estimates) {
  std::vector<Detection> tracked =
      has_pair ? tracker.update(dets, prev_to_cur) : tracker.update({});
  estimates = state.update(t_s, tracked);
  std::size_t e = 0;
  for (Detection& d : tracked) {
    if (d.track_id < 0) continue;
    const IntruderEstimate& est = estimates[e++];
    d.range_m = est.range_m;
    d.angular_rate_deg_s =
        est.updates >= 2 ? float(est.angular_rate_deg_s) : std::numeric_limits<float>::quiet_NaN();
  }
  return tracked;
}

FrameOutput Pipeline::process(const cv::Mat& frame, double t_s, bool continues,
                              const std::optional<cv::Matx33d>& known_warp) {
  if (frame.empty() || frame.type() != CV_8UC1)
    usage_error("Pipeline: frames must be CV_8UC1 and non-empty");
  FrameOutput out;
  out.has_pair = continues && !prev_.empty() && prev_.size() == frame.size();
  auto t0 = Clock::now();
  if (out.has_pair) {
    if (known_warp) {
      out.prev_to_cur = *known_warp;
    } else if (aligner_) {
      const cv::Matx23d a = aligner_->estimate(prev_, frame).affine;
      out.prev_to_cur = {a(0, 0), a(0, 1), a(0, 2), a(1, 0), a(1, 1), a(1, 2), 0, 0, 1};
    }
    cv::warpPerspective(prev_, out.warped_prev, out.prev_to_cur, frame.size(), cv::INTER_LINEAR,
                        cv::BORDER_CONSTANT, 0);
    out.times.align = seconds_since(t0);

    t0 = Clock::now();
    out.detections = detect_(frame, out.warped_prev);
    out.times.detect = seconds_since(t0);
  }

  std::vector<Detection> kept;
  if (classifier_ && out.has_pair) {
    t0 = Clock::now();
    kept = classifier_->filter(frame, out.warped_prev, out.detections);
    out.times.classifier = seconds_since(t0);
  }

  t0 = Clock::now();
  out.sc_off = track(tracker_off_, intruder_off_, t_s, out.detections, out.prev_to_cur,
                     out.has_pair, out.estimates_off);
  if (classifier_)
    out.sc_on = track(tracker_on_, intruder_on_, t_s, kept, out.prev_to_cur, out.has_pair,
                      out.estimates_on);
  out.times.tracking = seconds_since(t0);

  prev_ = frame;
  times_ += out.times;
  return out;
}

}  // namespace airtrack::pipeline
