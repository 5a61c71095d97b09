#include "jobs/eval_classify.hpp"

#include <cstdio>
#include <memory>
#include <vector>

#include "core/error.hpp"
#include "data/frame_cache.hpp"
#include "data/hard_negative_bank.hpp"
#include "models/checkpoint.hpp"
#include "recipe/classify.hpp"

namespace airtrack::jobs {

train::ClassifyEvalResult evaluate_classifier(const std::filesystem::path& checkpoint,
                                              const std::filesystem::path& bank,
                                              const std::string& split, c10::Device device) {
  if (split != "val" && split != "all") usage_error("--split: expected val or all, got " + split);
  models::CheckpointInfo info;
  models::SecondaryClassifier net = models::load_classifier(checkpoint, device, &info);
  const auto config = recipe::config_of<recipe::ClassifyConfig>(info, checkpoint.string());
  const Json& state = info.task_state;
  const std::vector<data::MinedDetection> entries = data::read_bank(bank);
  std::vector<data::MinedDetection> chosen;
  if (split == "all") {
    for (const data::MinedDetection& e : entries)
      if (double(e.score) >= config.data.min_score) chosen.push_back(e);
  } else {
    if (!state.contains("val_flights"))
      runtime_error(checkpoint.string() + ": the checkpoint records no held-out flights");
    const auto held = state["val_flights"].get<std::vector<std::string>>();
    if (held.empty())
      usage_error(checkpoint.string() + ": the run held out no flights (data.val_fraction " +
                  std::to_string(config.data.val_fraction) + "); use split all");
    chosen = train::split_bank(entries, 0, config.data.min_score, config.seed, held).val;
  }
  auto images = std::make_shared<data::ImageFileCache>(config.data.cache_mb, bank.string());
  train::ClsSampleSource source(std::move(chosen), config, images, bank.string());
  source.check_images();
  return train::evaluate_entries(net, source, config, device);
}

std::string format_result(const train::ClassifyEvalResult& r) {
  char line[320];
  std::snprintf(line, sizeof line,
                "%lld entries (%lld TP, %lld FP) of %d flights, focal loss %.4f\n"
                "threshold %.3f: P %.4f R %.4f\n"
                "operating threshold %.3f (val recall >= %.2f): P %.4f R %.4f\n",
                (long long)r.entries, (long long)r.positives, (long long)r.negatives, r.flights,
                r.loss, r.at.threshold, r.at.precision(), r.at.recall(), r.operating.threshold,
                r.target_recall, r.operating.precision(), r.operating.recall());
  return line;
}

}  // namespace airtrack::jobs
