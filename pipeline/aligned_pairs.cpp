#include "pipeline/aligned_pairs.hpp"

#include <filesystem>

#include "core/error.hpp"
#include "data/sidecar.hpp"
#include "models/input.hpp"
#include "pipeline/warp.hpp"

namespace airtrack::pipeline {

AlignedPairs::AlignedPairs(const data::Dataset& dataset, const data::ReaderConfig& reader,
                           int cache_mb, int max_frame_gap, const DetectAlignConfig& alignment,
                           const Aligner* aligner)
    : frames_(dataset, reader, cache_mb), alignment_(alignment), aligner_(aligner) {
  data::SequenceParams seq;
  seq.max_frame_gap = max_frame_gap;
  pairs_ = data::index_pairs(dataset, {}, seq);
  for (std::size_t p = 0; p < pairs_.size(); ++p)
    pair_of_frame_[{pairs_[p].flight, pairs_[p].cur}] = int(p);
  if ((alignment.mode == "lk" || alignment.mode == "flownet") && !aligner)
    runtime_error("AlignedPairs: alignment mode " + alignment.mode + " needs an aligner");
  if (alignment.mode == "truth") load_truth();
}

int AlignedPairs::pair_of(int flight, int frame) const {
  const auto it = pair_of_frame_.find({flight, frame});
  return it == pair_of_frame_.end() ? -1 : it->second;
}

std::pair<cv::Mat, cv::Mat> AlignedPairs::images(int p) {
  const data::FramePair& fp = pairs_[std::size_t(p)];
  cv::Mat cur = frames_.load(fp.flight, fp.cur), prev = frames_.load(fp.flight, fp.prev);
  if (cur.empty() || prev.empty()) return {};
  return {cur, prev};
}

cv::Matx33d AlignedPairs::homography(int p, const cv::Mat& prev, const cv::Mat& cur) {
  const std::string& mode = alignment_.mode;
  if (mode == "none") return cv::Matx33d::eye();
  if (mode == "truth") return truth_homography(pairs_[std::size_t(p)]);
  {
    std::lock_guard<std::mutex> lock(warp_mutex_);
    const auto it = warps_.find(p);
    if (it != warps_.end()) return it->second;
  }
  const cv::Matx23d a = aligner_->estimate(prev, cur).affine;
  const cv::Matx33d h(a(0, 0), a(0, 1), a(0, 2), a(1, 0), a(1, 1), a(1, 2), 0, 0, 1);
  std::lock_guard<std::mutex> lock(warp_mutex_);
  warps_.emplace(p, h);
  return h;
}

AlignedFrame AlignedPairs::full(int p) {
  const auto [cur, prev] = images(p);
  AlignedFrame f;
  if (cur.empty()) return f;
  f.cur = cur;
  f.flight = pairs_[std::size_t(p)].flight;
  f.prev_to_cur = homography(p, prev, cur);
  f.warped = warp_previous(prev, f.prev_to_cur, cur.size());
  return f;
}

/// The product of the sidecar's per-frame homographies from frame prev to frame cur.
cv::Matx33d AlignedPairs::truth_homography(const data::FramePair& fp) const {
  const data::Flight& f = dataset().flights[std::size_t(fp.flight)];
  const auto& by_index = truth_.at(fp.flight);
  cv::Matx33d h = cv::Matx33d::eye();
  for (int i = f.frames[std::size_t(fp.prev)].index + 1; i <= f.frames[std::size_t(fp.cur)].index;
       ++i) {
    const auto it = by_index.find(i);
    if (it == by_index.end())
      input_error(data::sidecar_path(f).string() + ": no homography for frame " +
                  std::to_string(i));
    h = it->second * h;
  }
  return h;
}

void AlignedPairs::load_truth() {
  for (std::size_t fi = 0; fi < dataset().flights.size(); ++fi) {
    const data::Flight& f = dataset().flights[fi];
    const std::optional<data::FlightTruth> truth = data::read_flight_truth(f);
    if (!truth)
      config_error("alignment.mode: \"truth\" needs the generator's sidecar " +
                   data::sidecar_path(f).string() +
                   " (missing); use \"lk\" or \"flownet\" on AOT data");
    auto& by_index = truth_[int(fi)];
    for (const data::FrameTruth& ft : truth->frames) by_index[ft.frame] = ft.homography;
  }
}

std::vector<int> evenly_spaced(std::size_t total, std::size_t n) {
  std::vector<int> out;
  for (std::size_t i = 0; i < n; ++i)
    out.push_back(int(std::int64_t(i) * std::int64_t(total) / std::int64_t(n)));
  return out;
}

void detect_full_frames(AlignedPairs& pairs, const std::vector<int>& which,
                        const std::function<std::vector<Detection>(const torch::Tensor&)>& detect,
                        const std::function<void(const AlignedFrame&, const std::vector<Detection>&,
                                                 const std::vector<data::Object>&)>& each) {
  for (const int p : which) {
    const AlignedFrame f = pairs.full(p);
    if (f.cur.empty()) continue;
    const std::vector<Detection> dets = detect(models::pair_tensor({{f.cur, f.warped}}));
    const data::FramePair& fp = pairs.pairs()[std::size_t(p)];
    each(f, dets, pairs.frame(fp.flight, fp.cur).objects);
  }
}

}  // namespace airtrack::pipeline
