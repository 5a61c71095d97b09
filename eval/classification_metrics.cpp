#include "eval/classification_metrics.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>

#include "core/error.hpp"

namespace airtrack::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void check_sizes(const std::vector<float>& scores, const std::vector<int>& labels,
                 const char* what) {
  if (scores.size() != labels.size())
    runtime_error(std::string(what) + ": " + std::to_string(scores.size()) + " scores but " +
                  std::to_string(labels.size()) + " labels");
}

}  // namespace

double BinaryCounts::precision() const { return tp + fp > 0 ? double(tp) / double(tp + fp) : kNaN; }

double BinaryCounts::recall() const { return tp + fn > 0 ? double(tp) / double(tp + fn) : kNaN; }

BinaryCounts count_at(const std::vector<float>& scores, const std::vector<int>& labels,
                      double threshold) {
  check_sizes(scores, labels, "count_at");
  BinaryCounts c;
  c.threshold = threshold;
  for (std::size_t i = 0; i < scores.size(); ++i) {
    const bool predicted = double(scores[i]) >= threshold;
    if (labels[i] != 0)
      ++(predicted ? c.tp : c.fn);
    else
      ++(predicted ? c.fp : c.tn);
  }
  return c;
}

double operating_threshold(const std::vector<float>& scores, const std::vector<int>& labels,
                           double target_recall) {
  check_sizes(scores, labels, "operating_threshold");
  if (!(target_recall > 0 && target_recall <= 1))
    runtime_error("operating_threshold: target_recall must be in (0, 1], got " +
                  std::to_string(target_recall));
  std::vector<float> positive;
  for (std::size_t i = 0; i < scores.size(); ++i)
    if (labels[i] != 0) positive.push_back(scores[i]);
  if (positive.empty()) return kNaN;
  std::sort(positive.begin(), positive.end(), std::greater<float>());
  const double need = std::ceil(target_recall * double(positive.size()) - 1e-9);
  const std::size_t k = std::clamp<std::size_t>(std::size_t(need), 1, positive.size());
  // Every positive scoring >= the k-th highest is kept (ties included), so R >= k / positives.
  return double(positive[k - 1]);
}

Json to_json(const BinaryCounts& c) {
  return Json{{"threshold", c.threshold},
              {"precision", number_or_null(c.precision())},
              {"recall", number_or_null(c.recall())},
              {"tp", c.tp},
              {"fp", c.fp},
              {"tn", c.tn},
              {"fn", c.fn}};
}

}  // namespace airtrack::eval
