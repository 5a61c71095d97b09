#pragma once
// Equivalence of the exported files with LibTorch: the eager network, the TorchScript
// module and the ONNX file (run by OpenCV DNN) on the same inputs, output by output.

#include <string>
#include <vector>

#include <torch/types.h>

#include "core/config.hpp"

namespace airtrack::exporter {

/// One output of one runtime on one input, against LibTorch eager.
struct OutputCheck {
  std::string runtime;  ///< "torchscript", "opencv_dnn"
  std::string input;    ///< "random0", "real", ...
  std::string output;   ///< output name
  double max_abs_diff = 0;
  double scale = 1;     ///< max(1, max |reference|)
  double relative = 0;  ///< max_abs_diff / scale
  bool ok = false;      ///< relative <= tolerance and the shapes agree
  std::string problem;  ///< why not ok beyond the figures (a shape mismatch), else empty
};

struct CheckReport {
  double tolerance = 1e-4;
  std::vector<OutputCheck> rows;
  bool ok() const;
  /// One line per row: runtime, input, output, max |diff|, scale, relative, ok.
  std::string table() const;
  /// The worst row per runtime and output (for the manifest).
  Json to_json() const;
};

/// `got` against `reference`, output by output (same count; each the same number of elements
/// and, for TorchScript, the same shape), appended to `report`.
void compare_outputs(const std::vector<torch::Tensor>& reference,
                     const std::vector<torch::Tensor>& got, const std::vector<std::string>& names,
                     const std::string& runtime, const std::string& input, CheckReport& report);

/// Runs an ONNX file with OpenCV DNN (cv::dnn::readNetFromONNX, OpenCV's own CPU backend):
/// `x` [N, C, H, W] float32 fed to `input_name`; the outputs `output_names`, in order, as flat
/// float tensors reshaped to OpenCV's blob shape. A runtime Error naming the file when OpenCV
/// cannot read or run it.
std::vector<torch::Tensor> run_opencv_dnn(const std::string& onnx_file, const torch::Tensor& x,
                                          const std::string& input_name,
                                          const std::vector<std::string>& output_names);

}  // namespace airtrack::exporter
