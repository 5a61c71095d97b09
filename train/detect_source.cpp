#include "train/detect_source.hpp"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>
#include <opencv2/imgproc.hpp>

#include <spdlog/spdlog.h>

#include "models/input.hpp"
#include "train/loader.hpp"

namespace airtrack::train {
namespace {

using data::CropKind;

/// Copies `n` values per sample into row `i` of `t` (contiguous, on the CPU), converting type.
template <class T, class S>
void put(torch::Tensor& t, std::size_t i, const S* src, std::size_t n) {
  T* dst = t.data_ptr<T>() + i * n;
  for (std::size_t k = 0; k < n; ++k) dst[k] = T(src[k]);
}

cv::Point2d apply(const cv::Matx33d& h, cv::Point2d p) {
  const cv::Vec3d q = h * cv::Vec3d(p.x, p.y, 1);
  return {q[0] / q[2], q[1] / q[2]};
}

}  // namespace

DetBatch collate(std::vector<DetSample>& samples) {
  const std::int64_t n = std::int64_t(samples.size());
  const data::DetTargets& t0 = samples.front().targets;
  const std::int64_t m = std::int64_t(t0.index.size()), hh = t0.heatmap.rows, hw = t0.heatmap.cols;
  const auto f = torch::kFloat;
  losses::DetLossTargets t{torch::empty({n, 1, hh, hw}, f), torch::empty({n, m}, torch::kInt64),
                           torch::empty({n, m, 2}, f),      torch::empty({n, m, 2}, f),
                           torch::empty({n, m, 2}, f),      torch::empty({n, m, 1}, f),
                           torch::empty({n, m}, f),         torch::empty({n, m}, f),
                           torch::empty({n, m}, f)};
  std::vector<std::pair<cv::Mat, cv::Mat>> images;
  DetBatch b;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    DetSample& s = samples[i];
    const data::DetTargets& d = s.targets;
    CV_Assert(d.heatmap.isContinuous() && d.heatmap.rows == hh && d.heatmap.cols == hw &&
              std::int64_t(d.index.size()) == m);
    images.emplace_back(s.cur, s.prev);
    put<float>(t.heatmap, i, d.heatmap.ptr<float>(), std::size_t(hh * hw));
    put<std::int64_t>(t.index, i, d.index.data(), std::size_t(m));
    put<float>(t.size, i, d.size.data(), std::size_t(2 * m));
    put<float>(t.offset, i, d.offset.data(), std::size_t(2 * m));
    put<float>(t.track, i, d.track.data(), std::size_t(2 * m));
    put<float>(t.log_range, i, d.log_range.data(), std::size_t(m));
    put<float>(t.reg_mask, i, d.reg_mask.data(), std::size_t(m));
    put<float>(t.track_mask, i, d.track_mask.data(), std::size_t(m));
    put<float>(t.range_mask, i, d.range_mask.data(), std::size_t(m));
    b.crops.push_back(std::move(s.info));
  }
  b.input = models::pair_tensor(images);
  b.targets = std::move(t);
  return b;
}

losses::DetLossTargets to_device(const losses::DetLossTargets& t, c10::Device d) {
  return {t.heatmap.to(d),   t.index.to(d),    t.size.to(d),       t.offset.to(d),    t.track.to(d),
          t.log_range.to(d), t.reg_mask.to(d), t.track_mask.to(d), t.range_mask.to(d)};
}

DetSource::DetSource(const data::Dataset& dataset, const recipe::DetectConfig& config,
                     const pipeline::Aligner* aligner)
    : config_(config),
      pairs_(dataset, config.reader, config.data.cache_mb, config.data.max_frame_gap,
             config.alignment, aligner) {
  for (std::size_t p = 0; p < pairs_.size(); ++p) {
    const data::FramePair& fp = pairs_.pairs()[p];
    const auto& objects = pairs_.frame(fp.flight, fp.cur).objects;
    for (std::size_t o = 0; o < objects.size(); ++o)
      if (objects[o].box.area() > 0) positives_.push_back({int(p), int(o)});
  }
  if (config.crops.positive_size_power > 0 && !positives_.empty()) {
    // The share of the picks that each size band gets, logged beside the uniform one.
    constexpr double kEdges[] = {16, 32, 64, 128};
    double weighted[5] = {}, uniform[5] = {}, total = 0;
    for (const auto& [p, o] : positives_) {
      const Box& b = object_box(p, o);
      const double side = std::max({b.w, b.h, 1.0});
      const double w = std::pow(side, config.crops.positive_size_power);
      const auto band = std::upper_bound(std::begin(kEdges), std::end(kEdges), side) - kEdges;
      weighted[band] += w, uniform[band] += 1;
      positive_cumulative_.push_back(total += w);
    }
    std::string shares;
    for (int b = 0; b < 5; ++b)
      shares += fmt::format("{}{:.1f} % ({:.1f})", b ? " / " : "", 100 * weighted[b] / total,
                            100 * uniform[b] / double(positives_.size()));
    spdlog::info(
        "positive crops pick among {} aircraft boxes by size^{} (crops.positive_size_power): "
        "share of the picks under 16 / 16-32 / 32-64 / 64-128 / from 128 px: {} (uniform in "
        "brackets)",
        positives_.size(), config.crops.positive_size_power, shares);
  }
  for (std::size_t f = 0; f < dataset.flights.size(); ++f)
    flight_index_[dataset.flights[f].id] = int(f);
}

DetBatch DetSource::batch(std::int64_t step, const std::vector<data::MinedDetection>& bank,
                          Shard shard) {
  std::mt19937_64 rng = step_rng(config_.seed, step, 0);
  const std::vector<CropKind> kinds =
      data::batch_composition(config_.batch_size, config_.crops, bank.empty(), has_positives());
  std::vector<DetSample> samples;
  for (std::int64_t i = 0; i < std::int64_t(kinds.size()); ++i) {
    const double scale = data::draw_scale(config_.crops, kinds[std::size_t(i)], rng);
    const CropPlan plan = this->plan(kinds[std::size_t(i)], bank, scale, rng);
    if (i >= shard.begin && i < shard.end)
      samples.push_back(sample(plan.pair, plan.window, plan.kind, plan.object));
  }
  return collate(samples);
}

DetSample DetSource::draw(data::CropKind kind, const std::vector<data::MinedDetection>& bank,
                          std::mt19937_64& rng) {
  const CropPlan p = plan(kind, bank, 1, rng);
  return sample(p.pair, p.window, p.kind, p.object);
}

DetSource::CropPlan DetSource::plan(data::CropKind kind,
                                    const std::vector<data::MinedDetection>& bank, double scale,
                                    std::mt19937_64& rng) {
  const cv::Size crop(config_.crops.width, config_.crops.height);
  auto pick = [&rng](std::size_t n) {
    return std::uniform_int_distribution<std::size_t>(0, n - 1)(rng);
  };
  // Rects are chosen in the frame resized by `scale`, as at scale 1 in a frame of that size.
  data::CropWindow w{{}, scale};
  auto around = [&](cv::Point2d point, int flight) {
    w.rect = data::crop_around(point * scale, w.scaled(pairs_.frame_size(flight)), crop,
                               config_.crops.jitter, rng);
    return w;
  };
  if (kind == CropKind::kPositive && !positives_.empty()) {
    const auto [p, o] =
        positives_[positive_cumulative_.empty() ? pick(positives_.size())
                                                : data::pick_weighted(positive_cumulative_, rng)];
    const Box& box = object_box(p, o);
    return {p, around({box.cx(), box.cy()}, pairs()[std::size_t(p)].flight), kind, o};
  }
  if (kind == CropKind::kHardNegative && !bank.empty()) {
    const data::MinedDetection& e = bank[pick(bank.size())];
    const auto f = flight_index_.find(e.flight_id);
    const int p = f == flight_index_.end() ? -1 : pairs_.pair_of(f->second, e.frame);
    if (p >= 0) return {p, around({e.box.cx(), e.box.cy()}, f->second), kind};
    // An entry of another dataset or split (a bank shared with `mine`): a random crop.
  }
  const int p = int(pick(pairs_.size()));
  w.rect =
      data::random_crop(w.scaled(pairs_.frame_size(pairs()[std::size_t(p)].flight)), crop, rng);
  return {p, w, CropKind::kRandom};
}

DetSample DetSource::sample(int p, data::CropWindow window, data::CropKind kind, int object) {
  std::pair<cv::Mat, cv::Mat> images = pairs_.images(p);
  // A pair with a frame the reader skipped (reader.missing_images "skip"): a random crop of
  // another pair, picked from the pair index alone, so a batch stays a pure function of
  // (seed, step) and a resumed run sees the same data.
  for (int attempt = 1; images.first.empty(); ++attempt) {
    if (attempt > 16)
      input_error("train detect: 16 frame pairs in a row were skipped (reader.missing_images)");
    p = int((std::uint64_t(p) * 2654435761u + std::uint64_t(attempt)) % pairs_.size());
    std::mt19937_64 rng(std::uint64_t(config_.seed) * 1000003u + std::uint64_t(p));
    window = {data::random_crop(pairs_.frame_size(pairs()[std::size_t(p)].flight),
                                window.rect.size(), rng),
              1};
    kind = CropKind::kRandom;
    object = -1;
    images = pairs_.images(p);
  }
  const data::FramePair& fp = pairs()[std::size_t(p)];
  const cv::Mat& cur = images.first;
  const cv::Mat& prev = images.second;
  const cv::Matx33d h = pairs_.homography(p, prev, cur);
  DetSample s;
  const cv::Rect& rect = window.rect;
  s.cur = data::extract_crop(cur, window);
  // dst(q) = prev(H^-1 (crop -> frame)(q)): the crop of the warped previous frame, in one pass.
  const cv::Matx33d to_prev = h.inv() * window.crop_to_frame();
  cv::warpPerspective(prev, s.prev, to_prev, rect.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                      cv::BORDER_CONSTANT, 0);
  std::vector<data::TargetObject> objects;
  const data::Frame& cf = frame(fp.flight, fp.cur);
  const data::Frame& pf = frame(fp.flight, fp.prev);
  for (std::size_t k = 0; k < cf.objects.size(); ++k) {
    const data::Object& o = cf.objects[k];
    if (!(o.box.area() > 0)) continue;
    if (int(k) == object) s.info.target = int(s.info.truth.size());
    data::TargetObject t;
    t.box = window.to_crop(o.box);
    // The range the object's apparent size implies: zoomed in by 2, it looks half as far.
    t.range_m = float(o.range_m / window.scale);
    for (const data::Object& q : pf.objects)
      if (q.id == o.id && q.box.area() > 0) {
        t.prev_centre = window.to_crop(apply(h, {q.box.cx(), q.box.cy()}));
      }
    s.info.truth.push_back(t.box);
    objects.push_back(t);
  }
  s.targets = data::render_targets(objects, rect.size(), config_.targets);
  s.info.flight = fp.flight;
  s.info.frame = fp.cur;
  s.info.window = window;
  s.info.kind = kind;
  s.info.prev_to_cur = h;
  return s;
}

}  // namespace airtrack::train
