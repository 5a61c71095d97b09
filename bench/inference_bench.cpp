// Inference time of one network on one input under each precision and memory format:
// LibTorch eager fp32 / channels-last / bf16 autocast / bf16 weights, each optionally with batch
// norm folded into the convs (a mode ending in _fold; models/batchnorm.hpp), and the traced,
// frozen, optimised TorchScript (conv + batch norm folded) in fp32 and bf16. Random weights.
//
//   inference_bench [--net primary|secondary|classifier|flownet] [--shape N,C,H,W] [--threads 2]
//                   [--reps 2] [--warmup 1] [--modes eager,eager_cl,autocast_cl,...]
//                   [--batch-norm fused|aten] [--profile PATH]
// --profile writes one more run of each mode as a Chrome trace (PATH.<mode>.json).
// Prints one JSON object: {mode: {seconds, max_rel_diff_vs_fp32}}.
#include <chrono>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/script.h>
#include <torch/torch.h>

#include "bench/timing.hpp"
#include "core/precision.hpp"
#include "core/runtime.hpp"
#include "export/network.hpp"
#include "export/torchscript.hpp"
#include "models/batchnorm.hpp"
#include "models/batchnorm_cpu.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"
#include "models/inference.hpp"
#include "models/packed_conv.hpp"

namespace {

using namespace airtrack;

using bench::mean_seconds;

std::vector<std::int64_t> parse_shape(const std::string& s) {
  std::vector<std::int64_t> out;
  std::stringstream ss(s);
  std::string part;
  while (std::getline(ss, part, ',')) out.push_back(std::stoll(part));
  return out;
}

double max_rel_diff(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  double worst = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const torch::Tensor x = a[i].to(torch::kFloat), y = b[i].to(torch::kFloat);
    const double scale = std::max(1.0, x.abs().max().item<double>());
    worst = std::max(worst, (x - y).abs().max().item<double>() / scale);
  }
  return worst;
}

}  // namespace

int main(int argc, char** argv) {
  std::string net_name = "primary",
              modes =
                  "eager,eager_fold,eager_cl,autocast,autocast_cl,autocast_cl_fold,bf16_cl,frozen,"
                  "frozen_cl,frozen_bf16_cl",
              shape_text;
  std::string batch_norm = "fused", profile;
  int threads = 2, reps = 2, warmup = 1;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i], v = argv[i + 1];
    if (a == "--net")
      net_name = v;
    else if (a == "--shape")
      shape_text = v;
    else if (a == "--threads")
      threads = std::stoi(v);
    else if (a == "--reps")
      reps = std::stoi(v);
    else if (a == "--warmup")
      warmup = std::stoi(v);
    else if (a == "--modes")
      modes = v;
    else if (a == "--profile")
      profile = v;
    else if (a == "--batch-norm")  // fused (default) or aten: models/batchnorm_cpu.hpp
      batch_norm = v;
    else {
      std::cerr << "inference_bench: unknown option " << a << "\n";
      return 2;
    }
  }
  if (batch_norm != "fused" && batch_norm != "aten") {
    std::cerr << "inference_bench: --batch-norm: expected fused or aten, got " << batch_norm
              << "\n";
    return 2;
  }
  airtrack::models::set_batch_norm_act_cpu_enabled(batch_norm == "fused");
  configure_allocator();
  torch::set_num_threads(threads);
  torch::manual_seed(0);
  std::string kind = "detector";
  std::vector<std::int64_t> shape;
  // A fresh network per mode, the same weights (the same seed): modes convert it in place.
  std::function<std::shared_ptr<torch::nn::Module>()> make;
  if (net_name == "primary") {
    make = [] {
      models::DetectorOptions o;
      o.backbone.preset = "w18_small_v2";
      return models::Detector(o).ptr();
    };
    shape = {1, 2, 2048, 2448};
  } else if (net_name == "secondary") {
    make = [] {
      models::DetectorOptions o;
      o.backbone.preset = "w32";
      o.head.head_channels = 128;
      return models::Detector(o).ptr();
    };
    shape = {4, 2, 512, 512};
  } else if (net_name == "classifier") {
    make = [] { return models::SecondaryClassifier(models::ClassifierOptions{}).ptr(); };
    kind = "classifier";
    shape = {50, 2, 64, 64};
  } else if (net_name == "flownet") {
    make = [] { return models::FlowNet(models::FlowNetOptions{}).ptr(); };
    kind = "flownet";
    shape = {1, 2, 1280, 2048};
  } else {
    std::cerr << "inference_bench: unknown --net " << net_name << "\n";
    return 2;
  }
  auto fresh = [&] {
    torch::manual_seed(0);
    std::shared_ptr<torch::nn::Module> m = make();
    m->eval();
    return m;
  };
  if (!shape_text.empty()) shape = parse_shape(shape_text);
  exporter::ExportNet net = exporter::describe(fresh(), kind);
  const torch::Tensor x = torch::rand(shape);
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> ref = net.forward(x);

  std::cout << "{";
  bool first = true;
  std::stringstream ms(modes);
  std::string mode;
  while (std::getline(ms, mode, ',')) {
    const bool cl = mode.find("_cl") != std::string::npos;
    const auto fmt = cl ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous;
    std::shared_ptr<torch::nn::Module> m = fresh();
    exporter::ExportNet n = exporter::describe(m, kind);
    if (cl) models::to_channels_last(*m);
    // "_fold": batch norm folded into the convs, as models::prepare does for `airtrack track`.
    if (mode.find("_fold") != std::string::npos) models::fold_batchnorm(*m);
    torch::Tensor xi = x.contiguous(fmt);
    std::function<std::vector<torch::Tensor>()> run;
    if (mode == "chain" || mode == "chain_aten") {
      // What `airtrack track` runs (models::prepare, then infer_raw: bf16 weights, channels-last,
      // BN folded, the convs prepacked with their ReLU fused); chain_aten the same through
      // ATen's conv2d and ReLU (models/packed_conv.hpp off).
      const models::Inference inf(torch::kCPU, Precision::kBf16, /*channels_last=*/true);
      models::prepare(*m, inf);
      const bool packed = mode == "chain";
      run = [&n, inf, &x, packed] {
        models::set_packed_conv_cpu_enabled(packed);
        auto out = models::infer_raw(
            inf, [&](const torch::Tensor& t) { return n.forward(t); }, x);
        models::set_packed_conv_cpu_enabled(true);
        return out;
      };
    } else if (mode.rfind("eager", 0) == 0) {
      run = [&] { return n.forward(xi); };
    } else if (mode.rfind("autocast", 0) == 0) {
      run = [&] {
        AutocastGuard autocast(torch::kCPU, Precision::kBf16);
        return n.forward(xi);
      };
    } else if (mode.rfind("bf16", 0) == 0) {
      m->to(torch::kBFloat16);
      if (cl) models::to_channels_last(*m);
      xi = x.to(torch::kBFloat16).contiguous(fmt);
      run = [&] { return n.forward(xi); };
    } else if (mode.rfind("frozen", 0) == 0) {
      const bool bf = mode.find("bf16") != std::string::npos;
      if (bf) {
        m->to(torch::kBFloat16);
        if (cl) models::to_channels_last(*m);
        xi = x.to(torch::kBFloat16).contiguous(fmt);
      }
      torch::jit::Module traced = exporter::trace_module(*m, n.forward, xi, n.class_name);
      traced.eval();
      auto frozen =
          std::make_shared<torch::jit::Module>(torch::jit::optimize_for_inference(traced));
      run = [frozen, &xi] { return exporter::run_torchscript(*frozen, xi); };
    } else {
      std::cerr << "inference_bench: unknown mode " << mode << "\n";
      return 2;
    }
    std::vector<torch::Tensor> out;
    const double s = mean_seconds([&] { out = run(); }, warmup, reps);
    if (!profile.empty()) {
      torch::autograd::profiler::RecordProfile record(profile + "." + mode + ".json");
      run();
    }
    std::cout << (first ? "" : ",") << "\n \"" << mode << "\": {\"seconds\": " << s
              << ", \"max_rel_diff_vs_fp32\": " << max_rel_diff(ref, out) << "}" << std::flush;
    first = false;
  }
  std::cout << "\n}\n";
  return 0;
}
