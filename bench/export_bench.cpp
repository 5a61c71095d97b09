// Inference time of the exported networks at the paper's sizes, under LibTorch eager,
// TorchScript (the traced file, loaded back) and OpenCV DNN (the ONNX file), same process, same
// threads. Writes the ONNX files and the inputs it used into --out, so bench/export.sh can time
// ONNX Runtime (node) on the same files. Random weights (timing does not depend on them).
//
//   export_bench --out DIR [--threads 2] [--reps 2] [--warmup 1] [--only flownet,primary,...]
// Prints one JSON object: {name: {shape, eager_s, torchscript_s, opencv_dnn_s, max_rel_diff}}.
#include <chrono>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include <torch/script.h>
#include <torch/torch.h>
#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>

#include "bench/timing.hpp"
#include "core/config.hpp"
#include "core/fs.hpp"
#include "core/runtime.hpp"
#include "export/check.hpp"
#include "export/network.hpp"
#include "export/onnx.hpp"
#include "export/torchscript.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"

namespace {

using namespace airtrack;

using bench::mean_seconds;

}  // namespace

int main(int argc, char** argv) {
  std::string out = "/tmp/export_bench", only;
  int threads = 2, reps = 2, warmup = 1;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i], v = argv[i + 1];
    if (a == "--out")
      out = v;
    else if (a == "--threads")
      threads = std::stoi(v);
    else if (a == "--reps")
      reps = std::stoi(v);
    else if (a == "--warmup")
      warmup = std::stoi(v);
    else if (a == "--only")
      only = v;
    else {
      std::cerr << "export_bench: unknown option " << a << "\n";
      return 2;
    }
  }
  // What `airtrack` does at start (core/runtime.hpp): without the caching allocator, LibTorch
  // eager page-faults every full-frame activation again (4x slower at 2448x2048 here).
  configure_allocator();
  torch::set_num_threads(threads);
  cv::setNumThreads(threads);
  fs::create_directories(out);
  torch::manual_seed(0);

  struct Case {
    std::string name;
    std::shared_ptr<torch::nn::Module> module;
    std::string kind;
    std::vector<std::int64_t> shape;
  };
  std::vector<Case> cases;
  // FlowNet (ResNet-34) on the 2048x1280 alignment crop of a 2448x2048 frame (align configs use
  // the crop at scale 1); the primary (W18-small-v2) on the full frame; the secondary (W32, head
  // 128 as configs/detect/paper_secondary.json) on K = 4 crops of 512x512; the classifier
  // (ResNet-18) on a batch of 8 crops of 64x64 (configs/classify default crop size).
  cases.push_back(
      {"flownet", models::FlowNet(models::FlowNetOptions{}).ptr(), "flownet", {1, 2, 1280, 2048}});
  {
    models::DetectorOptions o;
    o.backbone.preset = "w18_small_v2";
    cases.push_back({"primary", models::Detector(o).ptr(), "detector", {1, 2, 2048, 2448}});
  }
  {
    models::DetectorOptions o;
    o.backbone.preset = "w32";
    o.head.head_channels = 128;
    cases.push_back({"secondary", models::Detector(o).ptr(), "detector", {4, 2, 512, 512}});
  }
  cases.push_back({"classifier",
                   models::SecondaryClassifier(models::ClassifierOptions{}).ptr(),
                   "classifier",
                   {8, 2, 64, 64}});

  Json result = Json::object();
  for (Case& c : cases) {
    if (!only.empty() && ("," + only + ",").find("," + c.name + ",") == std::string::npos) continue;
    exporter::ExportNet net = exporter::describe(c.module, c.kind);
    const torch::Tensor x = torch::rand(c.shape);
    std::vector<std::string> names;
    for (const auto& s : net.outputs) names.push_back(s.name);
    torch::NoGradGuard no_grad;

    std::vector<torch::Tensor> ref;
    const double eager = mean_seconds([&] { ref = net.forward(x); }, warmup, reps);

    std::map<std::string, std::string> paths;
    torch::jit::Module jit =
        exporter::trace_module(*net.module, net.forward, x, net.class_name, &paths);
    std::ostringstream bytes;
    jit.save(bytes);
    write_file_atomic(fs::path(out) / (c.name + ".pt"), bytes.str(), false);
    torch::jit::Module ts = torch::jit::load((fs::path(out) / (c.name + ".pt")).string());
    ts.eval();
    std::vector<torch::Tensor> ts_out;
    const double script =
        mean_seconds([&] { ts_out = exporter::run_torchscript(ts, x); }, warmup, reps);

    exporter::OnnxOptions oo;
    oo.graph_name = c.name;
    oo.output_names = names;
    oo.attribute_paths = paths;
    const fs::path onnx_file = fs::path(out) / (c.name + ".onnx");
    write_file_atomic(onnx_file, exporter::to_onnx(jit, oo), false);
    // OpenCV DNN: the net read once, then forward timed (the first forward allocates).
    cv::dnn::Net dnn_net = cv::dnn::readNetFromONNX(onnx_file.string());
    dnn_net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
    std::vector<int> dims(c.shape.begin(), c.shape.end());
    const torch::Tensor xc = x.contiguous();
    const cv::Mat blob(int(dims.size()), dims.data(), CV_32F, xc.data_ptr<float>());
    std::vector<cv::Mat> mats;
    const double dnn = mean_seconds(
        [&] {
          dnn_net.setInput(blob, "x");
          dnn_net.forward(mats, std::vector<cv::String>(names.begin(), names.end()));
        },
        warmup, reps);
    std::vector<torch::Tensor> cv_out;
    for (const cv::Mat& m : mats)
      cv_out.push_back(
          torch::from_blob(const_cast<float*>(m.ptr<float>()), {(long)m.total()}, torch::kFloat)
              .clone());

    exporter::CheckReport report;
    exporter::compare_outputs(ref, ts_out, names, "torchscript", "random", report);
    exporter::compare_outputs(ref, cv_out, names, "opencv_dnn", "random", report);
    double worst = 0;
    for (const auto& r : report.rows) worst = std::max(worst, r.relative);
    write_file_atomic(
        fs::path(out) / (c.name + ".x.f32"),
        std::string_view(static_cast<const char*>(xc.data_ptr()), xc.numel() * sizeof(float)),
        false);
    result[c.name] = {{"shape", c.shape},    {"eager_s", eager},      {"torchscript_s", script},
                      {"opencv_dnn_s", dnn}, {"max_rel_diff", worst}, {"reps", reps},
                      {"warmup", warmup}};
    std::cerr << c.name << ": " << result[c.name].dump() << "\n";
  }
  std::cout << result.dump() << "\n";
  return 0;
}
