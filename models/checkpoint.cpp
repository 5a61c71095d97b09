#include "models/checkpoint.hpp"

#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace airtrack::models {
namespace {

constexpr const char* kFormat = "airtrack-checkpoint";
constexpr std::int64_t kFormatVersion = 1;

}  // namespace

void save_checkpoint(std::ostream& out, torch::nn::Module& model,
                     torch::optim::Optimizer* optimizer, const CheckpointInfo& info) {
  torch::serialize::OutputArchive a;
  a.write("format", c10::IValue(std::string(kFormat)));
  a.write("format_version", c10::IValue(kFormatVersion));
  a.write("kind", c10::IValue(info.kind));
  a.write("config_version", c10::IValue(std::int64_t(info.config_version)));
  a.write("config", c10::IValue(info.config.dump()));
  a.write("step", c10::IValue(info.step));
  a.write("best_metric", c10::IValue(info.best_metric));
  a.write("task_state", c10::IValue(info.task_state.dump()));
  if (info.loss_scale > 0) a.write("loss_scale", c10::IValue(info.loss_scale));
  a.write("rng", at::detail::getDefaultCPUGenerator().get_state());
  torch::serialize::OutputArchive m;
  model.save(m);
  a.write("model", m);
  if (optimizer) {
    torch::serialize::OutputArchive o;
    optimizer->save(o);
    a.write("optimizer", o);
  }
  a.save_to(out);
}

namespace {

CheckpointInfo read_info(torch::serialize::InputArchive& a, const std::string& where) {
  c10::IValue v;
  if (!a.try_read("format", v) || !v.isString() || v.toStringRef() != kFormat)
    runtime_error(where + ": not an airtrack checkpoint");
  CheckpointInfo info;
  try {
    a.read("kind", v);
    info.kind = v.toStringRef();
    a.read("config_version", v);
    info.config_version = int(v.toInt());
    a.read("config", v);
    info.config = Json::parse(v.toStringRef());
    a.read("step", v);
    info.step = v.toInt();
    a.read("best_metric", v);
    info.best_metric = v.toDouble();
    a.read("task_state", v);
    info.task_state = Json::parse(v.toStringRef());
    if (a.try_read("loss_scale", v)) info.loss_scale = v.toDouble();
  } catch (const c10::Error& e) {
    runtime_error(where + ": damaged checkpoint header: " + e.what_without_backtrace());
  }
  return info;
}

c10::Device device_of(torch::nn::Module& model) {
  const auto p = model.parameters();
  return p.empty() ? c10::Device(torch::kCPU) : p.front().device();
}

}  // namespace

CheckpointInfo load_checkpoint(std::istream& in, torch::nn::Module& model,
                               torch::optim::Optimizer* optimizer, const std::string& where) {
  torch::serialize::InputArchive a;
  try {
    a.load_from(in, device_of(model));
  } catch (const c10::Error& e) {
    runtime_error(where + ": cannot read checkpoint: " + e.what_without_backtrace());
  }
  CheckpointInfo info = read_info(a, where);
  try {
    if (optimizer) {  // a full restore (resume) also brings back the RNG stream
      torch::Tensor rng;
      a.read("rng", rng);
      at::Generator gen = at::detail::getDefaultCPUGenerator();  // shares the global state
      gen.set_state(rng);
    }
    torch::serialize::InputArchive m;
    a.read("model", m);
    model.load(m);
    if (optimizer) {
      torch::serialize::InputArchive o;
      a.read("optimizer", o);
      optimizer->load(o);
    }
  } catch (const c10::Error& e) {
    runtime_error(where + ": checkpoint does not fit this model: " + e.what_without_backtrace());
  }
  return info;
}

void save_checkpoint_file(const std::filesystem::path& file, torch::nn::Module& model,
                          torch::optim::Optimizer* optimizer, const CheckpointInfo& info) {
  std::stringstream s;
  save_checkpoint(s, model, optimizer, info);
  write_file_atomic(file, s.str());
}

CheckpointInfo load_checkpoint_file(const std::filesystem::path& file, torch::nn::Module& model,
                                    torch::optim::Optimizer* optimizer) {
  std::istringstream s(read_file(file));
  return load_checkpoint(s, model, optimizer, file.string());
}

CheckpointInfo read_checkpoint_info(const std::filesystem::path& file) {
  std::istringstream s(read_file(file));
  torch::serialize::InputArchive a;
  try {
    a.load_from(s, c10::Device(torch::kCPU));
  } catch (const c10::Error& e) {
    runtime_error(file.string() + ": cannot read checkpoint: " + e.what_without_backtrace());
  }
  return read_info(a, file.string());
}

std::filesystem::path last_checkpoint(const std::filesystem::path& run_dir) {
  return run_dir / "checkpoints" / "last.pt";
}

std::filesystem::path best_checkpoint(const std::filesystem::path& run_dir) {
  return run_dir / "checkpoints" / "best.pt";
}
CheckpointInfo read_checkpoint_info(const std::filesystem::path& file, const std::string& kind) {
  CheckpointInfo info = read_checkpoint_info(file);
  if (info.kind != kind)
    usage_error(file.string() + ": a '" + info.kind + "' checkpoint, expected '" + kind + "'");
  return info;
}

namespace {

template <class Net, class Options>
Net load_network(const std::filesystem::path& checkpoint, const std::string& kind,
                 c10::Device device, CheckpointInfo* info_out) {
  const CheckpointInfo info = read_checkpoint_info(checkpoint, kind);
  if (!info.config.contains("model"))
    input_error(checkpoint.string() + ": model: missing from the checkpoint's config");
  Net net(config::section_from_json<Options>(info.config["model"], checkpoint.string(), "model"));
  net->to(device);
  load_checkpoint_file(checkpoint, *net, nullptr);
  net->eval();
  if (info_out) *info_out = info;
  return net;
}

}  // namespace

FlowNet load_flownet(const std::filesystem::path& checkpoint, c10::Device device,
                     CheckpointInfo* info) {
  return load_network<FlowNet, FlowNetOptions>(checkpoint, "align", device, info);
}

Detector load_detector(const std::filesystem::path& checkpoint, c10::Device device,
                       CheckpointInfo* info) {
  return load_network<Detector, DetectorOptions>(checkpoint, "detect", device, info);
}

SecondaryClassifier load_classifier(const std::filesystem::path& checkpoint, c10::Device device,
                                    CheckpointInfo* info) {
  return load_network<SecondaryClassifier, ClassifierOptions>(checkpoint, "classify", device, info);
}

}  // namespace airtrack::models
