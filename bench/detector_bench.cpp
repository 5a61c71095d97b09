// The detector's training step without data loading: forward, the five losses, backward and the
// SGD update of a Detector on random [B, 2, S, S] crops with fixed targets. Isolates the network
// cost from the loader in the throughput benchmark (bench/detector.sh), and reports the achieved
// GFLOP/s against a measured 3x3-conv peak on the same machine.
//
//   detector_bench [--preset w18_small_v2] [--batch 8] [--crop 512] [--steps 5] [--warmup 2]
//                  [--threads 2] [--channels-last] [--default-malloc] [--precision fp32|bf16]
//                  [--aten-batch-norm] [--profile TRACE.json] [--peak-only]
// Prints one JSON line; --profile also writes the timed steps' operators (chrome://tracing);
// --peak-only prints the conv peaks alone; --aten-batch-norm runs ATen's batch norm, ReLU and adds
// instead of the fused CPU kernel (models/batchnorm_cpu.hpp).
#include <algorithm>
#include <chrono>
#include <iostream>
#include <sstream>
#include <string>

#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include "core/precision.hpp"
#include "core/runtime.hpp"
#include "losses/det_loss.hpp"
#include "models/batchnorm_cpu.hpp"
#include "models/detector.hpp"
#include "models/inference.hpp"

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

/// The achieved GFLOP/s (2 per MAC) of a 3x3 conv forward, 64 -> 64 channels on 8x128x128, in
/// the given dtype and memory format: the dense-convolution peak HRNet's layers are held against.
/// The fastest of 8 forwards (a peak: one slow forward on a shared machine must not lower it).
double conv_peak_gflops(torch::Dtype dtype, bool channels_last) {
  torch::NoGradGuard no_grad;
  const auto format = channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous;
  const torch::Tensor x = torch::randn({8, 64, 128, 128}).to(dtype).contiguous(format);
  const torch::Tensor w = torch::randn({64, 64, 3, 3}).to(dtype).contiguous(format);
  for (int i = 0; i < 2; ++i) torch::conv2d(x, w, {}, 1, 1);
  double best = 1e30;
  for (int i = 0; i < 8; ++i) {
    const auto t = Clock::now();
    torch::conv2d(x, w, {}, 1, 1);
    best = std::min(best, seconds_since(t));
  }
  return 2.0 * 8 * 64 * 64 * 9 * 128 * 128 / best / 1e9;
}

/// The peaks as JSON fields: fp32 NCHW, fp32 channels-last, bf16 channels-last.
std::string conv_peaks_json() {
  std::ostringstream s;
  s << "\"conv_peak_gflops\": " << conv_peak_gflops(torch::kFloat32, false)
    << ", \"conv_peak_gflops_fp32_cl\": " << conv_peak_gflops(torch::kFloat32, true)
    << ", \"conv_peak_gflops_bf16_cl\": " << conv_peak_gflops(torch::kBFloat16, true);
  return s.str();
}

}  // namespace

int main(int argc, char** argv) {
  std::string preset = "w18_small_v2";
  int batch = 8, crop = 512, steps = 5, warmup = 2, threads = 2;
  bool channels_last = false, default_malloc = false, peak_only = false, aten_bn = false;
  std::string precision = "fp32", profile;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&] { return std::string(i + 1 < argc ? argv[++i] : ""); };
    if (a == "--preset")
      preset = next();
    else if (a == "--batch")
      batch = std::stoi(next());
    else if (a == "--crop")
      crop = std::stoi(next());
    else if (a == "--steps")
      steps = std::stoi(next());
    else if (a == "--warmup")
      warmup = std::stoi(next());
    else if (a == "--threads")
      threads = std::stoi(next());
    else if (a == "--precision")
      precision = next();
    else if (a == "--profile")  // a chrome://tracing JSON of the timed steps' operators
      profile = next();
    else if (a == "--channels-last")
      channels_last = true;
    else if (a == "--default-malloc")
      default_malloc = true;
    else if (a == "--peak-only")
      peak_only = true;
    else if (a == "--aten-batch-norm")
      aten_bn = true;
    else {
      std::cerr << "detector_bench: unknown argument " << a << "\n";
      return 2;
    }
  }
  // What `airtrack` does at start (core/runtime.hpp); --default-malloc measures without it.
  if (!default_malloc) airtrack::configure_allocator();
  torch::set_num_threads(threads);
  torch::manual_seed(0);
  airtrack::models::set_batch_norm_act_cpu_enabled(!aten_bn);
  if (peak_only) {
    std::cout << "{\"threads\": " << threads << ", " << conv_peaks_json() << "}\n";
    return 0;
  }
  airtrack::models::DetectorOptions o;
  o.backbone.preset = preset;
  airtrack::models::Detector net(o);
  const auto memory_format =
      channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous;
  if (channels_last) airtrack::models::to_channels_last(*net);
  torch::optim::SGD opt(net->parameters(), torch::optim::SGDOptions(0.001).momentum(0.9));
  const std::int64_t h = (crop + 7) / 8, m = 32;
  const torch::Tensor x = torch::rand({batch, 2, crop, crop}).contiguous(memory_format);
  airtrack::losses::DetLossTargets t;
  t.heatmap = torch::zeros({batch, 1, h, h});
  t.heatmap.index_put_({torch::indexing::Slice(), 0, h / 2, h / 2}, 1.0);
  t.index = torch::full({batch, m}, h / 2 * h + h / 2, torch::kInt64);
  t.size = torch::ones({batch, m, 2});
  t.offset = torch::full({batch, m, 2}, 0.5);
  t.track = torch::zeros({batch, m, 2});
  t.log_range = torch::full({batch, m, 1}, 7.0);
  t.reg_mask = torch::zeros({batch, m});
  t.reg_mask.index_put_({torch::indexing::Slice(), 0}, 1.0);
  t.track_mask = t.reg_mask.clone();
  t.range_mask = t.reg_mask.clone();
  const airtrack::Precision p = airtrack::resolve_precision(precision, torch::kCPU, "--precision");
  net->train();
  double forward_s = 0, total_s = 0;
  std::unique_ptr<torch::autograd::profiler::RecordProfile> profiler;
  for (int i = 0; i < warmup + steps; ++i) {
    if (i == warmup && !profile.empty())
      profiler = std::make_unique<torch::autograd::profiler::RecordProfile>(profile);
    const auto t0 = Clock::now();
    airtrack::losses::DetLoss l;
    {  // as train/trainer.cpp run_step: forward and losses under autocast, losses in fp32
      airtrack::AutocastGuard autocast(torch::kCPU, p);
      const auto out = airtrack::models::to_float(net->forward(x));
      l = airtrack::losses::detection_loss(out.heatmap, out.size, out.offset, out.track,
                                           out.log_distance, t);
    }
    const double f = seconds_since(t0);
    opt.zero_grad();
    l.total.backward();
    opt.step();
    if (i >= warmup) forward_s += f, total_s += seconds_since(t0);
  }
  // A training step costs about 3x the forward's FLOPs (forward, grad input, grad weight).
  std::cout << "{\"preset\": \"" << preset << "\", \"batch\": " << batch << ", \"crop\": " << crop
            << ", \"threads\": " << threads
            << ", \"tuned_malloc\": " << (default_malloc ? "false" : "true")
            << ", \"channels_last\": " << (channels_last ? "true" : "false")
            << ", \"precision\": \"" << airtrack::precision_name(p) << "\""
            << ", \"batch_norm\": \"" << (aten_bn ? "aten" : "fused") << "\""
            << ", \"crops_per_s\": " << double(batch * steps) / total_s
            << ", \"forward_s\": " << forward_s / steps << ", \"step_s\": " << total_s / steps
            << ", " << conv_peaks_json() << "}\n";
  return 0;
}
