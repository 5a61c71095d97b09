// Where FlowNet's time goes on the onboard path (issue 23): a `train align` checkpoint's
// correlation FlowNet on one [1, 1, H, W] crop per frame, timed per stage as the Aligner runs it
// (pipeline/aligner.cpp): frame_features (normalisation, trunk front, projection, unit RMS),
// the cost volume alone (the CPU kernel, and the ATen formulation it replaces on this path),
// the trunk stem's 3x3 max pool alone (models/cpu_kernels.hpp's kernel, and ATen's max_pool2d),
// and forward_features (cost volume, soft-argmax, layer3, layer4, heads),
// each at the precisions `--precisions` lists (fp32: NCHW; bf16: autocast + channels-last; both
// with batch norm folded, models::prepare). Random frames: the time does not depend on them.
//
//   flownet_bench --checkpoint ALIGN.pt [--height 1280] [--width 2048] [--threads 2]
//                 [--reps 3] [--warmup 1] [--precisions fp32,bf16] [--profile TRACE.json]
// Prints one JSON object: per precision, ms of each stage, and the ms of one pair as the Aligner
// runs a sequence with 2 passes (2 frame_features + 2 forward_features; with the first pass at
// half size, first_pass_scale 0.5: pair_coarse_first_ms, from the stages on half-size frames
// too: frame_features_half_ms, forward_features_half_ms); --profile writes one
// more frame_features + forward_features per precision as a chrome://tracing JSON (PREC.TRACE).
#include <chrono>
#include <iostream>
#include <sstream>
#include <string>

#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include "core/runtime.hpp"
#include "models/checkpoint.hpp"
#include "models/cpu_kernels.hpp"
#include "models/inference.hpp"

namespace {

using Clock = std::chrono::steady_clock;

template <class F>
double mean_ms(int warmup, int reps, F&& f) {
  for (int i = 0; i < warmup; ++i) f();
  const auto t = Clock::now();
  for (int i = 0; i < reps; ++i) f();
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count() / reps;
}

}  // namespace

int main(int argc, char** argv) {
  std::string checkpoint, precisions = "fp32,bf16", profile;
  int height = 1280, width = 2048, threads = 2, reps = 3, warmup = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&] { return std::string(i + 1 < argc ? argv[++i] : ""); };
    if (a == "--checkpoint")
      checkpoint = next();
    else if (a == "--height")
      height = std::stoi(next());
    else if (a == "--width")
      width = std::stoi(next());
    else if (a == "--threads")
      threads = std::stoi(next());
    else if (a == "--reps")
      reps = std::stoi(next());
    else if (a == "--warmup")
      warmup = std::stoi(next());
    else if (a == "--precisions")
      precisions = next();
    else if (a == "--profile")
      profile = next();
    else {
      std::cerr << "flownet_bench: unknown argument " << a << "\n";
      return 2;
    }
  }
  if (checkpoint.empty()) {
    std::cerr << "flownet_bench: --checkpoint ALIGN.pt is required\n";
    return 2;
  }
  airtrack::configure_allocator();
  torch::set_num_threads(threads);
  torch::manual_seed(0);
  const torch::Tensor cur = torch::rand({1, 1, height, width});
  const torch::Tensor prev = torch::rand({1, 1, height, width});
  std::cout << "{\"height\": " << height << ", \"width\": " << width
            << ", \"threads\": " << threads;
  std::stringstream list(precisions);
  for (std::string p; std::getline(list, p, ',');) {
    airtrack::models::FlowNet net = airtrack::models::load_flownet(checkpoint, torch::kCPU);
    if (!net->has_frame_features()) {
      std::cerr << "flownet_bench: " << checkpoint
                << ": not a correlation FlowNet with per-frame features\n";
      return 2;
    }
    airtrack::models::InferenceConfig ic;
    ic.precision = p;
    ic.channels_last = p != "fp32";
    const auto inference = airtrack::models::Inference::resolve(ic, torch::kCPU, "--precisions");
    airtrack::models::prepare(*net, inference);
    torch::Tensor fc, fp;
    const double features_ms = mean_ms(warmup, reps, [&] {
      fc = airtrack::models::infer_raw(
          inference, [&](const torch::Tensor& x) { return net->frame_features(x); }, cur);
    });
    fp = airtrack::models::infer_raw(
        inference, [&](const torch::Tensor& x) { return net->frame_features(x); }, prev);
    const std::int64_t c = fc.size(1), d = net->options.max_displacement;
    const torch::Tensor channel_mean = torch::full({1, c, 1, 1}, 1.0 / double(c));
    using CostVolume = torch::Tensor (*)(const torch::Tensor&, const torch::Tensor&, std::int64_t,
                                         const torch::Tensor&);
    auto time_cost = [&](CostVolume cost) {  // as forward_features calls it
      return mean_ms(warmup, reps, [&] {
        torch::NoGradGuard no_grad;
        const torch::Tensor a = airtrack::models::prepare_input(fp, inference);
        const torch::Tensor b = airtrack::models::prepare_input(fc, inference);
        airtrack::AutocastGuard autocast(inference.device, inference.precision);
        cost(a, b, d, channel_mean);
      });
    };
    const double cost_ms = time_cost(&airtrack::models::FlowNetImpl::cost_volume);
    const double cost_aten_ms = time_cost(&airtrack::models::FlowNetImpl::cost_volume_aten);
    // The stem's pool on the stem's output (conv1, bn1, ReLU of the crop; its values do not
    // change the time).
    const torch::Tensor stem = airtrack::models::infer(
        inference,
        [&](const torch::Tensor& x) { return torch::relu(net->trunk->bn1(net->trunk->conv1(x))); },
        cur);
    const torch::Tensor s =
        airtrack::models::prepare_input(stem, inference)
            .to(inference.precision == airtrack::Precision::kFp32 ? torch::kFloat
                                                                  : torch::kBFloat16);
    auto time_pool = [&](bool kernel) {
      return mean_ms(warmup, reps, [&] {
        torch::NoGradGuard no_grad;
        kernel ? airtrack::models::stem_max_pool(s) : torch::max_pool2d(s, 3, 2, 1);
      });
    };
    const double pool_ms = time_pool(true), pool_aten_ms = time_pool(false);
    const double rest_ms = mean_ms(warmup, reps, [&] {
      torch::NoGradGuard no_grad;
      const torch::Tensor b = airtrack::models::prepare_input(fc, inference);
      airtrack::models::infer(
          inference, [&](const torch::Tensor& x) { return net->forward_features(x, b); }, fp);
    });
    if (!profile.empty()) {
      torch::autograd::profiler::RecordProfile record(p + "." + profile);
      torch::NoGradGuard no_grad;
      const torch::Tensor b = airtrack::models::prepare_input(fc, inference);
      airtrack::models::infer_raw(
          inference, [&](const torch::Tensor& x) { return net->frame_features(x); }, cur);
      airtrack::models::infer(
          inference, [&](const torch::Tensor& x) { return net->forward_features(x, b); }, fp);
    }
    // The same two stages on half-size frames: the Aligner's coarse first pass
    // (first_pass_scale 0.5), whose sequence pair is 1 coarse frame_features + 1 coarse
    // forward_features + 2 frame_features + 1 forward_features at full size.
    const torch::Tensor cur_half = torch::rand({1, 1, height / 2, width / 2});
    torch::Tensor fc_half;
    const double features_half_ms = mean_ms(warmup, reps, [&] {
      fc_half = airtrack::models::infer_raw(
          inference, [&](const torch::Tensor& x) { return net->frame_features(x); }, cur_half);
    });
    const double rest_half_ms = mean_ms(warmup, reps, [&] {
      torch::NoGradGuard no_grad;
      const torch::Tensor b = airtrack::models::prepare_input(fc_half, inference);
      airtrack::models::infer(
          inference, [&](const torch::Tensor& x) { return net->forward_features(x, b); }, fc_half);
    });
    std::cout << ", \"" << p << "\": {\"inference\": \"" << inference.describe()
              << "\", \"frame_features_ms\": " << features_ms << ", \"cost_volume_ms\": " << cost_ms
              << ", \"cost_volume_aten_ms\": " << cost_aten_ms << ", \"stem_pool_ms\": " << pool_ms
              << ", \"stem_pool_aten_ms\": " << pool_aten_ms
              << ", \"forward_features_ms\": " << rest_ms
              << ", \"pair_ms\": " << 2 * features_ms + 2 * rest_ms
              << ", \"frame_features_half_ms\": " << features_half_ms
              << ", \"forward_features_half_ms\": " << rest_half_ms
              << ", \"pair_coarse_first_ms\": "
              << features_half_ms + rest_half_ms + 2 * features_ms + rest_ms << "}";
  }
  std::cout << "}\n";
  return 0;
}
