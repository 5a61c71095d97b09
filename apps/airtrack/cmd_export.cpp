// `airtrack export`: checkpoints or a whole run -> TorchScript + ONNX, checked against LibTorch.
#include <iostream>

#include "apps/airtrack/cli.hpp"
#include "core/error.hpp"
#include "export/exporter.hpp"

namespace airtrack::cli {

void add_export_command(CLI::App& app) {
  struct Args {
    std::string checkpoint, run, out, input_size, data, frame_size;
    exporter::BundleOptions bundle;
    bool no_reference = false;
  };
  auto args = std::make_shared<Args>();
  exporter::ExportOptions& o = args->bundle.exports;
  CLI::App* cmd = app.add_subcommand(
      "export",
      "export checkpoints to TorchScript and ONNX, checked against LibTorch (files are kept only "
      "if every output is within the tolerance), or a whole run into a bundle with manifest.json");
  auto* ckpt = cmd->add_option("--checkpoint", args->checkpoint,
                               "a train align / detect / classify checkpoint");
  auto* run = cmd->add_option("--run", args->run,
                              "a demo run folder (align/, detect/, [secondary/], classify/): "
                              "all its models into one bundle");
  ckpt->excludes(run);
  cmd->add_option("--out", args->out, "output folder (the bundle with --run)")->required();
  cmd->add_option("--format", o.format, "torchscript, onnx or both (--run: both)")
      ->capture_default_str();
  cmd->add_option("--input-size", args->input_size,
                  "HxW of the static input (default: the checkpoint's training patch or crop)");
  cmd->add_option("--opset", o.opset, "ONNX opset, 11 to 13")->capture_default_str();
  cmd->add_option("--batch", o.batch, "batch of the static input (--checkpoint)")
      ->capture_default_str();
  cmd->add_option("--data", args->data,
                  "dataset whose first frame pair is the real input of the check (--checkpoint; "
                  "--run uses the run's data/)");
  cmd->add_option("--random-inputs", o.random_inputs, "random inputs of the check")
      ->capture_default_str();
  cmd->add_option("--tolerance", o.tolerance,
                  "max |diff| / max(1, max|LibTorch output|) allowed per output")
      ->capture_default_str();
  cmd->add_flag("--no-reference", args->no_reference,
                "do not write reference/ (inputs and LibTorch outputs for scripts/check-exports)");
  cmd->add_option("--frame-size", args->frame_size,
                  "HxW of the frames, for a run that records none (--run)");
  cmd->add_option("--crop-size", args->bundle.crop_size, "secondary detector crop (--run)")
      ->capture_default_str();
  cmd->add_option("--top-k", args->bundle.top_k, "cascade K: the secondary's batch (--run)")
      ->capture_default_str();
  cmd->add_option("--classifier-batch", args->bundle.classifier_batch,
                  "static batch of the classifier file (--run)")
      ->capture_default_str();
  cmd->add_flag("--overwrite", o.overwrite, "reuse a non-empty output folder");
  on_run(*cmd, [args]() -> int {
    exporter::ExportOptions& o = args->bundle.exports;
    o.seed = runtime_options().seed;
    o.reference = !args->no_reference;
    if (!args->input_size.empty())
      std::tie(o.height, o.width) = exporter::parse_size(args->input_size, "--input-size");
    if (!args->data.empty()) o.data = args->data;
    if (!args->run.empty()) {
      if (!args->frame_size.empty())
        std::tie(args->bundle.frame_height, args->bundle.frame_width) =
            exporter::parse_size(args->frame_size, "--frame-size");
      const exporter::BundleSummary s =
          exporter::export_run_bundle(args->run, args->out, args->bundle);
      std::cout << exporter::format_summary(s.models) << "bundle: " << s.manifest.string() << "\n";
      return 0;
    }
    if (args->checkpoint.empty()) usage_error("export: give --checkpoint or --run");
    const exporter::ExportedModel m = exporter::export_checkpoint(args->checkpoint, args->out, o);
    std::cout << exporter::format_summary({m}) << "manifest: " << args->out << "/manifest.json\n";
    return 0;
  });
}

}  // namespace airtrack::cli
