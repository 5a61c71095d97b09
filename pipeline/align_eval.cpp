#include "pipeline/align_eval.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <vector>

#include "core/progress.hpp"
#include "data/image.hpp"
#include "data/sidecar.hpp"
#include "data/split.hpp"

namespace airtrack::pipeline {

namespace {

struct Accumulator {
  std::vector<double> errors;
  double ms = 0;
  std::int64_t failed = 0;

  AlignMethodStats stats() const {
    AlignMethodStats s;
    s.pairs = std::int64_t(errors.size());
    s.failed = failed;
    if (errors.empty()) return s;
    std::vector<double> v = errors;
    std::sort(v.begin(), v.end());
    const std::size_t n = v.size();
    s.median_corner_error_px = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    // Nearest-rank 95th percentile.
    s.p95_corner_error_px = v[std::size_t(std::ceil(0.95 * double(n))) - 1];
    double sum = 0;
    for (double e : v) sum += e;
    s.mean_corner_error_px = sum / double(n);
    s.ms_per_pair = ms / double(n);
    return s;
  }
};

double crop_corner_error(const cv::Matx23d& a, const cv::Matx33d& h, const cv::Rect& crop) {
  // corner_error works in region pixels: express both in the crop's frame.
  const cv::Matx33d hr = data::homography_in_region(h, crop.tl());
  const cv::Matx33d ar = data::homography_in_region(data::to_homography(a), crop.tl());
  return data::corner_error(cv::Matx23d(ar(0, 0), ar(0, 1), ar(0, 2), ar(1, 0), ar(1, 1), ar(1, 2)),
                            hr, crop.size());
}

Json stats_json(const AlignMethodStats& s) {
  Json j = Json::object();
  j["median_corner_error_px"] = s.median_corner_error_px;
  j["p95_corner_error_px"] = s.p95_corner_error_px;
  j["mean_corner_error_px"] = s.mean_corner_error_px;
  j["ms_per_pair"] = s.ms_per_pair;
  j["pairs"] = s.pairs;
  j["failed"] = s.failed;
  return j;
}

}  // namespace

AlignEvalResult evaluate_alignment(const data::Dataset& dataset, const Aligner& aligner,
                                   int max_pairs, bool progress) {
  std::vector<data::FramePair> pairs = data::index_pairs(dataset);
  if (max_pairs > 0 && int(pairs.size()) > max_pairs) {
    std::vector<data::FramePair> picked;
    for (int k = 0; k < max_pairs; ++k)
      picked.push_back(pairs[std::size_t(double(k) * double(pairs.size()) / max_pairs)]);
    pairs = std::move(picked);
  }
  std::map<int, std::optional<data::FlightTruth>> truths;
  data::ImageLoader loader;
  Accumulator fn, lk, id;
  AlignEvalResult r;
  const bool has_net = aligner.has_net();
  std::unique_ptr<Progress> bar;
  if (progress) bar = std::make_unique<Progress>("eval align", std::int64_t(pairs.size()), "pairs");
  using Clock = std::chrono::steady_clock;
  auto ms_since = [](Clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  };
  for (const data::FramePair& p : pairs) {
    if (bar) bar->advance();
    const data::Flight& fl = dataset.flights[p.flight];
    if (!truths.count(p.flight)) truths[p.flight] = data::read_flight_truth(fl);
    const auto& truth = truths[p.flight];
    const int cur_index = fl.frames[p.cur].index;
    const data::FrameTruth* ft = nullptr;
    if (truth && cur_index - fl.frames[p.prev].index == 1)
      for (const data::FrameTruth& f : truth->frames)
        if (f.frame == cur_index) ft = &f;
    if (!ft) {
      ++r.pairs_without_truth;
      continue;
    }
    const cv::Mat prev = loader.load(fl, fl.frames[p.prev]),
                  cur = loader.load(fl, fl.frames[p.cur]);
    const cv::Rect crop = data::alignment_crop(prev.cols, prev.rows);
    const cv::Matx23d identity(1, 0, 0, 0, 1, 0);
    if (has_net) {
      const auto t0 = Clock::now();
      const std::optional<cv::Matx23d> a = aligner.flownet_affine(prev, cur);
      fn.ms += ms_since(t0);
      if (!a) ++fn.failed;
      fn.errors.push_back(crop_corner_error(a ? *a : identity, ft->homography, crop));
    }
    {
      const auto t0 = Clock::now();
      const std::optional<cv::Matx23d> a = aligner.lk_affine(prev, cur);
      lk.ms += ms_since(t0);
      if (!a) ++lk.failed;
      lk.errors.push_back(crop_corner_error(a ? *a : identity, ft->homography, crop));
    }
    id.errors.push_back(crop_corner_error(identity, ft->homography, crop));
  }
  if (bar) bar->finish();
  r.flownet = fn.stats();
  r.lk = lk.stats();
  r.identity = id.stats();
  return r;
}

Json to_json(const AlignEvalResult& r) {
  Json j = Json::object();
  j["flownet"] = stats_json(r.flownet);
  j["lk"] = stats_json(r.lk);
  j["identity"] = stats_json(r.identity);
  j["pairs_without_truth"] = r.pairs_without_truth;
  return j;
}

std::string format_table(const AlignEvalResult& r) {
  std::string out = "method     pairs  failed  median_px   p95_px  mean_px  ms/pair\n";
  char line[160];
  for (const auto& [name, s] :
       {std::pair<const char*, const AlignMethodStats&>{"flownet", r.flownet},
        {"lk", r.lk},
        {"identity", r.identity}}) {
    std::snprintf(line, sizeof line, "%-9s %6lld %7lld %10.3f %8.3f %8.3f %8.2f\n", name,
                  static_cast<long long>(s.pairs), static_cast<long long>(s.failed),
                  s.median_corner_error_px, s.p95_corner_error_px, s.mean_corner_error_px,
                  s.ms_per_pair);
    out += line;
  }
  return out;
}

}  // namespace airtrack::pipeline
