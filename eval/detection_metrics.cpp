#include "eval/detection_metrics.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

double ratio(std::int64_t num, std::int64_t den) {
  return den > 0 ? double(num) / double(den) : std::numeric_limits<double>::quiet_NaN();
}

std::string fixed4_or_dash(double v) {
  if (std::isnan(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, "%.4f", v);
  return b;
}

/// The bins' count of `edges`, checked: none or at least two strictly ascending.
std::size_t bins_of(const std::vector<double>& e, const char* name) {
  bool ascending = e.size() != 1;
  for (std::size_t i = 1; i < e.size(); ++i) ascending = ascending && e[i] > e[i - 1];
  if (!ascending)
    config_error(std::string(name) + ": expected no edges or at least two strictly ascending " +
                 "ones, got " + Json(e).dump());
  return e.empty() ? 0 : e.size() - 1;
}

/// The bin [e[i], e[i+1]) holding v; -1 for none (or a NaN v).
int bin_of(const std::vector<double>& e, double v) {
  for (std::size_t i = 0; i + 1 < e.size(); ++i)
    if (v >= e[i] && v < e[i + 1]) return int(i);
  return -1;
}

std::vector<RangeBin> recall_bins(const std::vector<double>& e,
                                  const std::vector<std::int64_t>& truth,
                                  const std::vector<std::int64_t>& matched) {
  std::vector<RangeBin> out;
  for (std::size_t i = 0; i < truth.size(); ++i)
    out.push_back({e[i], e[i + 1], truth[i], matched[i], ratio(matched[i], truth[i])});
  return out;
}

Json bins_json(const std::vector<RangeBin>& bins) {
  Json out = Json::array();
  for (const auto& b : bins)
    out.push_back({{"lo", b.lo},
                   {"hi", b.hi},
                   {"truth", b.truth},
                   {"matched", b.matched},
                   {"recall", number_or_null(b.recall)}});
  return out;
}

}  // namespace

DetectionCounter::DetectionCounter(DetectionMetricsParams params) : params_(std::move(params)) {
  validate(params_.match);
  truth_by_bin_.assign(bins_of(params_.range_bins_m, "range_bins_m"), 0);
  truth_by_size_.assign(bins_of(params_.size_bins_px, "size_bins_px"), 0);
}

void DetectionCounter::add_frame(const std::vector<Detection>& detections,
                                 const std::vector<data::Object>& truth, int flight) {
  ++frames_;
  int group = -1;
  if (flight >= 0) {
    // Frames of a flight usually come together: the last group first, then a search.
    if (!groups_.empty() && groups_.back().flight == flight) {
      group = int(groups_.size()) - 1;
    } else {
      const auto it = std::find_if(groups_.begin(), groups_.end(),
                                   [&](const Group& g) { return g.flight == flight; });
      group = int(it - groups_.begin());
      if (it == groups_.end()) groups_.push_back({flight});
    }
    ++groups_[std::size_t(group)].frames;
  }
  std::vector<Box> boxes;
  std::vector<int> bins, sizes;
  for (const auto& o : truth) {
    if (!(o.box.area() > 0)) continue;
    boxes.push_back(o.box);
    bins.push_back(o.has_range() ? bin_of(params_.range_bins_m, o.range_m) : -1);
    if (bins.back() >= 0) ++truth_by_bin_[bins.back()];
    sizes.push_back(bin_of(params_.size_bins_px, std::max(o.box.w, o.box.h)));
    if (sizes.back() >= 0) ++truth_by_size_[sizes.back()];
  }
  truth_ += std::int64_t(boxes.size());
  if (group >= 0) groups_[std::size_t(group)].truth += std::int64_t(boxes.size());

  std::vector<Detection> kept;
  for (const auto& d : detections)
    if (double(d.score) >= params_.score_threshold) kept.push_back(d);
  const FrameMatch m = match_frame(kept, boxes, params_.match);
  for (std::size_t i = 0; i < kept.size(); ++i) {
    const int gt = m.detection_gt[i];
    counted_.push_back(
        {kept[i].score, m.detection[i], gt >= 0 ? bins[gt] : -1, gt >= 0 ? sizes[gt] : -1, group});
  }
}

DetectionMetrics DetectionCounter::metrics() const { return metrics(params_.score_threshold); }

DetectionMetrics DetectionCounter::metrics(double score_threshold) const {
  if (score_threshold < params_.score_threshold)
    usage_error("detection metrics at score " + std::to_string(score_threshold) +
                ": below the counter's score_threshold " + std::to_string(params_.score_threshold) +
                ", whose detections were not kept");
  DetectionMetrics m;
  m.score_threshold = score_threshold;
  m.frames = frames_;
  m.truth = truth_;
  std::vector<std::int64_t> matched_by_bin(truth_by_bin_.size(), 0),
      matched_by_size(truth_by_size_.size(), 0);
  std::vector<std::int64_t> tp_by_group(groups_.size(), 0), fp_by_group(groups_.size(), 0);
  for (const auto& c : counted_) {
    if (double(c.score) < score_threshold) continue;
    ++m.detections;
    if (c.status == MatchStatus::kTruePositive) {
      ++m.true_positives;
      if (c.bin >= 0) ++matched_by_bin[c.bin];
      if (c.size_bin >= 0) ++matched_by_size[c.size_bin];
      if (c.group >= 0) ++tp_by_group[std::size_t(c.group)];
    } else if (c.status == MatchStatus::kFalsePositive) {
      ++m.false_positives;
      if (c.group >= 0) ++fp_by_group[std::size_t(c.group)];
    }
  }
  m.flights = std::int64_t(groups_.size());
  std::vector<FlightCounts> counts;
  for (std::size_t g = 0; g < groups_.size(); ++g)
    counts.push_back({tp_by_group[g], fp_by_group[g], groups_[g].truth, groups_[g].frames});
  const FlightIntervals fi = flight_intervals(counts, params_.bootstrap_resamples);
  m.precision_ci_flights = fi.precision;
  m.recall_ci_flights = fi.recall;
  m.fppi_ci_flights = fi.fppi;
  m.matched_truth = m.true_positives;
  m.precision = ratio(m.true_positives, m.true_positives + m.false_positives);
  m.recall = ratio(m.matched_truth, m.truth);
  m.fppi = ratio(m.false_positives, m.frames);
  m.recall_by_range = recall_bins(params_.range_bins_m, truth_by_bin_, matched_by_bin);
  m.recall_by_size = recall_bins(params_.size_bins_px, truth_by_size_, matched_by_size);
  return m;
}

Json to_json(const DetectionMetrics& m) {
  Json j;
  j["score_threshold"] = m.score_threshold;
  j["frames"] = m.frames;
  j["truth"] = m.truth;
  j["detections"] = m.detections;
  j["true_positives"] = m.true_positives;
  j["false_positives"] = m.false_positives;
  j["matched_truth"] = m.matched_truth;
  j["precision"] = number_or_null(m.precision);
  j["recall"] = number_or_null(m.recall);
  j["fppi"] = number_or_null(m.fppi);
  j["recall_by_range"] = bins_json(m.recall_by_range);
  j["recall_by_size"] = bins_json(m.recall_by_size);
  j["flights"] = m.flights;
  j["precision_ci_flights"] = to_json(m.precision_ci_flights);
  j["recall_ci_flights"] = to_json(m.recall_ci_flights);
  j["fppi_ci_flights"] = to_json(m.fppi_ci_flights);
  return j;
}

std::string format_metrics(const DetectionMetrics& m) {
  std::string out;
  char b[200];
  auto line = [&](const char* name, double v, const std::string& detail) {
    std::snprintf(b, sizeof b, "  %-10s %8s   %s\n", name, fixed4_or_dash(v).c_str(),
                  detail.c_str());
    out += b;
  };
  std::snprintf(b, sizeof b, "detections scoring >= %g over %lld frames\n", m.score_threshold,
                static_cast<long long>(m.frames));
  out += b;
  line("precision", m.precision,
       "TP " + std::to_string(m.true_positives) + ", FP " + std::to_string(m.false_positives) +
           " of " + std::to_string(m.detections) + " detections");
  line("recall", m.recall,
       std::to_string(m.matched_truth) + " of " + std::to_string(m.truth) + " objects");
  line("FPPI", m.fppi, std::to_string(m.false_positives) + " FP / " + std::to_string(m.frames));
  if (std::isfinite(m.precision_ci_flights.lo) || std::isfinite(m.recall_ci_flights.lo)) {
    auto ci = [](const Interval& i) {
      return std::isfinite(i.lo) ? fixed4_or_dash(i.lo) + "-" + fixed4_or_dash(i.hi)
                                 : std::string("-");
    };
    std::snprintf(b, sizeof b, "  95 %% over %lld flights: P %s, R %s, FPPI %s\n",
                  static_cast<long long>(m.flights), ci(m.precision_ci_flights).c_str(),
                  ci(m.recall_ci_flights).c_str(), ci(m.fppi_ci_flights).c_str());
    out += b;
  }
  auto table = [&](const char* title, const std::vector<RangeBin>& bins) {
    if (bins.empty()) return;
    std::snprintf(b, sizeof b, "  %-20s %8s %8s %8s\n", title, "objects", "matched", "recall");
    out += b;
    for (const auto& r : bins) {
      char range[48];
      std::snprintf(range, sizeof range, "[%g, %g)", r.lo, r.hi);
      std::snprintf(b, sizeof b, "  %-20s %8lld %8lld %8s\n", range,
                    static_cast<long long>(r.truth), static_cast<long long>(r.matched),
                    fixed4_or_dash(r.recall).c_str());
      out += b;
    }
  };
  table("range m", m.recall_by_range);
  table("size px", m.recall_by_size);
  return out;
}

}  // namespace airtrack::eval
