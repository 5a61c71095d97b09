#include "export/torchscript.hpp"

#include <map>

#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/torch.h>

#include "core/error.hpp"

namespace airtrack::exporter {

std::string jit_attribute_name(const std::string& path) {
  std::string name = path;
  for (char& c : name)
    if (c == '.') c = '_';
  return name;
}

torch::jit::Module trace_module(torch::nn::Module& module, const ForwardFn& forward,
                                const torch::Tensor& example, const std::string& class_name,
                                std::map<std::string, std::string>* attribute_paths) {
  module.eval();
  torch::NoGradGuard no_grad;
  torch::jit::Module jit{c10::QualifiedName(class_name)};
  // Python's Module.eval() / .train() set this attribute; a traced graph does not read it.
  jit.register_attribute("training", c10::BoolType::get(), false);
  std::map<std::string, std::string> seen;  // jit name -> frontend path
  auto mirror = [&](const std::string& path, const torch::Tensor& t, bool buffer) {
    const std::string name = jit_attribute_name(path);
    auto [it, fresh] = seen.emplace(name, path);
    if (!fresh)
      runtime_error("TorchScript export of " + class_name + ": parameters '" + it->second +
                    "' and '" + path + "' both map to the attribute name '" + name + "'");
    jit.register_parameter(name, t, buffer);
  };
  for (const auto& p : module.named_parameters(/*recurse=*/true)) mirror(p.key(), p.value(), false);
  for (const auto& b : module.named_buffers(/*recurse=*/true)) mirror(b.key(), b.value(), true);

  auto traced_fn = [&](torch::jit::Stack inputs) -> torch::jit::Stack {
    std::vector<torch::Tensor> outs = forward(inputs.at(0).toTensor());
    std::vector<c10::IValue> elems(outs.begin(), outs.end());
    return {c10::ivalue::Tuple::create(std::move(elems))};
  };
  auto no_names = [](const torch::autograd::Variable&) { return std::string(); };
  std::shared_ptr<torch::jit::tracer::TracingState> state;
  try {
    state = torch::jit::tracer::trace({example}, traced_fn, no_names, /*strict=*/false,
                                      /*force_outplace=*/false, &jit, {"x"})
                .first;
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    runtime_error("TorchScript export of " + class_name + ": tracing failed: " +
                  std::string(e.what()).substr(0, std::string(e.what()).find('\n')));
  }
  auto fn = jit._ivalue()->compilation_unit()->create_function(
      c10::QualifiedName(*jit.type()->name(), "forward"), state->graph);
  jit.type()->addMethod(fn);
  if (attribute_paths)
    for (const auto& [name, path] : seen) (*attribute_paths)[name] = path;
  return jit;
}

std::vector<torch::Tensor> run_torchscript(torch::jit::Module& module, const torch::Tensor& x) {
  torch::NoGradGuard no_grad;
  const c10::IValue out = module.forward({x});
  std::vector<torch::Tensor> result;
  if (out.isTuple()) {
    for (const c10::IValue& v : out.toTupleRef().elements()) result.push_back(v.toTensor());
  } else {
    result.push_back(out.toTensor());
  }
  return result;
}

}  // namespace airtrack::exporter
