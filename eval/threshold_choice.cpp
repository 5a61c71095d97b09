#include "eval/threshold_choice.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/error.hpp"

namespace airtrack::eval {

ThresholdPoint threshold_point(const TrackMetrics& m) {
  ThresholdPoint p;
  p.threshold = m.score_threshold;
  p.true_positives = m.true_positives;
  p.false_positives = m.false_positives;
  p.truth = m.truth;
  p.precision = m.precision;
  p.recall = m.recall;
  p.fppi = m.fppi;
  if (std::isfinite(p.precision) && std::isfinite(p.recall))
    p.f1 = p.precision + p.recall > 0 ? 2 * p.precision * p.recall / (p.precision + p.recall) : 0;
  p.precision_ci = m.precision_ci;
  p.recall_ci = m.recall_ci;
  return p;
}

std::vector<double> candidate_thresholds(const ThresholdRule& rule, double lowest) {
  constexpr double kSlack = 1e-9;
  std::vector<double> out;
  for (auto k = std::int64_t(std::ceil(lowest / rule.step - kSlack));
       double(k) * rule.step <= rule.max_threshold + kSlack; ++k)
    out.push_back(double(k) * rule.step);
  if (out.empty()) out.push_back(lowest);
  return out;
}

namespace {

/// Index of the highest F1 (ties: the first, i.e. the lowest threshold); -1 when none is finite.
int best_f1(const std::vector<ThresholdPoint>& sweep) {
  int best = -1;
  for (std::size_t i = 0; i < sweep.size(); ++i)
    if (std::isfinite(sweep[i].f1) && (best < 0 || sweep[i].f1 > sweep[std::size_t(best)].f1))
      best = int(i);
  return best;
}

}  // namespace

ThresholdChoice choose_threshold(std::vector<ThresholdPoint> sweep, const ThresholdRule& rule) {
  if (sweep.empty()) usage_error("choose_threshold: no candidate thresholds");
  ThresholdChoice c;
  int chosen = -1;
  if (rule.rule == "min_precision") {
    auto precise = [&](const ThresholdPoint& p) {
      if (!(p.precision >= rule.min_precision)) return false;
      if (rule.each_background)
        for (const auto& [kind, precision] : p.background_precision)
          if (std::isfinite(precision) && precision < rule.min_precision) return false;
      return true;
    };
    for (std::size_t i = 0; i < sweep.size(); ++i) {
      const ThresholdPoint& p = sweep[i];
      if (!precise(p) || !std::isfinite(p.recall)) continue;
      if (chosen < 0 || p.recall > sweep[std::size_t(chosen)].recall) chosen = int(i);
    }
    c.rule_met = chosen >= 0;
    if (chosen < 0) chosen = best_f1(sweep);
  } else {
    chosen = best_f1(sweep);
    c.rule_met = chosen >= 0;
  }
  // Nothing defined at all (no truth and no detection): the lowest candidate.
  c.threshold = sweep[std::size_t(std::max(chosen, 0))].threshold;
  c.sweep = std::move(sweep);
  return c;
}

void choose_band_thresholds(ThresholdChoice& one, const std::vector<double>& candidates,
                            const ThresholdRule& rule, const BandScorer& score) {
  if (rule.size_edges_px.empty()) return;
  constexpr double kDropped = 2.0;  // above any score: the band is not kept
  const std::size_t n = rule.size_edges_px.size() + 1;
  one.size_edges_px = rule.size_edges_px;
  one.bands.clear();
  one.size_thresholds.clear();
  for (std::size_t b = 0; b < n; ++b) {
    std::vector<double> thresholds(n, kDropped);
    std::vector<ThresholdPoint> sweep;
    for (double t : candidates) {
      thresholds[b] = t;
      ThresholdPoint p = score(thresholds);
      p.threshold = t;
      sweep.push_back(std::move(p));
    }
    ThresholdChoice band = choose_threshold(std::move(sweep), rule);
    one.size_thresholds.push_back(band.rule_met ? band.threshold : one.threshold);
    one.bands.push_back(std::move(band));
  }
  one.banded = score(one.size_thresholds);
}

namespace {

Json point_json(const ThresholdPoint& p) {
  Json j = {{"threshold", p.threshold},
            {"true_positives", p.true_positives},
            {"false_positives", p.false_positives},
            {"truth", p.truth},
            {"precision", number_or_null(p.precision)},
            {"recall", number_or_null(p.recall)},
            {"fppi", number_or_null(p.fppi)},
            {"f1", number_or_null(p.f1)},
            {"precision_ci", to_json(p.precision_ci)},
            {"recall_ci", to_json(p.recall_ci)}};
  if (!p.background_precision.empty()) {
    Json by = Json::object();
    for (const auto& [kind, precision] : p.background_precision)
      by[kind] = number_or_null(precision);
    j["background_precision"] = std::move(by);
  }
  return j;
}

}  // namespace

Json to_json(const ThresholdChoice& c) {
  Json sweep = Json::array();
  for (const ThresholdPoint& p : c.sweep) sweep.push_back(point_json(p));
  Json j = {{"threshold", c.threshold}, {"rule_met", c.rule_met}, {"sweep", sweep}};
  if (!c.bands.empty()) {
    Json bands = Json::array();
    for (const ThresholdChoice& b : c.bands) bands.push_back(to_json(b));
    j["size_edges_px"] = c.size_edges_px;
    j["size_thresholds"] = c.size_thresholds;
    j["bands"] = std::move(bands);
    j["banded"] = point_json(c.banded);
  }
  return j;
}

std::string format_sweep(const ThresholdChoice& c) {
  auto cell = [](double v) {
    char b[16];
    if (std::isfinite(v))
      std::snprintf(b, sizeof b, "%8.3f", v);
    else
      std::snprintf(b, sizeof b, "%8s", "-");
    return std::string(b);
  };
  // With each_background, one more column per kind of sky: that kind's precision.
  std::string out = "threshold       P       R    FPPI      F1      TP      FP";
  if (!c.sweep.empty())
    for (const auto& [kind, precision] : c.sweep.front().background_precision) {
      char head[32];
      std::snprintf(head, sizeof head, " %12s", ("P " + kind.substr(0, 10)).c_str());
      out += head;
    }
  out += "\n";
  auto line = [&](const char* label, const ThresholdPoint& p) {
    char counts[48];
    std::snprintf(counts, sizeof counts, "%8lld%8lld", (long long)p.true_positives,
                  (long long)p.false_positives);
    out += label + cell(p.precision) + cell(p.recall) + cell(p.fppi) + cell(p.f1) + counts;
    for (const auto& [kind, precision] : p.background_precision) out += "     " + cell(precision);
    out += "\n";
  };
  for (const ThresholdPoint& p : c.sweep) {
    char row[32];
    std::snprintf(row, sizeof row, "%c %7.2f", p.threshold == c.threshold ? '*' : ' ', p.threshold);
    line(row, p);
  }
  if (c.bands.empty()) return out;
  TrackMetricsParams bands;
  bands.size_edges_px = c.size_edges_px;
  bands.size_thresholds = c.size_thresholds;
  out += "by size: " + describe_thresholds(bands) + "\n";
  for (std::size_t b = 0; b < c.bands.size(); ++b)
    if (!c.bands[b].rule_met)
      out += "  band " + std::to_string(b) + ": rule not met, takes the one threshold\n";
  line("  by size", c.banded);
  return out;
}

}  // namespace airtrack::eval
