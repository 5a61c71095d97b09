#pragma once
// How the chain's networks run at inference: the precision (core/precision.hpp,
// autocast with fp32 weights) and the memory format (channels-last: NHWC strides, the layout
// oneDNN's convolutions use without reorders). A forward run through `infer` returns fp32 maps
// whatever the precision, so decoding, scores and thresholds stay fp32.
//
// Batch norm is folded into the convolutions (models/batchnorm.hpp) when a network is prepared,
// as torch.jit.freeze does for TorchScript, while the eager modules keep taking any input size.
//
// Measured at 2448x2048 on the primary (bench/inference.sh, docs/BENCHMARKS.md): channels-last
// and bf16 together run the forward about 2.5x faster than fp32 NCHW here.

#include <string>
#include <utility>

#include <c10/core/Device.h>
#include <torch/nn/module.h>
#include <torch/types.h>

#include "core/config.hpp"
#include "core/precision.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"

namespace airtrack::models {

/// The config block (`inference`) of the jobs that run networks without training them.
struct InferenceConfig {
  /// auto | fp32 | bf16 | fp16 (CUDA): core/precision.hpp resolve_precision.
  std::string precision = "auto";
  bool channels_last = true;
  /// Fold batch norm into the preceding convs when the networks are loaded.
  bool fold_batchnorm = true;

  template <class V>
  void fields(V& v) {
    v("precision", precision, config::one_of({"auto", "fp32", "bf16", "fp16"}));
    v("channels_last", channels_last);
    v("fold_batchnorm", fold_batchnorm);
  }
};

/// An InferenceConfig resolved for a device.
struct Inference {
  /// fp32, NCHW, batch norm folded on `device` (implicit: a device alone means the plain
  /// forward there).
  Inference(c10::Device device = c10::Device(c10::kCPU), Precision precision = Precision::kFp32,
            bool channels_last = false, bool fold_batchnorm = true)
      : device(device),
        precision(precision),
        channels_last(channels_last),
        fold_batchnorm(fold_batchnorm) {}

  c10::Device device;
  Precision precision;
  bool channels_last;
  bool fold_batchnorm;

  /// Resolves `config` on `device` (a config Error naming `field`.precision for a bad value).
  static Inference resolve(const InferenceConfig& config, c10::Device device,
                           const std::string& field = "inference");
  /// "bf16, channels-last, BN folded on cpu" (for logs and reports).
  std::string describe() const;
};

/// Converts every 4-D parameter and buffer of `module` to channels-last memory (NHWC strides;
/// same shapes and values); the convolutions then produce channels-last activations. Measured
/// on HRNet training here (docs/bench/detector.md): faster in bf16 (3.90 against 3.65 crops/s
/// NCHW), slower in fp32 (1.98 against 2.33), because batch norm is slow in that layout.
void to_channels_last(torch::nn::Module& module);

/// `t` (4-D) with channels-last strides, also where a size-1 dimension makes the layout
/// ambiguous: `contiguous(ChannelsLast)` leaves a [N, 1, H, W] tensor with its NCHW strides
/// (both layouts are contiguous), and oneDNN then runs a convolution on it, and every layer
/// after it, in NCHW (FlowNet's 1-channel stem: its output, then each add and ReLU of
/// layer1 mixing the two layouts). 1-D to 3-D and 5-D tensors are returned as they are.
torch::Tensor channels_last(const torch::Tensor& t);

/// Readies an inference-only copy of a network: moves `module` to the device, with
/// channels_last its 4-D weights to channels-last, eval mode, with fold_batchnorm its batch
/// norm folded into its convs (it can no longer be trained), and at bf16 / fp16 its conv and
/// linear weights cast to that dtype (what autocast would cast them to on every forward; the
/// net then runs under `infer`'s autocast only).
void prepare(torch::nn::Module& module, const Inference& inference);

/// `x` on the device in the memory format (a 4-D tensor; others only moved).
torch::Tensor prepare_input(const torch::Tensor& x, const Inference& inference);

/// fp32 copies of lower-precision outputs (fp32 ones as they are), in the default layout.
torch::Tensor to_float(const torch::Tensor& t);
DetectorOutput to_float(DetectorOutput o);
FlowNetOutput to_float(FlowNetOutput o);

/// forward(prepare_input(x)) under the precision's autocast, without gradients, its outputs as
/// the network gives them (the precision's dtype, the memory format): for maps that go into
/// the network again (FlowNet's frame features).
template <class F>
auto infer_raw(const Inference& inference, F&& forward, const torch::Tensor& x) {
  torch::NoGradGuard no_grad;
  const torch::Tensor input = prepare_input(x, inference);
  AutocastGuard autocast(inference.device, inference.precision);
  return std::forward<F>(forward)(input);
}

/// infer_raw with fp32 outputs in the default layout.
template <class F>
auto infer(const Inference& inference, F&& forward, const torch::Tensor& x) {
  return to_float(infer_raw(inference, std::forward<F>(forward), x));
}

}  // namespace airtrack::models
