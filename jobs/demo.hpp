#pragma once
// `airtrack demo`: the whole chain on its embedded default, a small synthetic dataset generated
// on the spot: generate -> train (align, detect) -> mine -> train classify -> export -> evaluate;
// each stage writes into its own folder under the demo's output folder.

#include <filesystem>

#include "core/config.hpp"
#include "data/aot.hpp"
#include "data/synth/generator.hpp"
#include "jobs/mine.hpp"
#include "jobs/track.hpp"
#include "recipe/align.hpp"
#include "recipe/classify.hpp"
#include "recipe/detect.hpp"

namespace airtrack::jobs {

struct DemoConfig {
  static constexpr int kVersion = 1;
  int version = kVersion;
  data::synth::GenerateConfig generate;  ///< the embedded dataset: the generator's defaults
  data::ReaderConfig reader;
  recipe::AlignConfig align = demo_align();           ///< `train align`, CPU smoke size
  recipe::DetectConfig detect = demo_detect();        ///< `train detect`, CPU smoke size
  jobs::MineConfig mine = demo_mine();                ///< `mine` over the detector's train flights
  recipe::ClassifyConfig classify = demo_classify();  ///< `train classify`, CPU smoke size
  jobs::TrackConfig track = demo_track();             ///< `eval` of the chain on held-out flights

  template <class V>
  void fields(V& v) {
    v("version", version);
    v("generate", generate);
    v("reader", reader);
    v("align", align);
    v("detect", detect);
    v("mine", mine);
    v("classify", classify);
    v("track", track);
  }

  /// The alignment job at the size of configs/align/smoke.json: seconds on a CPU.
  static recipe::AlignConfig demo_align();
  /// The detector job at the size of configs/detect/smoke.json, aligned by the generator's
  /// homography (with LK + RANSAC the smoke-sized detector found nothing in this budget).
  static recipe::DetectConfig demo_detect();
  /// Mining of the detector's train flights at threshold 0.05.
  static jobs::MineConfig demo_mine();
  /// The classifier job at the size of configs/classify/smoke.json.
  static recipe::ClassifyConfig demo_classify();
  /// The chain as configs/track/default.json, annotating every 5th frame.
  static jobs::TrackConfig demo_track();
};

/// Cross-field checks of every stage's config, before anything is written.
void validate(const DemoConfig& config);

/// Runs every stage into `out` (layout: `data/` the generated AOT dataset, `stats.json`,
/// `preview.png`, `align/` the FlowNet run, `detect/` the detector run and its `eval.json` on
/// the held-out flight, `mined.bank` and `mine.json`, `classify/` the classifier run,
/// `bundle/` every model exported (TorchScript, ONNX, manifest.json), `eval/` the chain's
/// evaluation from the bundle (`airtrack eval`: metrics.json, report.md, plots, results,
/// tracks, annotated frames) on the held-out flight, `config.resolved.json`, `log.txt`) and
/// prints each stage's table.
/// `seed` replaces a generator seed of -1.
void run_demo(DemoConfig config, const std::filesystem::path& out, bool overwrite,
              std::uint64_t seed, c10::Device device);

}  // namespace airtrack::jobs
