#pragma once
// ONNX from a traced network (LibTorch has no ONNX exporter without Python, so the ModelProto is
// written here with the onnx library). The writer walks the traced graph node by node and maps each
// op; what it cannot map is an error naming the op and the module it sits in, never a file that
// computes something else. Static shapes (the traced input's), opset 11 to 13, weights as
// initializers.
//
// Ops mapped (traced aten op -> ONNX):
//   _convolution / conv2d -> Conv; a batch_norm (eval) right after a conv is folded into the
//   conv's weights and bias (w' = w g / sqrt(v + eps), b' = (b - m) g / sqrt(v + eps) + beta),
//   any other -> BatchNormalization; relu -> Relu; sigmoid -> Sigmoid; sqrt -> Sqrt; softmax
//   -> Softmax (before opset 13, between two Transposes for an axis other than the last);
//   constant_pad_nd -> Pad (constant
//   mode, pads and value as initializers); add / sub / mul / div
//   (tensor or scalar, alpha 1) -> Add / Sub / Mul / Div; max_pool2d -> MaxPool; avg_pool2d ->
//   AveragePool; adaptive_avg_pool2d to 1x1 and mean over (2, 3) -> GlobalAveragePool (+
//   Flatten without keepdim); other means -> ReduceMean; std -> ReduceMean, Sub, Mul,
//   ReduceMean, Sqrt; clamp / clamp_min -> Relu, Add, Sub (OpenCV DNN 4.6 reads no opset-11 Clip);
//   upsample_nearest2d with integer factors ->
//   Resize (nearest, asymmetric, floor: PyTorch's nearest); slice -> nothing when it keeps the
//   whole axis, else Slice; cat -> Concat; linear -> Gemm (transB); flatten -> Flatten;
//   squeeze / unsqueeze / view / reshape -> Reshape (to the static shape; OpenCV DNN 4.6 reads
//   no opset-13 Squeeze);
//   contiguous / clone / detach / dropout (eval) -> nothing.

#include <map>
#include <string>
#include <vector>

#include <torch/csrc/jit/api/module.h>

namespace airtrack::exporter {

struct OnnxOptions {
  int opset = 13;                         ///< 11, 12 or 13
  std::string graph_name = "airtrack";    ///< ONNX graph name
  std::string input_name = "x";           ///< the one graph input
  std::vector<std::string> output_names;  ///< one per traced output, in order
  /// jit attribute name -> frontend path (from trace_module), for module names in errors.
  std::map<std::string, std::string> attribute_paths;
};

/// The serialised ModelProto of `traced`'s forward (a graph from trace_module: input 0 = self,
/// input 1 = the tensor, one tuple output). Every file it returns has passed
/// onnx::checker::check_model. A runtime Error for an op it cannot map:
/// `ONNX export of detector: unsupported op aten::elu (node 7, module backbone.layer1.0, after
/// backbone.layer1.0.bn1.weight)`, or for an unsupported form of a mapped op (a transposed
/// conv, a non-integer upsampling factor).
std::string to_onnx(const torch::jit::Module& traced, const OnnxOptions& options);

/// onnx::checker::check_model on a serialised model; a runtime Error naming `where` and the
/// checker's message.
void check_onnx(const std::string& bytes, const std::string& where);

/// Op types of the nodes of a serialised model, in order (for tests and reports).
std::vector<std::string> onnx_op_types(const std::string& bytes);

}  // namespace airtrack::exporter
