#include "export/network.hpp"

#include <torch/torch.h>

#include "core/error.hpp"
#include "models/checkpoint.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"
#include "recipe/align.hpp"
#include "recipe/classify.hpp"
#include "recipe/detect.hpp"

namespace airtrack::exporter {
ExportNet describe(std::shared_ptr<torch::nn::Module> module, const std::string& kind) {
  ExportNet e;
  e.kind = kind;
  e.module = module;
  e.module->eval();
  if (kind == "flownet") {
    auto net = std::dynamic_pointer_cast<models::FlowNetImpl>(module);
    if (!net) runtime_error("export: the module is not a FlowNet");
    e.class_name = "airtrack.FlowNet";
    e.forward = [net](const torch::Tensor& x) -> std::vector<torch::Tensor> {
      models::FlowNetOutput o = net->forward(x);
      return {o.flow, o.confidence};
    };
    e.input_meaning =
        "[N, 2, H, W] float32: channel 0 = I_t, channel 1 = I_{t-1}, the centre-bottom "
        "alignment crop (data::alignment_crop), grey / 255 in [0, 1]; H, W multiples of 32";
    const auto& o = net->options;
    e.normalisation = {
        {"caller", "grey / 255"},
        {"inside", o.input_norm == "fixed" ? "(x - input_mean) / input_std"
                   : o.input_norm == "local"
                       ? "per frame: (x - box mean) / sqrt(box variance + 255^-2), box of "
                         "contrast_window px"
                       : "per sample: (x - mean(x)) / max(std(x), 1e-3)"},
        {"input_norm", o.input_norm},
        {"contrast_window", o.contrast_window},
        {"matching", o.matching},
        {"input_mean", o.input_mean},
        {"input_std", o.input_std}};
    e.outputs = {{"flow", "[N, 2, H/32, W/32] (dx, dy) px, frame t-1 -> t at cell centres", 32},
                 {"confidence", "[N, 1, H/32, W/32] logits of the cell's flow being valid", 32}};
    e.in_channels = 2;
    e.size_multiple = 32;
    e.default_height = e.default_width = 64;
  } else if (kind == "detector") {
    auto net = std::dynamic_pointer_cast<models::DetectorImpl>(module);
    if (!net) runtime_error("export: the module is not a Detector");
    e.class_name = "airtrack.Detector";
    e.forward = [net](const torch::Tensor& x) -> std::vector<torch::Tensor> {
      models::DetectorOutput o = net->forward(x);
      return {o.heatmap, o.size, o.offset, o.track, o.log_distance};
    };
    e.input_meaning =
        "[N, 2, H, W] float32: channel 0 = I_t, channel 1 = I_{t-1} warped onto I_t, grey / 255 "
        "in [0, 1] (full frame for the primary, crop_size crops for the secondary)";
    e.normalisation = {{"caller", "grey / 255"},
                       {"inside", "(x - input_mean) / input_std"},
                       {"input_mean", net->options.input_mean},
                       {"input_std", net->options.input_std}};
    e.outputs = {
        {"heatmap", "[N, 1, h, w] centre logits (sigmoid = probability); h = ceil(H/8)", 8},
        {"size", "[N, 2, h, w] box (w, h) in cells (input px / 8)", 8},
        {"offset", "[N, 2, h, w] (x, y) sub-cell centre offset in cells, in [0, 1)", 8},
        {"track", "[N, 2, h, w] previous centre minus current centre, cells", 8},
        {"log_distance", "[N, 1, h, w] log of the range in metres", 8}};
    e.in_channels = net->options.backbone.in_channels;
    e.default_height = e.default_width = 64;
  } else if (kind == "classifier") {
    auto net = std::dynamic_pointer_cast<models::SecondaryClassifierImpl>(module);
    if (!net) runtime_error("export: the module is not a SecondaryClassifier");
    e.class_name = "airtrack.SecondaryClassifier";
    e.forward = [net](const torch::Tensor& x) -> std::vector<torch::Tensor> {
      return {net->forward(x)};
    };
    e.input_meaning =
        "[N, C, S, S] float32: channel 0 = the crop of I_t around a detection "
        "(data::cls_window, resized to S x S), channel 1 = the same window of I_{t-1} aligned "
        "onto I_t; grey / 255";
    e.normalisation = {{"caller", "grey / 255"}, {"inside", "none (the stem's BN absorbs it)"}};
    e.outputs = {{"logit", "[N] logit of P(aircraft) (sigmoid = probability)", 0}};
    e.in_channels = net->options.trunk.in_channels;
    e.default_height = e.default_width = 64;
  } else {
    runtime_error("export: unknown network kind '" + kind + "'");
  }
  return e;
}

ExportNet load_export_net(const std::filesystem::path& checkpoint) {
  if (!std::filesystem::is_regular_file(checkpoint))
    input_error(checkpoint.string() + ": no such checkpoint file");
  const models::CheckpointInfo info = models::read_checkpoint_info(checkpoint);
  const std::string where = checkpoint.string();
  const c10::Device cpu(c10::kCPU);
  ExportNet e;
  // The default input size is the run's training patch or crop.
  if (info.kind == "align") {
    const auto config = recipe::config_of<recipe::AlignConfig>(info, where);
    e = describe(models::load_flownet(checkpoint, cpu).ptr(), "flownet");
    e.default_width = config.sample.patch_width;
    e.default_height = config.sample.patch_height;
  } else if (info.kind == "detect") {
    const auto config = recipe::config_of<recipe::DetectConfig>(info, where);
    e = describe(models::load_detector(checkpoint, cpu).ptr(), "detector");
    e.default_width = config.crops.width;
    e.default_height = config.crops.height;
  } else if (info.kind == "classify") {
    const auto config = recipe::config_of<recipe::ClassifyConfig>(info, where);
    e = describe(models::load_classifier(checkpoint, cpu).ptr(), "classifier");
    e.default_width = e.default_height = config.crops.size;
  } else {
    input_error(where + ": kind '" + info.kind +
                "' cannot be exported (expected align, detect or classify)");
  }
  e.info = info;
  return e;
}

}  // namespace airtrack::exporter
