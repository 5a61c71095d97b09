#include "export/exporter.hpp"

#include <fstream>
#include <iomanip>
#include <sstream>

#include <openssl/evp.h>
#include <spdlog/spdlog.h>
#include <torch/script.h>
#include <torch/torch.h>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/failpoint.hpp"
#include "core/fs.hpp"
#include "data/align_samples.hpp"
#include "data/aot.hpp"
#include "data/camera.hpp"
#include "data/cls_crops.hpp"
#include "data/image.hpp"
#include "export/onnx.hpp"
#include "models/checkpoint.hpp"
#include "recipe/align.hpp"
#include "recipe/classify.hpp"
#include "recipe/detect.hpp"

namespace airtrack::exporter {
namespace {

/// Two successive frames of a dataset's first flight with a pair, and a box in the later one.
struct RealFrames {
  cv::Mat cur, prev;          ///< CV_8UC1, frame size
  std::optional<Box> object;  ///< the first labelled object of `cur`
};

std::optional<RealFrames> first_pair(const fs::path& data) {
  data::ReaderConfig rc;
  rc.progress = false;
  const data::Dataset ds = data::read_aot(data, rc);
  data::ImageLoader loader(rc);
  for (const data::Flight& f : ds.flights) {
    if (f.frames.size() < 2) continue;
    RealFrames r;
    r.prev = loader.load(f, f.frames[0]);
    r.cur = loader.load(f, f.frames[1]);
    if (!f.frames[1].objects.empty()) r.object = f.frames[1].objects[0].box;
    return r;
  }
  return std::nullopt;
}

/// `window` (frame px, may leave the frame: zeros there) of each frame resized to w x h,
/// grey / 255: [batch, channels, h, w] (channel 0 = cur, 1 = prev; the batch repeats it).
torch::Tensor window_input(const RealFrames& r, cv::Rect window, std::int64_t h, std::int64_t w,
                           std::int64_t batch, std::int64_t channels) {
  std::vector<torch::Tensor> planes;
  for (const cv::Mat* img : {&r.cur, &r.prev}) {
    if (std::int64_t(planes.size()) == channels) break;
    cv::Mat cut = cv::Mat::zeros(window.height, window.width, CV_8UC1);
    const cv::Rect inside = window & cv::Rect(0, 0, img->cols, img->rows);
    if (inside.area() > 0) (*img)(inside).copyTo(cut(inside - window.tl()));
    if (cut.cols != w || cut.rows != h)
      cv::resize(cut, cut, cv::Size(int(w), int(h)), 0, 0, cv::INTER_AREA);
    planes.push_back(
        torch::from_blob(cut.data, {h, w}, torch::kUInt8).to(torch::kFloat).div(255.0).clone());
  }
  while (std::int64_t(planes.size()) < channels) planes.push_back(planes.back().clone());
  return torch::stack(planes).unsqueeze(0).repeat({batch, 1, 1, 1}).contiguous();
}

cv::Rect centred(cv::Point2d c, std::int64_t w, std::int64_t h) {
  return {int(std::lround(c.x - w / 2.0)), int(std::lround(c.y - h / 2.0)), int(w), int(h)};
}

void write_floats(const fs::path& file, const torch::Tensor& t) {
  const torch::Tensor c = t.detach().to(torch::kFloat).contiguous();
  write_file_atomic(
      file, std::string_view(static_cast<const char*>(c.data_ptr()), c.numel() * sizeof(float)),
      /*durable=*/false);
}

std::vector<std::int64_t> shape_of(const torch::Tensor& t) {
  return std::vector<std::int64_t>(t.sizes().begin(), t.sizes().end());
}

const Json* find_path(const Json& j, std::initializer_list<const char*> path) {
  const Json* p = &j;
  for (const char* k : path) {
    if (!p->is_object() || !p->contains(k)) return nullptr;
    p = &(*p)[k];
  }
  return p;
}

/// The thresholds a runtime needs, from the checkpoint's run config and task state (none for a
/// network built in memory, which has no run).
/// A failed export (not a crash) has discarded its files: the folder's `.unfinished` mark goes
/// too, leaving it as the run found it.
void abandon_output_dir(const fs::path& dir) {
  try {
    finish_output_dir(dir);
  } catch (const Error&) {
  }
}

Json thresholds_of(const ExportNet& net) {
  Json t = Json::object();
  if (net.info.kind.empty()) return t;
  const std::string where = "the " + net.kind + " checkpoint";
  if (net.kind == "flownet") {
    // sigmoid(confidence) a cell needs to enter the affine fit
    t["confidence"] = recipe::config_of<recipe::AlignConfig>(net.info, where).confidence_threshold;
  } else if (net.kind == "detector") {
    // the run's validation threshold on sigmoid(heatmap)
    t["score"] =
        recipe::config_of<recipe::DetectConfig>(net.info, where).validation.metrics.score_threshold;
  } else if (net.kind == "classifier") {
    const Json* op = find_path(net.info.task_state, {"operating", "threshold"});
    if (op && op->is_number()) {
      t["operating"] = *op;  // the highest with val recall >= the target
    } else {
      t["operating"] =
          recipe::config_of<recipe::ClassifyConfig>(net.info, where).validation.threshold;
      t["operating_source"] = "validation.threshold (no operating threshold stored)";
    }
  }
  return t;
}

std::string worst_failure(const CheckReport& r) {
  const OutputCheck* w = nullptr;
  for (const OutputCheck& x : r.rows)
    if (!x.ok && (!w || x.relative > w->relative || !x.problem.empty())) w = &x;
  if (!w) return "no checks ran";
  std::ostringstream s;
  s << w->runtime << " " << w->output << " on " << w->input << ": ";
  if (!w->problem.empty())
    s << w->problem;
  else
    s << "max |diff| " << w->max_abs_diff << " = " << w->relative << " of scale " << w->scale
      << " > " << r.tolerance;
  return s.str();
}

}  // namespace

void validate(const ExportOptions& o) {
  if (o.format != "torchscript" && o.format != "onnx" && o.format != "both")
    usage_error("--format: '" + o.format + "' is not one of torchscript, onnx, both");
  if (o.opset < 11 || o.opset > 13)
    usage_error("--opset: " + std::to_string(o.opset) + " is not supported (11 to 13)");
  if (o.height < 0 || o.width < 0 || (o.height == 0) != (o.width == 0))
    usage_error("--input-size: " + std::to_string(o.height) + "x" + std::to_string(o.width) +
                ": expected HxW, both positive");
  if (o.batch < 1) usage_error("--batch: " + std::to_string(o.batch) + " must be >= 1");
  if (o.random_inputs < 0) usage_error("random inputs must be >= 0");
  if (!(o.tolerance > 0)) usage_error("--tolerance: must be > 0");
}

std::pair<std::int64_t, std::int64_t> parse_size(const std::string& text,
                                                 const std::string& option) {
  const auto x = text.find('x');
  std::int64_t h = 0, w = 0;
  try {
    std::size_t end_h = 0, end_w = 0;
    if (x != std::string::npos) {
      h = std::stoll(text.substr(0, x), &end_h);
      w = std::stoll(text.substr(x + 1), &end_w);
    }
    if (x == std::string::npos || end_h != x || end_w != text.size() - x - 1) h = w = 0;
  } catch (const std::exception&) {
    h = w = 0;
  }
  if (h <= 0 || w <= 0)
    usage_error(option + ": '" + text + "' is not HxW (two positive integers, e.g. 512x640)");
  return {h, w};
}

std::string format_summary(const std::vector<ExportedModel>& models) {
  std::ostringstream s;
  for (const ExportedModel& m : models) {
    s << m.name << " (" << m.kind << ") input " << c10::str(torch::IntArrayRef(m.input_shape))
      << ":";
    if (!m.torchscript.empty()) s << " " << m.torchscript;
    if (!m.onnx.empty()) s << " " << m.onnx;
    std::map<std::string, double> worst;
    for (const OutputCheck& r : m.check.rows)
      worst[r.runtime] = std::max(worst[r.runtime], r.relative);
    s << "; max relative diff vs LibTorch:";
    for (const auto& [runtime, v] : worst) s << " " << runtime << " " << v;
    s << " (" << m.check.rows.size() << " checks, tolerance " << m.check.tolerance << ")\n";
  }
  return s.str();
}

std::string sha256_file(const fs::path& file) {
  const std::string bytes = read_file(file);
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (!EVP_Digest(bytes.data(), bytes.size(), digest, &len, EVP_sha256(), nullptr))
    runtime_error(file.string() + ": SHA-256 failed");
  std::ostringstream s;
  for (unsigned int i = 0; i < len; ++i)
    s << std::hex << std::setw(2) << std::setfill('0') << int(digest[i]);
  return s.str();
}

ExportedModel export_network(const ExportNet& net, const std::string& name, const fs::path& out_dir,
                             const ExportOptions& o, const std::optional<torch::Tensor>& real) {
  validate(o);
  const std::int64_t h = o.height ? o.height : net.default_height;
  const std::int64_t w = o.width ? o.width : net.default_width;
  if (h % net.size_multiple || w % net.size_multiple)
    usage_error("--input-size: " + std::to_string(h) + "x" + std::to_string(w) + ": " + net.kind +
                " needs multiples of " + std::to_string(net.size_multiple));
  const std::vector<std::int64_t> shape{o.batch, net.in_channels, h, w};

  ExportedModel m;
  m.name = name;
  m.kind = net.kind;
  m.input_shape = shape;
  m.check.tolerance = o.tolerance;
  std::vector<std::string> names;
  for (const OutputSpec& s : net.outputs) names.push_back(s.name);

  // The inputs: random uniform [0, 1), then the real one.
  std::vector<std::pair<std::string, torch::Tensor>> inputs;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  for (int i = 0; i < std::max(1, o.random_inputs); ++i)
    inputs.emplace_back("random" + std::to_string(i),
                        torch::rand(shape, gen, torch::TensorOptions(torch::kFloat)));
  if (real) {
    if (shape_of(*real) != shape)
      runtime_error(name + ": real input of shape " + c10::str(real->sizes()) + ", expected " +
                    c10::str(torch::IntArrayRef(shape)));
    inputs.emplace_back("real", *real);
  }
  std::vector<std::vector<torch::Tensor>> refs;
  {
    torch::NoGradGuard no_grad;
    net.module->eval();
    for (auto& [label, x] : inputs) refs.push_back(net.forward(x));
  }

  const bool ts = o.format != "onnx", ox = o.format != "torchscript";
  std::vector<std::pair<fs::path, fs::path>> staged;  // temporary -> final
  auto stage = [&](const std::string& file) {
    const fs::path final_path = out_dir / file;
    const fs::path tmp = final_path.parent_path() / ("." + final_path.filename().string() + ".tmp");
    staged.emplace_back(tmp, final_path);
    return tmp;
  };
  auto discard = [&]() {
    std::error_code ec;
    for (auto& [tmp, final_path] : staged) fs::remove(tmp, ec);
  };
  try {
    std::map<std::string, std::string> paths;
    torch::jit::Module jit =
        trace_module(*net.module, net.forward, inputs[0].second, net.class_name, &paths);
    if (ts) {
      m.torchscript = name + ".pt";
      const fs::path tmp = stage(m.torchscript);
      std::ostringstream bytes;
      jit.save(bytes);
      write_file_atomic(tmp, bytes.str());
      torch::jit::Module loaded = torch::jit::load(tmp.string());
      for (std::size_t i = 0; i < inputs.size(); ++i)
        compare_outputs(refs[i], run_torchscript(loaded, inputs[i].second), names, "torchscript",
                        inputs[i].first, m.check);
    }
    if (ox) {
      m.onnx = name + ".onnx";
      const fs::path tmp = stage(m.onnx);
      OnnxOptions oo;
      oo.opset = o.opset;
      oo.graph_name = name;
      oo.input_name = net.input_name;
      oo.output_names = names;
      oo.attribute_paths = paths;
      write_file_atomic(tmp, to_onnx(jit, oo));
      for (std::size_t i = 0; i < inputs.size(); ++i)
        compare_outputs(refs[i],
                        run_opencv_dnn(tmp.string(), inputs[i].second, net.input_name, names),
                        names, "opencv_dnn", inputs[i].first, m.check);
    }
    spdlog::info("export {}: equivalence with LibTorch (tolerance {} of max(1, max|ref|)):\n{}",
                 name, o.tolerance, m.check.table());
    if (!m.check.ok())
      runtime_error("export " + name + ": the exported model differs from LibTorch: " +
                    worst_failure(m.check) + " (files not written)");
    if (o.reference) {
      fs::create_directories(out_dir / "reference");
      write_floats(stage("reference/" + name + ".x.f32"), inputs[0].second);
      for (std::size_t k = 0; k < names.size(); ++k)
        write_floats(stage("reference/" + name + "." + names[k] + ".f32"), refs[0][k]);
    }
    for (auto& [tmp, final_path] : staged) fs::rename(tmp, final_path);
    failpoint("export.model");  // this model is in place, the manifest not yet
  } catch (...) {
    discard();
    throw;
  }

  // The manifest entry.
  Json e;
  e["name"] = name;
  e["kind"] = net.kind;
  e["step"] = net.info.step;
  e["torchscript"] = m.torchscript.empty() ? Json() : Json(m.torchscript);
  e["onnx"] = m.onnx.empty() ? Json() : Json(m.onnx);
  e["opset"] = m.onnx.empty() ? Json() : Json(o.opset);
  e["inputs"] = Json::array({{{"name", net.input_name},
                              {"shape", shape},
                              {"dtype", "float32"},
                              {"meaning", net.input_meaning},
                              {"normalisation", net.normalisation}}});
  e["outputs"] = Json::array();
  for (std::size_t k = 0; k < net.outputs.size(); ++k)
    e["outputs"].push_back({{"name", net.outputs[k].name},
                            {"shape", shape_of(refs[0][k])},
                            {"meaning", net.outputs[k].meaning},
                            {"stride", net.outputs[k].stride}});
  e["output_order"] = names;
  e["thresholds"] = thresholds_of(net);
  e["config"] = net.info.config;
  Json files = Json::object();
  for (const std::string& f : {m.torchscript, m.onnx})
    if (!f.empty())
      files[f] = {{"bytes", std::int64_t(fs::file_size(out_dir / f))},
                  {"sha256", sha256_file(out_dir / f)}};
  e["files"] = files;
  e["equivalence"] = m.check.to_json();
  if (o.reference) {
    Json ref = {{"input", {{"file", "reference/" + name + ".x.f32"}, {"shape", shape}}},
                {"outputs", Json::array()},
                {"dtype", "float32 little-endian"}};
    for (std::size_t k = 0; k < names.size(); ++k)
      ref["outputs"].push_back({{"name", names[k]},
                                {"file", "reference/" + name + "." + names[k] + ".f32"},
                                {"shape", shape_of(refs[0][k])}});
    e["reference"] = ref;
  }
  m.entry = e;
  return m;
}

ExportedModel export_checkpoint(const fs::path& checkpoint, const fs::path& out_dir,
                                const ExportOptions& o) {
  validate(o);
  ExportNet net = load_export_net(checkpoint);
  prepare_output_dir(out_dir, o.overwrite, "export");
  // A rerun over an older export: its manifest goes first, so a crash never pairs it with new
  // files.
  fs::remove(out_dir / "manifest.json");
  try {
    std::optional<torch::Tensor> real;
    if (o.data) {
      const auto frames = first_pair(*o.data);
      if (!frames) input_error(o.data->string() + ": no flight with two frames for the real input");
      const std::int64_t h = o.height ? o.height : net.default_height;
      const std::int64_t w = o.width ? o.width : net.default_width;
      cv::Point2d c(frames->cur.cols / 2.0, frames->cur.rows / 2.0);
      if (net.kind == "flownet") {
        const cv::Rect crop = data::alignment_crop(frames->cur.cols, frames->cur.rows);
        c = {crop.x + crop.width / 2.0, crop.y + crop.height / 2.0};
      } else if (net.kind == "classifier" && frames->object) {
        c = {frames->object->cx(), frames->object->cy()};
      }
      real = window_input(*frames, centred(c, w, h), h, w, o.batch, net.in_channels);
    }
    ExportedModel m = export_network(net, net.kind, out_dir, o, real);
    m.entry["checkpoint"] = fs::absolute(checkpoint).string();
    Json manifest = {{"version", 1},
                     {"producer", "airtrack export"},
                     {"real_input", o.data ? Json(o.data->string()) : Json()},
                     {"models", Json::array({m.entry})}};
    write_json_atomic(out_dir / "manifest.json", manifest);  // last: the bundle is complete
    finish_output_dir(out_dir);
    return m;
  } catch (...) {
    abandon_output_dir(out_dir);
    throw;
  }
}

RunModels find_run_models(const fs::path& run_dir) {
  if (!fs::is_directory(run_dir)) input_error(run_dir.string() + ": no such run folder");
  auto pick = [&](const char* sub) -> std::optional<fs::path> {
    for (const char* f : {"best.pt", "last.pt"}) {
      const fs::path p = run_dir / sub / "checkpoints" / f;
      if (fs::is_regular_file(p)) return p;
    }
    return std::nullopt;
  };
  RunModels r{pick("align"), pick("detect"), pick("secondary"), pick("classify")};
  if (!r.primary)
    input_error(run_dir.string() +
                ": no detect/checkpoints/best.pt or last.pt (a demo run folder "
                "holds align/, detect/ and classify/)");
  return r;
}

BundleSummary export_run_bundle(const fs::path& run_dir, const fs::path& bundle_dir,
                                const BundleOptions& bo) {
  ExportOptions o = bo.exports;
  o.format = "both";
  validate(o);
  if (bo.crop_size < 8 || bo.top_k < 1 || bo.classifier_batch < 1)
    usage_error("bundle: crop size " + std::to_string(bo.crop_size) + ", top_k " +
                std::to_string(bo.top_k) + ", classifier batch " +
                std::to_string(bo.classifier_batch) + " must be positive");
  const RunModels models = find_run_models(run_dir);

  // The frame: the run's generator camera, else its data, else the options.
  std::optional<RealFrames> frames;
  if (fs::exists(run_dir / "data" / "ImageSets")) frames = first_pair(run_dir / "data");
  data::CameraConfig camera;
  bool have_camera = false;
  if (fs::is_regular_file(run_dir / "config.resolved.json")) {
    const Json cfg = config::read_json_file(run_dir / "config.resolved.json");
    if (const Json* c = find_path(cfg, {"generate", "camera"})) {
      camera = config::section_from_json<data::CameraConfig>(
          *c, (run_dir / "config.resolved.json").string(), "generate.camera");
      have_camera = true;
    }
  }
  int width = have_camera ? camera.width : 0, height = have_camera ? camera.height : 0;
  if (!have_camera && frames) width = frames->cur.cols, height = frames->cur.rows;
  if (!width && bo.frame_width) width = bo.frame_width, height = bo.frame_height;
  if (!width || !height)
    usage_error(run_dir.string() +
                ": the run records no frame size (no config.resolved.json "
                "generate.camera, no data/); give --frame-size HxW");

  prepare_output_dir(bundle_dir, o.overwrite, "export");
  fs::remove(bundle_dir / "manifest.json");  // as export_checkpoint
  BundleSummary summary;
  auto one = [&](const fs::path& ckpt, const std::string& name, std::int64_t h, std::int64_t w,
                 std::int64_t batch, cv::Rect window) {
    ExportNet net = load_export_net(ckpt);
    ExportOptions mo = o;
    mo.height = h, mo.width = w, mo.batch = batch;
    std::optional<torch::Tensor> real;
    if (frames) real = window_input(*frames, window, h, w, batch, net.in_channels);
    ExportedModel m = export_network(net, name, bundle_dir, mo, real);
    m.entry["checkpoint"] = fs::absolute(ckpt).string();
    summary.models.push_back(std::move(m));
  };
  auto export_bundle_models = [&]() {
    if (models.flownet) {
      const cv::Rect crop = data::alignment_crop(width, height);
      one(*models.flownet, "flownet", crop.height, crop.width, 1, crop);
    }
    one(*models.primary, "primary", height, width, 1, cv::Rect(0, 0, width, height));
    if (models.secondary) {
      const cv::Point2d c = frames && frames->object
                                ? cv::Point2d(frames->object->cx(), frames->object->cy())
                                : cv::Point2d(width / 2.0, height / 2.0);
      one(*models.secondary, "secondary", bo.crop_size, bo.crop_size, bo.top_k,
          centred(c, bo.crop_size, bo.crop_size));
    }
    if (models.classifier) {
      const data::ClsCropParams crops =
          recipe::read_config<recipe::ClassifyConfig>(*models.classifier).crops;
      cv::Rect window = centred({width / 2.0, height / 2.0}, crops.size, crops.size);
      if (frames && frames->object) {
        const cv::Rect2d r = data::cls_window(*frames->object, crops);
        window = cv::Rect(int(std::lround(r.x)), int(std::lround(r.y)),
                          std::max(1, int(std::lround(r.width))),
                          std::max(1, int(std::lround(r.height))));
      }
      one(*models.classifier, "classifier", crops.size, crops.size, bo.classifier_batch, window);
    }
  };
  // A bundle is kept whole or not at all: a model that fails its check removes the files of
  // the models exported before it.
  auto remove_exported = [&]() {
    std::error_code ec;
    for (const ExportedModel& m : summary.models) {
      for (const std::string& f : {m.torchscript, m.onnx})
        if (!f.empty()) fs::remove(bundle_dir / f, ec);
      if (m.entry.contains("reference")) {
        fs::remove(bundle_dir / m.entry["reference"]["input"]["file"].get<std::string>(), ec);
        for (const Json& r : m.entry["reference"]["outputs"])
          fs::remove(bundle_dir / r["file"].get<std::string>(), ec);
      }
    }
  };
  try {
    export_bundle_models();
  } catch (...) {
    remove_exported();
    abandon_output_dir(bundle_dir);
    throw;
  }

  Json manifest;
  manifest["version"] = 1;
  manifest["producer"] = "airtrack export --run";
  manifest["run"] = fs::absolute(run_dir).string();
  manifest["frame"] = {{"width", width}, {"height", height}};
  const data::PinholeCamera cam =
      have_camera ? data::PinholeCamera(camera)
                  : data::PinholeCamera(data::CameraConfig{width, height, camera.hfov_deg});
  manifest["camera"] = {
      {"deg_per_px", cam.deg_per_px()},
      {"hfov_deg", camera.hfov_deg},
      {"source", have_camera ? "the run's generate.camera" : "default hfov at the frame size"}};
  manifest["cascade"] =
      models.secondary ? Json{{"top_k", bo.top_k}, {"crop_size", bo.crop_size}} : Json();
  manifest["real_input"] = frames ? Json((run_dir / "data").string()) : Json();
  manifest["models"] = Json::array();
  for (const ExportedModel& m : summary.models) manifest["models"].push_back(m.entry);
  summary.manifest = bundle_dir / "manifest.json";
  write_json_atomic(summary.manifest, manifest);  // last: the bundle is complete
  finish_output_dir(bundle_dir);
  return summary;
}

}  // namespace airtrack::exporter
