#include "pipeline/pipeline.hpp"

#include <chrono>
#include <cmath>
#include <limits>
#include <utility>

#include "core/error.hpp"
#include "pipeline/warp.hpp"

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
      off_(params_),
      on_(params_) {
  if (!detect_) usage_error("Pipeline: no detector");
}

void Pipeline::reset() {
  prev_.release();
  off_.reset();
  on_.reset();
  times_ = {};
}

void TrackingBranch::reset() {
  tracker_.reset();
  intruder_.reset();
}

std::vector<Detection> TrackingBranch::update(double t_s, const std::vector<Detection>& dets,
                                              const cv::Matx33d& prev_to_cur, bool has_pair,
                                              std::vector<IntruderEstimate>& estimates) {
  std::vector<Detection> tracked =
      has_pair ? tracker_.update(dets, prev_to_cur) : tracker_.update({});
  estimates = intruder_.update(t_s, tracked);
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
  return finish(align(frame, t_s, continues, known_warp));
}

PairedFrame Pipeline::align(const cv::Mat& frame, double t_s, bool continues,
                            const std::optional<cv::Matx33d>& known_warp) {
  if (frame.empty() || frame.type() != CV_8UC1)
    usage_error("Pipeline: frames must be CV_8UC1 and non-empty");
  const auto t0 = Clock::now();
  PairedFrame a;
  a.frame = frame;
  a.t_s = t_s;
  a.has_pair = continues && !prev_.empty() && prev_.size() == frame.size();
  if (a.has_pair) {
    a.align_method = "identity";
    if (known_warp) {
      a.prev_to_cur = *known_warp;
      a.align_method = "given";
    } else if (aligner_) {
      const AlignResult r = aligner_->estimate(prev_, frame);
      const cv::Matx23d& m = r.affine;
      a.prev_to_cur = {m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2), 0, 0, 1};
      a.align_method = method_name(r.method);
    }
    a.warped_prev = warp_previous(prev_, a.prev_to_cur, frame.size());
    a.align_s = seconds_since(t0);
  }
  prev_ = frame;
  return a;
}

FrameOutput Pipeline::finish(PairedFrame a) {
  FrameOutput out;
  out.has_pair = a.has_pair;
  out.prev_to_cur = a.prev_to_cur;
  out.warped_prev = std::move(a.warped_prev);
  out.align_method = std::move(a.align_method);
  out.times.align = a.align_s;
  const cv::Mat& frame = a.frame;
  auto t0 = Clock::now();
  if (out.has_pair) {
    out.detections = detect_(frame, out.warped_prev);
    out.times.detect = seconds_since(t0);
  }

  if (classifier_ && out.has_pair) {
    t0 = Clock::now();
    out.classified = classifier_->filter(frame, out.warped_prev, out.detections);
    out.times.classifier = seconds_since(t0);
  }

  t0 = Clock::now();
  off_.set_frame_width(frame.cols);
  on_.set_frame_width(frame.cols);
  out.sc_off = off_.update(a.t_s, out.detections, out.prev_to_cur, out.has_pair, out.estimates_off);
  out.held_off = off_.last_held();
  if (classifier_) {
    out.sc_on = on_.update(a.t_s, out.classified, out.prev_to_cur, out.has_pair, out.estimates_on);
    out.held_on = on_.last_held();
  }
  out.times.tracking = seconds_since(t0);

  times_ += out.times;
  return out;
}

}  // namespace airtrack::pipeline
