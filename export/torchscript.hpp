#pragma once
// TorchScript from the C++ frontend modules: the
// module's parameters and buffers are mirrored into a torch::jit::Module (the same tensor
// objects, names with '.' replaced by '_'), the forward is traced on an example input, and the
// traced graph becomes the jit module's `forward`. The file loads with torch::jit::load (C++)
// and torch.jit.load (Python). Tracing records one path through the network: the shapes of the
// example input are baked in (slices, upsampling sizes), so the file is for that input size.

#include <functional>
#include <map>
#include <string>
#include <vector>

#include <torch/csrc/jit/api/module.h>
#include <torch/nn/module.h>

namespace airtrack::exporter {

/// The tensors a network hands back, in the order the files use (a tuple in TorchScript, the
/// graph outputs in ONNX).
using ForwardFn = std::function<std::vector<torch::Tensor>(const torch::Tensor&)>;

/// Traces `forward` (which must read only `module`'s parameters and buffers) on `example`
/// with the module in eval mode (it is left in eval mode) and without gradients. The result's
/// `forward(x)` returns a tuple of the outputs of `forward`, in order. `class_name` names the
/// TorchScript class (`airtrack.Detector`); `attribute_paths`, when given, receives jit attribute
/// name -> frontend path ("backbone_conv1_weight" -> "backbone.conv1.weight"), which the ONNX
/// writer uses to name modules in its errors. A runtime Error when two parameter names collide
/// once the dots are replaced, or when tracing fails.
torch::jit::Module trace_module(torch::nn::Module& module, const ForwardFn& forward,
                                const torch::Tensor& example, const std::string& class_name,
                                std::map<std::string, std::string>* attribute_paths = nullptr);

/// Runs a traced module (or one loaded from a file) on `x`: the tuple's tensors, in order (a
/// single tensor output gives one).
std::vector<torch::Tensor> run_torchscript(torch::jit::Module& module, const torch::Tensor& x);

/// The jit name of a frontend parameter or buffer path: "backbone.conv1.weight" ->
/// "backbone_conv1_weight".
std::string jit_attribute_name(const std::string& path);

}  // namespace airtrack::exporter
