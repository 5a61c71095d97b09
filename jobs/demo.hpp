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

/// The demo's default (`airtrack demo`): a small but real run, about 8 minutes on 2 CPU cores,
/// on a dataset generated on the spot with its aircraft within about 1 km, so that they are
/// learnable in that budget; every stage of the paper at a size that gives a working chain on its
/// held-out flights (the sizes and what they gave are in demo.cpp).
struct DemoConfig {
  static constexpr int kVersion = 1;
  int version = kVersion;
  data::synth::GenerateConfig generate;  ///< the embedded dataset
  data::ReaderConfig reader;
  recipe::AlignConfig align;    ///< `train align`
  recipe::DetectConfig detect;  ///< `train detect`
  /// `mine` over the detector's train flights. `mine.alignment` and `track.alignment` "flownet"
  /// take the demo's own `align/` run (with its LK fallback, as onboard).
  jobs::MineConfig mine;
  recipe::ClassifyConfig classify;  ///< `train classify` on the mined bank
  jobs::TrackConfig track;          ///< `eval` of the exported chain on the held-out flights

  DemoConfig();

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
};

/// `airtrack demo --quick`: the same stages with smoke-sized models on 3 flights x 40 frames, in
/// about 30 s, for CI and tests. It proves the plumbing, not quality: its models find little.
struct QuickDemoConfig : DemoConfig {
  QuickDemoConfig();
};

/// Cross-field checks of every stage's config, before anything is written.
void validate(const DemoConfig& config);

/// Runs every stage into `out` (layout: `data/` the generated AOT dataset, `stats.json`,
/// `preview.png`, `align/` the FlowNet run and its `eval.json` (corner error against LK and the
/// identity), `detect/` the detector run and its `eval.json` on the held-out flights,
/// `mined.bank` and `mine.json`, `classify/` the classifier run, `bundle/` every model exported
/// (TorchScript, ONNX, manifest.json), `eval/` the chain's evaluation from the bundle (`airtrack
/// eval`: metrics.json, report.md, plots, results, tracks, annotated frames and a video per
/// flight) on the held-out flights, `config.resolved.json`, `log.txt`), prints each stage's
/// table and ends with a line that says in words how the chain did.
/// `seed` replaces a generator seed of -1. `quick` only changes the words of the last line.
/// The tracker's and the metrics' `deg_per_px` are set to the generated camera's.
void run_demo(DemoConfig config, const std::filesystem::path& out, bool overwrite,
              std::uint64_t seed, c10::Device device, bool quick = false);

}  // namespace airtrack::jobs
