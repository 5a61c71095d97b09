#include "export/check.hpp"

#include <algorithm>
#include <cstdio>
#include <map>

#include <torch/torch.h>
#include <opencv2/dnn.hpp>

#include "core/error.hpp"

namespace airtrack::exporter {

bool CheckReport::ok() const {
  return !rows.empty() &&
         std::all_of(rows.begin(), rows.end(), [](const OutputCheck& r) { return r.ok; });
}

std::string CheckReport::table() const {
  std::string s;
  char line[256];
  std::snprintf(line, sizeof line, "  %-12s %-8s %-13s %12s %10s %12s  %s\n", "runtime", "input",
                "output", "max|diff|", "scale", "relative", "ok");
  s += line;
  for (const OutputCheck& r : rows) {
    std::snprintf(line, sizeof line, "  %-12s %-8s %-13s %12.3e %10.3g %12.3e  %s%s\n",
                  r.runtime.c_str(), r.input.c_str(), r.output.c_str(), r.max_abs_diff, r.scale,
                  r.relative, r.ok ? "yes" : "NO",
                  r.problem.empty() ? "" : (" " + r.problem).c_str());
    s += line;
  }
  return s;
}

Json CheckReport::to_json() const {
  std::map<std::pair<std::string, std::string>, const OutputCheck*> worst;
  for (const OutputCheck& r : rows) {
    auto& w = worst[{r.runtime, r.output}];
    if (!w || r.relative > w->relative || !r.ok) w = &r;
  }
  Json out = {{"tolerance", tolerance}, {"ok", ok()}, {"worst", Json::array()}};
  std::vector<std::string> inputs;
  for (const OutputCheck& r : rows)
    if (std::find(inputs.begin(), inputs.end(), r.input) == inputs.end()) inputs.push_back(r.input);
  out["inputs"] = inputs;
  for (const auto& [key, r] : worst)
    out["worst"].push_back({{"runtime", r->runtime},
                            {"output", r->output},
                            {"max_abs_diff", r->max_abs_diff},
                            {"scale", r->scale},
                            {"relative", r->relative}});
  return out;
}

void compare_outputs(const std::vector<torch::Tensor>& reference,
                     const std::vector<torch::Tensor>& got, const std::vector<std::string>& names,
                     const std::string& runtime, const std::string& input, CheckReport& report) {
  for (std::size_t i = 0; i < reference.size(); ++i) {
    OutputCheck r;
    r.runtime = runtime;
    r.input = input;
    r.output = i < names.size() ? names[i] : "output" + std::to_string(i);
    const torch::Tensor ref = reference[i].detach().to(torch::kFloat).contiguous();
    r.scale = std::max(1.0, ref.numel() ? ref.abs().max().item<double>() : 0.0);
    if (i >= got.size()) {
      r.problem = "missing";
    } else {
      const torch::Tensor g = got[i].detach().to(torch::kFloat).contiguous();
      if (g.numel() != ref.numel()) {
        r.problem = "shape " + c10::str(g.sizes()) + ", expected " + c10::str(ref.sizes());
      } else if (runtime == "torchscript" && g.sizes() != ref.sizes()) {
        r.problem = "shape " + c10::str(g.sizes()) + ", expected " + c10::str(ref.sizes());
      } else {
        const torch::Tensor d = (g.reshape(-1) - ref.reshape(-1)).abs();
        r.max_abs_diff = d.numel() ? d.max().item<double>() : 0.0;
        // NaN anywhere is a failure, never a pass.
        if (!std::isfinite(r.max_abs_diff)) r.problem = "non-finite difference";
      }
    }
    r.relative = r.max_abs_diff / r.scale;
    r.ok = r.problem.empty() && r.relative <= report.tolerance;
    report.rows.push_back(r);
  }
}

std::vector<torch::Tensor> run_opencv_dnn(const std::string& onnx_file, const torch::Tensor& x,
                                          const std::string& input_name,
                                          const std::vector<std::string>& output_names) {
  try {
    cv::dnn::Net net = cv::dnn::readNetFromONNX(onnx_file);
    net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
    net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
    const torch::Tensor in = x.detach().to(torch::kFloat).contiguous();
    std::vector<int> dims(in.sizes().begin(), in.sizes().end());
    const cv::Mat blob(int(dims.size()), dims.data(), CV_32F, in.data_ptr<float>());
    net.setInput(blob, input_name);
    std::vector<cv::Mat> outs;
    net.forward(outs, std::vector<cv::String>(output_names.begin(), output_names.end()));
    std::vector<torch::Tensor> result;
    for (const cv::Mat& m : outs) {
      const cv::Mat c = m.isContinuous() ? m : m.clone();
      std::vector<std::int64_t> shape;
      for (int d = 0; d < c.dims; ++d) shape.push_back(c.size[d]);
      result.push_back(
          torch::from_blob(const_cast<float*>(c.ptr<float>()), shape, torch::kFloat).clone());
    }
    return result;
  } catch (const cv::Exception& e) {
    std::string what = e.what();
    std::replace(what.begin(), what.end(), '\n', ' ');
    runtime_error(onnx_file + ": OpenCV DNN: " + what);
  }
}

}  // namespace airtrack::exporter
