// export/: TorchScript and ONNX files of the three networks (tiny presets) equal to LibTorch,
// BatchNorm folding on a hand-computed conv, the unsupported-op error, and the manifests.
#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <torch/script.h>
#include <torch/torch.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "export/bundle_runtime.hpp"
#include "export/check.hpp"
#include "export/exporter.hpp"
#include "export/network.hpp"
#include "export/onnx.hpp"
#include "export/torchscript.hpp"
#include "models/classifier.hpp"
#include "models/detector.hpp"
#include "models/flownet.hpp"
#include "train/align_job.hpp"
#include "train/classify_job.hpp"
#include "train/detect_job.hpp"

namespace airtrack::exporter {
namespace {

/// Random BatchNorm statistics and affine parameters, so that folding BN into the convs is
/// exercised (fresh BNs have mean 0, var 1, gamma 1, beta 0).
void randomise_batch_norms(torch::nn::Module& m) {
  torch::NoGradGuard g;
  for (const auto& b : m.named_buffers()) {
    if (b.key().find("running_mean") != std::string::npos) b.value().uniform_(-0.2, 0.2);
    if (b.key().find("running_var") != std::string::npos) b.value().uniform_(0.5, 2.0);
  }
  for (const auto& p : m.named_parameters()) {
    if (p.key().find("bn") != std::string::npos || p.key().find(".1.") != std::string::npos)
      if (p.value().dim() == 1) p.value().uniform_(0.5, 1.5);
    // The classifier's fc starts at N(0, 0.01): too small for its logit to show the trunk.
    if (p.key() == "fc.weight") p.value().normal_(0.0, 0.5);
  }
}

models::FlowNetOptions tiny_flownet() {  // the presets' form: correlation, local contrast
  models::FlowNetOptions o;
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {8, 16, 16, 32};
  o.trunk.stem_channels = 8;
  o.head_channels = 16;
  o.matching = "correlation";
  o.input_norm = "local";
  o.contrast_window = 15;
  o.max_displacement = 2;
  o.feature_channels = 8;
  return o;
}
models::DetectorOptions tiny_detector() {
  models::DetectorOptions o;
  o.backbone.preset = "tiny";
  o.head.head_channels = 8;
  return o;
}
models::ClassifierOptions tiny_classifier() {
  models::ClassifierOptions o;
  o.trunk.blocks = {1, 1, 1, 1};
  o.trunk.widths = {4, 8, 8, 16};
  o.trunk.stem_channels = 4;
  return o;
}

ExportNet tiny(const std::string& kind) {
  torch::manual_seed(3);
  std::shared_ptr<torch::nn::Module> m;
  if (kind == "flownet") m = models::FlowNet(tiny_flownet()).ptr();
  if (kind == "detector") m = models::Detector(tiny_detector()).ptr();
  if (kind == "classifier") m = models::SecondaryClassifier(tiny_classifier()).ptr();
  randomise_batch_norms(*m);
  return describe(m, kind);
}

double max_diff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.reshape(-1) - b.reshape(-1)).abs().max().item<double>();
}

class ExportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("airtrack_export_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

struct Case {
  const char* kind;
  std::vector<std::int64_t> input;
  std::vector<std::vector<std::int64_t>> outputs;
};
const std::vector<Case> kCases = {
    {"flownet", {1, 2, 64, 96}, {{1, 2, 2, 3}, {1, 1, 2, 3}}},
    {"detector",
     {1, 2, 64, 96},
     {{1, 1, 8, 12}, {1, 2, 8, 12}, {1, 2, 8, 12}, {1, 2, 8, 12}, {1, 1, 8, 12}}},
    {"classifier", {3, 2, 32, 32}, {{3}}},
};

TEST_F(ExportTest, TorchScriptOfEveryNetworkEqualsLibTorchAfterSaveAndLoad) {
  for (const Case& c : kCases) {
    SCOPED_TRACE(c.kind);
    ExportNet net = tiny(c.kind);
    torch::manual_seed(5);
    const torch::Tensor x = torch::rand(c.input), x2 = torch::rand(c.input);
    torch::jit::Module jit = trace_module(*net.module, net.forward, x, net.class_name);
    std::stringstream file;
    jit.save(file);
    torch::jit::Module loaded = torch::jit::load(file);
    torch::NoGradGuard g;
    for (const torch::Tensor& in : {x, x2}) {  // x2: not the tracing example
      const auto ref = net.forward(in);
      const auto got = run_torchscript(loaded, in);
      ASSERT_EQ(got.size(), c.outputs.size());
      for (std::size_t k = 0; k < got.size(); ++k) {
        EXPECT_EQ(got[k].sizes().vec(), c.outputs[k]) << k;
        // Float rounding only: eager inference on the CPU runs FlowNet's kernels
        // (models/correlation.hpp, models/cpu_kernels.hpp), the graph the ATen operators.
        const double scale = std::max(1.0, ref[k].abs().max().item<double>());
        EXPECT_LE(max_diff(got[k], ref[k]), 1e-6 * scale) << net.outputs[k].name;
      }
    }
  }
}

/// `net` traced on `x` and written as ONNX at `opset`.
std::string onnx_of(ExportNet& net, const torch::Tensor& x, int opset) {
  std::map<std::string, std::string> paths;
  torch::jit::Module jit = trace_module(*net.module, net.forward, x, net.class_name, &paths);
  OnnxOptions o;
  o.opset = opset;
  o.graph_name = net.kind;
  for (const auto& s : net.outputs) o.output_names.push_back(s.name);
  o.attribute_paths = paths;
  return to_onnx(jit, o);
}

std::vector<std::string> output_names(const ExportNet& net) {
  std::vector<std::string> names;
  for (const auto& s : net.outputs) names.push_back(s.name);
  return names;
}

TEST_F(ExportTest, OnnxOfEveryNetworkRunByOpenCvDnnEqualsLibTorch) {
  for (int opset : {11, 13}) {
    for (const Case& c : kCases) {
      SCOPED_TRACE(std::string(c.kind) + " opset " + std::to_string(opset));
      ExportNet net = tiny(c.kind);
      torch::manual_seed(6);
      const torch::Tensor x = torch::rand(c.input);
      const std::string bytes = onnx_of(net, x, opset);
      const std::vector<std::string> names = output_names(net);
      const std::vector<std::string> ops = onnx_op_types(bytes);
      // BatchNorm is folded into the convs: no BatchNormalization node is left.
      EXPECT_EQ(std::count(ops.begin(), ops.end(), "BatchNormalization"), 0);
      EXPECT_GT(std::count(ops.begin(), ops.end(), "Conv"), 5);
      if (std::string(c.kind) == "detector") {
        EXPECT_GT(std::count(ops.begin(), ops.end(), "Resize"), 0);
        EXPECT_EQ(std::count(ops.begin(), ops.end(), "AveragePool"), 1);
        EXPECT_EQ(std::count(ops.begin(), ops.end(), "Concat"), 1);
      }
      if (std::string(c.kind) == "classifier") {
        EXPECT_EQ(std::count(ops.begin(), ops.end(), "GlobalAveragePool"), 1);
        EXPECT_EQ(std::count(ops.begin(), ops.end(), "Gemm"), 1);
      }
      const fs::path file = dir_ / (std::string(c.kind) + ".onnx");
      write_file_atomic(file, bytes);
      torch::NoGradGuard g;
      const auto ref = net.forward(x);
      const auto got = run_opencv_dnn(file.string(), x, "x", names);
      ASSERT_EQ(got.size(), ref.size());
      for (std::size_t k = 0; k < got.size(); ++k) {
        ASSERT_EQ(got[k].numel(), ref[k].numel()) << names[k];
        const double scale = std::max(1.0, ref[k].abs().max().item<double>());
        EXPECT_LE(max_diff(got[k], ref[k]) / scale, 1e-4) << names[k];
      }
    }
  }
}

/// `net` to ONNX and through OpenCV DNN on `x`: the worst relative difference from LibTorch.
double onnx_relative_diff(ExportNet& net, const torch::Tensor& x, int opset = 13) {
  const std::vector<std::string> names = output_names(net);
  const fs::path file =
      fs::temp_directory_path() / ("airtrack_export_test_" + std::to_string(::getpid()) + ".onnx");
  write_file_atomic(file, onnx_of(net, x, opset));
  torch::NoGradGuard g;
  const auto ref = net.forward(x);
  const auto got = run_opencv_dnn(file.string(), x, "x", names);
  fs::remove(file);
  double worst = 0;
  for (std::size_t k = 0; k < ref.size(); ++k) {
    EXPECT_EQ(got.at(k).numel(), ref[k].numel()) << names[k];
    worst = std::max(worst,
                     max_diff(got[k], ref[k]) / std::max(1.0, ref[k].abs().max().item<double>()));
  }
  return worst;
}

TEST_F(ExportTest, OnnxOfThePaperPresetsAndOddSizesEqualsLibTorch) {
  torch::manual_seed(9);
  // The paper's primary (w18_small_v2) and secondary (w32) presets, at 64x64 (w18 is
  // w18_small_v2 with more blocks of the same ops).
  for (const char* preset : {"w18_small_v2", "w32"}) {
    SCOPED_TRACE(preset);
    models::DetectorOptions o;
    o.backbone.preset = preset;
    models::Detector d(o);
    randomise_batch_norms(*d);
    ExportNet net = describe(d.ptr(), "detector");
    EXPECT_LE(onnx_relative_diff(net, torch::rand({1, 2, 64, 64})), 1e-4);
  }
  // Odd sizes: 68x100 gives a 17x25 stride-4 branch, so the ceil-mode average pool has a
  // one-row window and the upsampled branches are sliced.
  {
    ExportNet net = tiny("detector");
    EXPECT_LE(onnx_relative_diff(net, torch::rand({1, 2, 68, 100}), 11), 1e-4);
  }
  // Full-width ResNet-34 FlowNet on the stack (the paper preset; input_norm "fixed";
  // "per_sample" maps to ONNX but OpenCV DNN 4.6 does not broadcast its [N,1,1,1] statistics,
  // so its export stops at the check: export/README.md).
  {
    models::FlowNetOptions o;
    models::FlowNet f(o);
    randomise_batch_norms(*f);
    ExportNet net = describe(f.ptr(), "flownet");
    EXPECT_LE(onnx_relative_diff(net, torch::rand({2, 2, 64, 64})), 1e-4);
  }
  // Full-width ResNet-18 classifier.
  {
    models::SecondaryClassifier c(models::ClassifierOptions{});
    randomise_batch_norms(*c);
    ExportNet net = describe(c.ptr(), "classifier");
    EXPECT_LE(onnx_relative_diff(net, torch::rand({4, 2, 64, 64})), 1e-4);
  }
}

/// conv 1x1 (w 2, b 1) then BN (gamma 3, beta 0.5, mean 1, var 3, eps 1):
/// ((2x + 1) - 1) * 3 / sqrt(3 + 1) + 0.5 = 3x + 0.5.
struct ConvBnImpl : torch::nn::Module {
  ConvBnImpl() {
    conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(1, 1, 1)));
    bn = register_module("bn", torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(1).eps(1.0)));
    torch::NoGradGuard g;
    conv->weight.fill_(2.0);
    conv->bias.fill_(1.0);
    bn->weight.fill_(3.0);
    bn->bias.fill_(0.5);
    bn->running_mean.fill_(1.0);
    bn->running_var.fill_(3.0);
  }
  torch::Tensor forward(const torch::Tensor& x) { return bn(conv(x)); }
  torch::nn::Conv2d conv{nullptr};
  torch::nn::BatchNorm2d bn{nullptr};
};
TORCH_MODULE(ConvBn);

TEST_F(ExportTest, BatchNormFoldedIntoConvGivesTheHandComputedValues) {
  ConvBn m;
  m->eval();
  const torch::Tensor x = torch::tensor({1.0f, 2.0f, 3.0f, 4.0f}).view({1, 1, 2, 2});
  ForwardFn fwd = [m](const torch::Tensor& in) mutable -> std::vector<torch::Tensor> {
    return {m->forward(in)};
  };
  torch::jit::Module jit = trace_module(*m, fwd, x, "airtrack.ConvBn");
  OnnxOptions o;
  o.graph_name = "convbn";
  o.output_names = {"y"};
  const std::string bytes = to_onnx(jit, o);
  EXPECT_EQ(onnx_op_types(bytes), std::vector<std::string>{"Conv"});
  const fs::path file = dir_ / "convbn.onnx";
  write_file_atomic(file, bytes);
  const torch::Tensor y = run_opencv_dnn(file.string(), x, "x", {"y"}).at(0).reshape(-1);
  const std::vector<float> expected{3.5f, 6.5f, 9.5f, 12.5f};
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(y[i].item<float>(), expected[i], 1e-6) << i;
}

/// A conv named `stem`, then an op the writer does not map (ELU).
struct EluNetImpl : torch::nn::Module {
  EluNetImpl() {
    stem = register_module("stem", torch::nn::Conv2d(torch::nn::Conv2dOptions(2, 4, 3)));
  }
  torch::Tensor forward(const torch::Tensor& x) { return torch::elu(stem(x)); }
  torch::nn::Conv2d stem{nullptr};
};
TORCH_MODULE(EluNet);

TEST_F(ExportTest, UnsupportedOpIsAnErrorNamingTheOpAndTheModule) {
  EluNet m;
  const torch::Tensor x = torch::rand({1, 2, 8, 8});
  ForwardFn fwd = [m](const torch::Tensor& in) mutable -> std::vector<torch::Tensor> {
    return {m->forward(in)};
  };
  std::map<std::string, std::string> paths;
  torch::jit::Module jit = trace_module(*m, fwd, x, "airtrack.EluNet", &paths);
  OnnxOptions o;
  o.graph_name = "elunet";
  o.attribute_paths = paths;
  try {
    to_onnx(jit, o);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("ONNX export of elunet: unsupported op aten::elu"), std::string::npos)
        << what;
    EXPECT_NE(what.find("module stem"), std::string::npos) << what;
    EXPECT_NE(what.find("stem.weight"), std::string::npos) << what;
  }
}

TEST_F(ExportTest, Sha256OfKnownBytes) {
  write_file_atomic(dir_ / "abc", "abc");
  EXPECT_EQ(sha256_file(dir_ / "abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

TEST_F(ExportTest, ParseSize) {
  EXPECT_EQ(parse_size("512x640", "--input-size"),
            std::make_pair(std::int64_t(512), std::int64_t(640)));
  for (const char* bad : {"512", "x640", "512x", "0x3", "5x-3", "axb", "5x6x7"}) {
    try {
      parse_size(bad, "--input-size");
      ADD_FAILURE() << bad;
    } catch (const Error& e) {
      EXPECT_EQ(e.exit_code(), 2);
      EXPECT_NE(std::string(e.what()).find(std::string("--input-size: '") + bad + "'"),
                std::string::npos)
          << e.what();
    }
  }
}

/// A `train classify` checkpoint of the tiny classifier with operating threshold 0.37.
fs::path write_classifier_checkpoint(const fs::path& file, int crop_size) {
  recipe::ClassifyConfig cc;
  cc.model = tiny_classifier();
  cc.crops.size = crop_size;
  torch::manual_seed(4);
  models::SecondaryClassifier net(cc.model);
  randomise_batch_norms(*net);
  fs::create_directories(file.parent_path());
  models::save_checkpoint_file(
      file, *net, nullptr,
      models::CheckpointInfo{"classify", recipe::ClassifyConfig::kVersion, config::to_json(cc), 30,
                             0.2, Json{{"operating", {{"threshold", 0.37}, {"step", 30}}}}});
  return file;
}

/// A `train align` checkpoint of the tiny FlowNet (64x64 training patches).
fs::path write_flownet_checkpoint(const fs::path& file) {
  recipe::AlignConfig ac;
  ac.model = tiny_flownet();
  ac.sample.patch_width = ac.sample.patch_height = 64;
  torch::manual_seed(7);
  models::FlowNet net(ac.model);
  randomise_batch_norms(*net);
  fs::create_directories(file.parent_path());
  models::save_checkpoint_file(
      file, *net, nullptr,
      models::CheckpointInfo{"align", recipe::AlignConfig::kVersion, config::to_json(ac), 20, 1.0,
                             Json::object()});
  return file;
}

TEST_F(ExportTest, CheckpointExportWritesCheckedFilesAndManifest) {
  const fs::path ckpt = write_classifier_checkpoint(dir_ / "cls" / "best.pt", 32);
  ExportOptions o;
  o.batch = 2;
  const ExportedModel m = export_checkpoint(ckpt, dir_ / "out", o);
  EXPECT_TRUE(m.check.ok()) << m.check.table();
  // 3 inputs (2 random + none real) x 2 runtimes x 1 output.
  EXPECT_EQ(m.check.rows.size(), 4u);
  for (const char* f : {"classifier.pt", "classifier.onnx", "manifest.json",
                        "reference/classifier.x.f32", "reference/classifier.logit.f32"})
    EXPECT_TRUE(fs::is_regular_file(dir_ / "out" / f)) << f;
  EXPECT_EQ(fs::file_size(dir_ / "out" / "reference/classifier.x.f32"), 2u * 2 * 32 * 32 * 4);
  for (const auto& e : fs::recursive_directory_iterator(dir_ / "out"))
    EXPECT_NE(e.path().extension(), ".tmp") << e.path();  // no temporaries left

  const Json j = Json::parse(read_file(dir_ / "out" / "manifest.json"));
  ASSERT_EQ(j["models"].size(), 1u);
  const Json& e = j["models"][0];
  EXPECT_EQ(e["name"], "classifier");
  EXPECT_EQ(e["kind"], "classifier");
  EXPECT_EQ(e["onnx"], "classifier.onnx");
  EXPECT_EQ(e["torchscript"], "classifier.pt");
  EXPECT_EQ(e["step"], 30);
  EXPECT_EQ(e["inputs"][0]["name"], "x");
  EXPECT_EQ(e["inputs"][0]["shape"], Json({2, 2, 32, 32}));
  EXPECT_EQ(e["outputs"][0]["name"], "logit");
  EXPECT_EQ(e["outputs"][0]["shape"], Json({2}));
  EXPECT_DOUBLE_EQ(e["thresholds"]["operating"].get<double>(), 0.37);
  EXPECT_EQ(e["config"]["crops"]["size"], 32);
  EXPECT_EQ(e["files"]["classifier.onnx"]["sha256"], sha256_file(dir_ / "out" / "classifier.onnx"));
  EXPECT_EQ(e["files"]["classifier.pt"]["bytes"], fs::file_size(dir_ / "out" / "classifier.pt"));
  EXPECT_TRUE(e["equivalence"]["ok"].get<bool>());

  // The saved TorchScript file reproduces the reference outputs the manifest points to.
  torch::jit::Module ts = torch::jit::load((dir_ / "out" / "classifier.pt").string());
  const std::string xin = read_file(dir_ / "out" / "reference/classifier.x.f32");
  const std::string yref = read_file(dir_ / "out" / "reference/classifier.logit.f32");
  const torch::Tensor x =
      torch::from_blob(const_cast<char*>(xin.data()), {2, 2, 32, 32}, torch::kFloat).clone();
  const torch::Tensor y =
      torch::from_blob(const_cast<char*>(yref.data()), {2}, torch::kFloat).clone();
  EXPECT_LE(max_diff(run_torchscript(ts, x).at(0), y), 1e-6);
}

TEST_F(ExportTest, FailedCheckLeavesNoFiles) {
  const fs::path ckpt = write_flownet_checkpoint(dir_ / "align" / "best.pt");
  ExportOptions o;
  o.format = "onnx";
  o.tolerance = 1e-30;  // below float rounding: OpenCV's folded convs cannot meet it
  try {
    export_checkpoint(ckpt, dir_ / "out", o);
    FAIL() << "expected the check to fail";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("export flownet: the exported model differs from "
                                         "LibTorch: opencv_dnn "),
              std::string::npos)
        << e.what();
  }
  EXPECT_TRUE(fs::is_empty(dir_ / "out"));
}

TEST_F(ExportTest, BadOptionsAreUsageErrorsNamingTheOption) {
  const fs::path ckpt = write_classifier_checkpoint(dir_ / "cls" / "best.pt", 32);
  auto message = [&](ExportOptions o) -> std::string {
    try {
      export_checkpoint(ckpt, dir_ / "out", o);
    } catch (const Error& e) {
      return std::to_string(e.exit_code()) + " " + e.what();
    }
    return "no error";
  };
  ExportOptions o;
  o.format = "pt";
  EXPECT_EQ(message(o), "2 --format: 'pt' is not one of torchscript, onnx, both");
  o = {};
  o.opset = 9;
  EXPECT_EQ(message(o), "2 --opset: 9 is not supported (11 to 13)");
  try {
    export_checkpoint(dir_ / "missing.pt", dir_ / "out2", {});
    ADD_FAILURE() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_code(), 1);
    EXPECT_EQ(std::string(e.what()), (dir_ / "missing.pt").string() + ": no such checkpoint file");
  }
}

/// A demo-layout run folder: config.resolved.json with the generator camera (96x64, 37 deg),
/// align/ (FlowNet, last.pt only), detect/ (tiny detector), classify/ (tiny classifier).
fs::path write_run(const fs::path& run) {
  fs::create_directories(run);
  write_json_atomic(
      run / "config.resolved.json",
      Json{{"generate", {{"camera", {{"width", 96}, {"height", 64}, {"hfov_deg", 37.0}}}}}});
  write_flownet_checkpoint(run / "align" / "checkpoints" / "last.pt");
  {
    recipe::DetectConfig dc;
    dc.model = tiny_detector();
    torch::manual_seed(8);
    models::Detector net(dc.model);
    randomise_batch_norms(*net);
    fs::create_directories(run / "detect" / "checkpoints");
    models::save_checkpoint_file(
        run / "detect" / "checkpoints" / "best.pt", *net, nullptr,
        models::CheckpointInfo{"detect", recipe::DetectConfig::kVersion, config::to_json(dc), 300,
                               1.0, Json::object()});
  }
  write_classifier_checkpoint(run / "classify" / "checkpoints" / "best.pt", 32);
  return run;
}

TEST_F(ExportTest, RunBundleExportsEveryModelWithItsManifest) {
  const fs::path run = write_run(dir_ / "run");
  // scripts/check-exports runs this test with AIRTRACK_EXPORT_CHECK_DIR to get a bundle to check
  // with ONNX Runtime and Python.
  const char* keep = std::getenv("AIRTRACK_EXPORT_CHECK_DIR");
  const fs::path bundle = keep ? fs::path(keep) : dir_ / "bundle";
  BundleOptions o;
  o.exports.overwrite = true;
  o.classifier_batch = 3;
  const BundleSummary s = export_run_bundle(run, bundle, o);
  ASSERT_EQ(s.models.size(), 3u);
  const Json j = Json::parse(read_file(bundle / "manifest.json"));
  EXPECT_EQ(j["frame"], Json({{"width", 96}, {"height", 64}}));
  // fx = 48 / tan(18.5 deg) = 143.4569; atan(1 / fx) = 0.399387 deg.
  EXPECT_NEAR(j["camera"]["deg_per_px"].get<double>(), 0.399387, 1e-6);
  EXPECT_TRUE(j["cascade"].is_null());  // no secondary/ in this run
  ASSERT_EQ(j["models"].size(), 3u);
  const Json& f = j["models"][0];
  EXPECT_EQ(f["name"], "flownet");
  // The alignment crop of 96x64: round(96 * 2048 / 2448) = 80 -> 64 (cells of 32),
  // round(64 * 1280 / 2048) = 40 -> 32.
  EXPECT_EQ(f["inputs"][0]["shape"], Json({1, 2, 32, 64}));
  EXPECT_EQ(f["outputs"][0]["name"], "flow");
  EXPECT_EQ(f["outputs"][0]["shape"], Json({1, 2, 1, 2}));
  EXPECT_EQ(f["outputs"][0]["stride"], 32);
  EXPECT_EQ(f["step"], 20);  // from last.pt: the run has no best.pt
  const Json& p = j["models"][1];
  EXPECT_EQ(p["name"], "primary");
  EXPECT_EQ(p["inputs"][0]["shape"], Json({1, 2, 64, 96}));
  EXPECT_EQ(p["output_order"], Json({"heatmap", "size", "offset", "track", "log_distance"}));
  EXPECT_EQ(p["outputs"][0]["shape"], Json({1, 1, 8, 12}));
  EXPECT_EQ(p["outputs"][4]["stride"], 8);
  EXPECT_EQ(p["inputs"][0]["normalisation"]["input_std"], 0.25);
  const Json& c = j["models"][2];
  EXPECT_EQ(c["name"], "classifier");
  EXPECT_EQ(c["inputs"][0]["shape"], Json({3, 2, 32, 32}));
  EXPECT_DOUBLE_EQ(c["thresholds"]["operating"].get<double>(), 0.37);
  for (const Json& m : j["models"]) {
    EXPECT_TRUE(m["equivalence"]["ok"].get<bool>()) << m["name"];
    for (const char* k : {"onnx", "torchscript"}) {
      const std::string file = m[k];
      EXPECT_EQ(m["files"][file]["sha256"], sha256_file(bundle / file)) << file;
    }
  }
  EXPECT_TRUE(j["real_input"].is_null());  // the run has no data/: random inputs only

  // The TorchScript backend: the bundle's files give the checkpoints' outputs.
  EXPECT_EQ(bundle_model_names(bundle),
            std::vector<std::string>({"flownet", "primary", "classifier"}));
  torch::NoGradGuard g;
  BundleModel primary(bundle, "primary");
  models::Detector det =
      models::load_detector(run / "detect" / "checkpoints" / "best.pt", c10::Device(c10::kCPU));
  const torch::Tensor x = torch::rand({1, 2, 64, 96});
  EXPECT_LE(max_diff(primary.detect(x).heatmap, det->forward(x).heatmap), 1e-6);
  EXPECT_LE(max_diff(primary.detect(x).log_distance, det->forward(x).log_distance), 1e-6);
  BundleModel cls(bundle, "classifier");
  models::SecondaryClassifier sc =
      models::load_classifier(run / "classify" / "checkpoints" / "best.pt", c10::Device(c10::kCPU));
  const torch::Tensor crops = torch::rand({5, 2, 32, 32});  // another batch than the file's 3
  EXPECT_LE(max_diff(cls.classify(crops), sc->forward(crops)), 1e-6);
  EXPECT_THROW(primary.detect(torch::rand({1, 2, 64, 64})), Error);  // traced at 64x96
  EXPECT_THROW(cls.detect(crops), Error);                            // not a detector
  EXPECT_THROW(BundleModel(bundle, "secondary"), Error);             // not in this bundle
}

TEST_F(ExportTest, RunWithoutDetectorIsAnInputErrorNamingTheFolder) {
  fs::create_directories(dir_ / "empty_run");
  try {
    export_run_bundle(dir_ / "empty_run", dir_ / "bundle", {});
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_code(), 1);
    EXPECT_EQ(std::string(e.what()).rfind(
                  (dir_ / "empty_run").string() + ": no detect/checkpoints/best.pt or last.pt", 0),
              0u)
        << e.what();
  }
}

}  // namespace
}  // namespace airtrack::exporter
