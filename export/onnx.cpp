#include "export/onnx.hpp"

#include <cmath>
#include <deque>
#include <limits>
#include <optional>
#include <unordered_map>
#include <unordered_set>

#include <onnx/checker.h>
#include <onnx/onnx_pb.h>
#include <torch/csrc/jit/ir/ir.h>
#include <torch/csrc/jit/passes/dead_code_elimination.h>
#include <torch/torch.h>

#include "core/error.hpp"

namespace airtrack::exporter {
namespace {

using torch::jit::Node;
using torch::jit::Value;

/// What a jit value is during conversion.
struct Val {
  enum Kind { kRuntime, kConstTensor, kConst, kNone, kList } kind = kNone;
  std::string name;                 ///< kRuntime: the ONNX value name
  torch::Tensor tensor;             ///< kConstTensor: a parameter, buffer or constant
  std::string path;                 ///< kConstTensor: its frontend path (parameters)
  c10::IValue ivalue;               ///< kConst: int, double, bool, int list, ...
  std::vector<const Value*> items;  ///< kList: list elements
};

std::string join(const std::vector<std::int64_t>& v) {
  std::string s = "[";
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s + "]";
}

class Converter {
 public:
  Converter(const torch::jit::Module& module, const OnnxOptions& options, onnx::GraphProto& graph)
      : module_(module), options_(options), g_(graph) {}

  void convert(const std::shared_ptr<torch::jit::Graph>& graph) {
    const auto inputs = graph->inputs();
    if (inputs.size() != 2)
      runtime_error(where() + ": expected a traced graph with inputs (self, x), got " +
                    std::to_string(inputs.size()) + " inputs");
    // Input 0 is self: its GetAttr users read parameters.
    Val x;
    x.kind = Val::kRuntime;
    x.name = options_.input_name;
    vals_[inputs[1]] = x;
    add_value_info(g_.add_input(), x.name, inputs[1]);

    // Constants and parameters first: the tracer may place a batch_norm's GetAttrs after the
    // conv that the batch_norm is folded into.
    for (const Node* n : graph->nodes()) {
      const std::string kind = n->kind().toQualString();
      if (kind == "prim::Constant" || kind == "prim::GetAttr") convert_node(n);
    }
    index_ = 0;
    for (const Node* n : graph->nodes()) {
      ++index_;
      const std::string kind = n->kind().toQualString();
      if (skip_.count(n) || kind == "prim::Constant" || kind == "prim::GetAttr") continue;
      convert_node(n);
    }

    // The tuple's elements are the outputs, named as the options say.
    std::vector<const Value*> outs;
    const Value* ret = graph->outputs().at(0);
    const Val& r = get(ret);
    if (r.kind == Val::kList)
      outs = r.items;
    else
      outs.push_back(ret);
    if (!options_.output_names.empty() && outs.size() != options_.output_names.size())
      runtime_error(where() + ": the network has " + std::to_string(outs.size()) + " outputs, " +
                    std::to_string(options_.output_names.size()) + " names given");
    std::unordered_set<std::string> used;
    for (std::size_t i = 0; i < outs.size(); ++i) {
      const std::string name =
          options_.output_names.empty() ? "output" + std::to_string(i) : options_.output_names[i];
      const std::string value = runtime(outs[i], "graph output");
      // Rename the producing node's output where it is ours alone, else an Identity.
      auto it = producer_.find(value);
      if (it != producer_.end() && !used.count(value) && value != options_.input_name) {
        auto [node, slot] = it->second;
        g_.mutable_node(node)->set_output(slot, name);
        rename_inputs(value, name);
        producer_.erase(it);
        producer_[name] = {node, slot};
      } else {
        emit("Identity", {value}, {name}, "output");
      }
      used.insert(name);
      add_value_info(g_.add_output(), name, outs[i]);
    }
  }

 private:
  std::string where() const { return "ONNX export of " + options_.graph_name; }

  const Val& get(const Value* v) const {
    auto it = vals_.find(v);
    if (it == vals_.end())
      runtime_error(where() + ": value %" + v->debugName() + " used before it is defined");
    return it->second;
  }

  // ---- module names for errors ----

  /// The module of the nearest parameter upstream of `n` (breadth first), e.g.
  /// "module backbone.layer1.0, after backbone.layer1.0.bn1.weight".
  std::string scope(const Node* n) const {
    std::deque<const Node*> queue{n};
    std::unordered_set<const Node*> seen{n};
    while (!queue.empty()) {
      const Node* m = queue.front();
      queue.pop_front();
      for (const Value* in : m->inputs()) {
        auto it = vals_.find(in);
        if (it != vals_.end() && it->second.kind == Val::kConstTensor && !it->second.path.empty()) {
          const std::string& p = it->second.path;
          const auto dot = p.rfind('.');
          std::string mod = dot == std::string::npos ? "(top)" : p.substr(0, dot);
          const auto dot2 = mod.rfind('.');
          if (m == n) return "module " + mod;
          return "module " + (dot2 == std::string::npos ? mod : mod.substr(0, dot2)) + ", after " +
                 p;
        }
        const Node* up = in->node();
        if (up->kind() != c10::prim::Param && seen.insert(up).second) queue.push_back(up);
      }
    }
    return "at the network input";
  }

  [[noreturn]] void fail(const Node* n, const std::string& what) const {
    runtime_error(where() + ": " + what + " (node " + std::to_string(index_) + ", " + scope(n) +
                  ")");
  }

  // ---- reading constants ----

  c10::IValue constant(const Node* n, std::size_t i, const char* what) const {
    const Val& v = get(n->inputs().at(i));
    if (v.kind == Val::kConst) return v.ivalue;
    if (v.kind == Val::kNone) return c10::IValue();
    fail(n, std::string(n->kind().toQualString()) + ": argument " + what + " must be a constant");
  }
  bool is_none(const Node* n, std::size_t i) const {
    return n->inputs().size() <= i || get(n->inputs()[i]).kind == Val::kNone;
  }
  std::vector<std::int64_t> ints(const Node* n, std::size_t i, const char* what) const {
    const c10::IValue v = constant(n, i, what);
    if (v.isInt()) return {v.toInt()};
    if (v.isIntList()) return v.toIntVector();
    fail(n, std::string(n->kind().toQualString()) + ": argument " + what + " must be ints");
  }
  std::int64_t integer(const Node* n, std::size_t i, const char* what) const {
    const c10::IValue v = constant(n, i, what);
    if (!v.isInt()) fail(n, std::string(n->kind().toQualString()) + ": " + what + " not an int");
    return v.toInt();
  }
  double number(const Node* n, std::size_t i, const char* what) const {
    const c10::IValue v = constant(n, i, what);
    if (v.isDouble()) return v.toDouble();
    if (v.isInt()) return double(v.toInt());
    if (v.isBool()) return v.toBool();
    fail(n, std::string(n->kind().toQualString()) + ": " + what + " not a number");
  }
  bool boolean(const Node* n, std::size_t i, const char* what) const {
    const c10::IValue v = constant(n, i, what);
    if (v.isBool()) return v.toBool();
    if (v.isInt()) return v.toInt() != 0;
    fail(n, std::string(n->kind().toQualString()) + ": " + what + " not a bool");
  }
  torch::Tensor const_tensor(const Node* n, std::size_t i, const char* what) const {
    const Val& v = get(n->inputs().at(i));
    if (v.kind != Val::kConstTensor)
      fail(n, std::string(n->kind().toQualString()) + ": " + what +
                  " must be a parameter or constant tensor");
    return v.tensor;
  }
  std::vector<std::int64_t> sizes(const Value* v, const Node* n) const {
    auto t = v->type()->cast<c10::TensorType>();
    if (t) {
      const auto s = t->sizes().concrete_sizes();
      if (s) return *s;
    }
    fail(n, "value %" + v->debugName() + " has no static shape in the traced graph");
  }

  // ---- writing ----

  std::string fresh(const std::string& hint) { return hint + "_" + std::to_string(counter_++); }

  std::string initializer(const torch::Tensor& t, const std::string& hint) {
    onnx::TensorProto* p = g_.add_initializer();
    const std::string name = fresh(hint);
    p->set_name(name);
    for (auto d : t.sizes()) p->add_dims(d);
    torch::Tensor c;
    if (t.scalar_type() == torch::kLong) {
      p->set_data_type(onnx::TensorProto::INT64);
      c = t.contiguous();
    } else {
      p->set_data_type(onnx::TensorProto::FLOAT);
      c = t.detach().to(torch::kCPU, torch::kFloat).contiguous();
    }
    p->set_raw_data(c.data_ptr(), c.numel() * c.element_size());
    return name;
  }
  std::string int64s(const std::vector<std::int64_t>& v, const std::string& hint) {
    return initializer(torch::tensor(v, torch::kLong), hint);
  }
  std::string floats(const std::vector<float>& v, const std::string& hint) {
    return initializer(torch::tensor(v, torch::kFloat), hint);
  }

  /// The ONNX name of a value used as a runtime input: constants become initializers.
  std::string runtime(const Value* v, const std::string& hint) {
    const Val& x = get(v);
    switch (x.kind) {
      case Val::kRuntime:
        return x.name;
      case Val::kConstTensor: {
        auto it = const_names_.find(v);
        if (it != const_names_.end()) return it->second;
        return const_names_[v] = initializer(x.tensor, hint);
      }
      case Val::kConst:
        if (x.ivalue.isDouble() || x.ivalue.isInt())
          return floats({float(x.ivalue.isDouble() ? x.ivalue.toDouble() : x.ivalue.toInt())},
                        hint);
        break;
      default:
        break;
    }
    runtime_error(where() + ": value %" + v->debugName() + " is not a tensor");
  }

  onnx::NodeProto* emit(const std::string& op, const std::vector<std::string>& inputs,
                        const std::vector<std::string>& outputs, const std::string& doc) {
    onnx::NodeProto* p = g_.add_node();
    p->set_op_type(op);
    p->set_name(op + "_" + std::to_string(g_.node_size() - 1));
    if (!doc.empty()) p->set_doc_string(doc);
    for (const auto& i : inputs) p->add_input(i);
    for (std::size_t k = 0; k < outputs.size(); ++k) {
      p->add_output(outputs[k]);
      producer_[outputs[k]] = {g_.node_size() - 1, int(k)};
    }
    return p;
  }
  /// Emits `op` and binds the jit output `out` to its result.
  onnx::NodeProto* emit_for(const Value* out, const std::string& op,
                            const std::vector<std::string>& inputs, const Node* n) {
    const std::string name = fresh(op);
    onnx::NodeProto* p = emit(op, inputs, {name}, scope(n));
    Val v;
    v.kind = Val::kRuntime;
    v.name = name;
    vals_[out] = v;
    return p;
  }
  void alias(const Value* out, const Value* in) { vals_[out] = get(in); }

  static void attr(onnx::NodeProto* p, const std::string& name,
                   const std::vector<std::int64_t>& v) {
    auto* a = p->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::INTS);
    for (auto x : v) a->add_ints(x);
  }
  static void attr(onnx::NodeProto* p, const std::string& name, std::int64_t v) {
    auto* a = p->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::INT);
    a->set_i(v);
  }
  static void attr_f(onnx::NodeProto* p, const std::string& name, float v) {
    auto* a = p->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::FLOAT);
    a->set_f(v);
  }
  static void attr_s(onnx::NodeProto* p, const std::string& name, const std::string& v) {
    auto* a = p->add_attribute();
    a->set_name(name);
    a->set_type(onnx::AttributeProto::STRING);
    a->set_s(v);
  }

  void rename_inputs(const std::string& from, const std::string& to) {
    for (auto& node : *g_.mutable_node())
      for (auto& in : *node.mutable_input())
        if (in == from) in = to;
  }

  void add_value_info(onnx::ValueInfoProto* info, const std::string& name, const Value* v) {
    info->set_name(name);
    auto* tt = info->mutable_type()->mutable_tensor_type();
    tt->set_elem_type(onnx::TensorProto::FLOAT);
    auto* shape = tt->mutable_shape();
    for (auto d : sizes(v, v->node())) shape->add_dim()->set_dim_value(d);
  }

  // ---- the ops ----

  void convert_node(const Node* n) {
    const std::string kind = n->kind().toQualString();
    const auto in = n->inputs();
    const Value* out = n->outputs().empty() ? nullptr : n->output(0);

    if (kind == "prim::Constant") {
      Val v;
      if (out->type()->kind() == c10::TypeKind::NoneType) {
        v.kind = Val::kNone;
      } else {
        c10::IValue iv = *torch::jit::toIValue(out);
        if (iv.isTensor()) {
          v.kind = Val::kConstTensor;
          v.tensor = iv.toTensor();
        } else {
          v.kind = Val::kConst;
          v.ivalue = iv;
        }
      }
      vals_[out] = v;
    } else if (kind == "prim::GetAttr") {
      const std::string name = n->s(c10::attr::name);
      if (in[0] != n->owningGraph()->inputs()[0])
        fail(n, "prim::GetAttr of a submodule (expected flat attributes of self)");
      Val v;
      v.kind = Val::kConstTensor;
      v.tensor = module_.attr(name).toTensor();
      auto it = options_.attribute_paths.find(name);
      v.path = it == options_.attribute_paths.end() ? name : it->second;
      vals_[out] = v;
    } else if (kind == "prim::ListConstruct" || kind == "prim::TupleConstruct") {
      bool all_const = !in.empty();
      for (const Value* i : in) all_const = all_const && get(i).kind == Val::kConst;
      Val v;
      if (all_const && get(in[0]).ivalue.isInt()) {
        std::vector<std::int64_t> xs;
        for (const Value* i : in) xs.push_back(get(i).ivalue.toInt());
        v.kind = Val::kConst;
        v.ivalue = c10::IValue(xs);
      } else if (all_const && get(in[0]).ivalue.isDouble()) {
        std::vector<double> xs;
        for (const Value* i : in) xs.push_back(get(i).ivalue.toDouble());
        v.kind = Val::kConst;
        v.ivalue = c10::IValue(xs);
      } else {
        v.kind = Val::kList;
        v.items.assign(in.begin(), in.end());
      }
      vals_[out] = v;
    } else if (kind == "aten::_convolution" || kind == "aten::conv2d") {
      convolution(n, kind == "aten::_convolution");
    } else if (kind == "aten::batch_norm") {
      batch_norm(n);
    } else if (kind == "aten::relu" || kind == "aten::relu_") {
      emit_for(out, "Relu", {runtime(in[0], "x")}, n);
    } else if (kind == "aten::sigmoid" || kind == "aten::sigmoid_") {
      emit_for(out, "Sigmoid", {runtime(in[0], "x")}, n);
    } else if (kind == "aten::sqrt" || kind == "aten::sqrt_") {
      emit_for(out, "Sqrt", {runtime(in[0], "x")}, n);
    } else if (kind == "aten::softmax") {
      softmax(n);
    } else if (kind == "aten::constant_pad_nd") {
      pad(n);
    } else if (kind == "aten::add" || kind == "aten::add_" || kind == "aten::sub" ||
               kind == "aten::sub_") {
      if (in.size() > 2 && number(n, 2, "alpha") != 1.0) fail(n, kind + " with alpha != 1");
      const bool add = kind.rfind("aten::add", 0) == 0;
      emit_for(out, add ? "Add" : "Sub", {runtime(in[0], "a"), runtime(in[1], "b")}, n);
    } else if (kind == "aten::mul" || kind == "aten::mul_") {
      emit_for(out, "Mul", {runtime(in[0], "a"), runtime(in[1], "b")}, n);
    } else if (kind == "aten::div" || kind == "aten::div_") {
      if (in.size() > 2 && !is_none(n, 2)) fail(n, kind + " with a rounding mode");
      emit_for(out, "Div", {runtime(in[0], "a"), runtime(in[1], "b")}, n);
    } else if (kind == "aten::max_pool2d") {
      pool(n, "MaxPool");
    } else if (kind == "aten::avg_pool2d") {
      pool(n, "AveragePool");
    } else if (kind == "aten::adaptive_avg_pool2d") {
      const auto o = ints(n, 1, "output_size");
      if (o != std::vector<std::int64_t>{1, 1} && o != std::vector<std::int64_t>{1})
        fail(n, "adaptive_avg_pool2d to " + join(o) + " (only 1x1 maps to ONNX here)");
      emit_for(out, "GlobalAveragePool", {runtime(in[0], "x")}, n);
    } else if (kind == "aten::mean") {
      mean(n);
    } else if (kind == "aten::std") {
      standard_deviation(n);
    } else if (kind == "aten::clamp_min" || kind == "aten::clamp") {
      clip(n, kind == "aten::clamp");
    } else if (kind == "aten::upsample_nearest2d") {
      upsample(n);
    } else if (kind == "aten::slice") {
      slice(n);
    } else if (kind == "aten::cat") {
      const Val& list = get(in[0]);
      if (list.kind != Val::kList) fail(n, "aten::cat of a non-list");
      std::vector<std::string> names;
      for (const Value* v : list.items) names.push_back(runtime(v, "cat"));
      attr(emit_for(out, "Concat", names, n), "axis", integer(n, 1, "dim"));
    } else if (kind == "aten::linear") {
      linear(n);
    } else if ((kind == "aten::t" || kind == "aten::numpy_T") &&
               get(in[0]).kind == Val::kConstTensor) {
      Val v = get(in[0]);  // a transposed weight: folded
      v.tensor = v.tensor.t();
      vals_[out] = v;
    } else if (kind == "aten::addmm") {
      // bias + mat1 @ mat2 (LibTorch's linear on 2-D inputs), beta and alpha as Gemm's.
      if (sizes(in[1], n).size() != 2) fail(n, "aten::addmm on a non-2-D input");
      // A constant mat2 goes in as [out, in] with transB = 1, the form OpenCV DNN reads.
      const Val& w = get(in[2]);
      onnx::NodeProto* p;
      if (w.kind == Val::kConstTensor) {
        p = emit_for(
            out, "Gemm",
            {runtime(in[1], "x"), initializer(w.tensor.t(), "fc_w"), runtime(in[0], "fc_b")}, n);
        attr(p, "transB", 1);
      } else {
        p = emit_for(out, "Gemm", {runtime(in[1], "x"), runtime(in[2], "w"), runtime(in[0], "b")},
                     n);
      }
      if (number(n, 3, "beta") != 1.0) attr_f(p, "beta", float(number(n, 3, "beta")));
      if (number(n, 4, "alpha") != 1.0) attr_f(p, "alpha", float(number(n, 4, "alpha")));
    } else if (kind == "aten::flatten") {
      const auto s = sizes(in[0], n);
      std::int64_t start = integer(n, 1, "start_dim"), end = integer(n, 2, "end_dim");
      if (start < 0) start += s.size();
      if (end < 0) end += s.size();
      if (end != std::int64_t(s.size()) - 1) fail(n, "aten::flatten not to the last dim");
      attr(emit_for(out, "Flatten", {runtime(in[0], "x")}, n), "axis", start);
    } else if (kind == "aten::squeeze" || kind == "aten::unsqueeze") {
      squeeze(n, kind == "aten::squeeze");
    } else if (kind == "aten::view" || kind == "aten::reshape") {
      const auto s = sizes(out, n);
      emit_for(out, "Reshape", {runtime(in[0], "x"), int64s(s, "shape")}, n);
    } else if (kind == "aten::contiguous" || kind == "aten::clone" || kind == "aten::detach") {
      alias(out, in[0]);
    } else if (kind == "aten::dropout" || kind == "aten::feature_dropout") {
      if (boolean(n, 2, "train")) fail(n, kind + " in training mode (export in eval mode)");
      alias(out, in[0]);
    } else {
      fail(n, "unsupported op " + kind);
    }
  }

  void convolution(const Node* n, bool full) {
    const auto in = n->inputs();
    torch::Tensor w = const_tensor(n, 1, "weight").to(torch::kDouble);
    if (w.dim() != 4) fail(n, "a " + std::to_string(w.dim() - 2) + "-d convolution");
    const std::int64_t out_ch = w.size(0);
    torch::Tensor b = is_none(n, 2) ? torch::zeros({out_ch}, torch::kDouble)
                                    : const_tensor(n, 2, "bias").to(torch::kDouble);
    const auto stride = ints(n, 3, "stride");
    if (!get(in[4]).ivalue.isIntList() && !get(in[4]).ivalue.isInt())
      fail(n, "convolution with string padding");
    const auto pad = ints(n, 4, "padding");
    const auto dilation = ints(n, 5, "dilation");
    std::int64_t groups;
    if (full) {
      if (boolean(n, 6, "transposed")) fail(n, "transposed convolution (ConvTranspose)");
      groups = integer(n, 8, "groups");
    } else {
      groups = integer(n, 6, "groups");
    }
    auto two = [&](std::vector<std::int64_t> v) {
      if (v.size() == 1) v.push_back(v[0]);
      return v;
    };
    const auto s2 = two(stride), p2 = two(pad), d2 = two(dilation);

    // BatchNorm folding: this conv's only use is an eval batch_norm's input.
    const Value* result = n->output();
    const auto uses = n->output()->uses();
    if (uses.size() == 1 && uses[0].offset == 0 &&
        std::string(uses[0].user->kind().toQualString()) == "aten::batch_norm") {
      const Node* bn = uses[0].user;
      const Val& mean = get(bn->inputs()[3]);
      const Val& var = get(bn->inputs()[4]);
      if (mean.kind == Val::kConstTensor && var.kind == Val::kConstTensor &&
          !boolean(bn, 5, "training")) {
        const torch::Tensor g = is_none(bn, 1) ? torch::ones({out_ch}, torch::kDouble)
                                               : const_tensor(bn, 1, "weight").to(torch::kDouble);
        const torch::Tensor beta = is_none(bn, 2) ? torch::zeros({out_ch}, torch::kDouble)
                                                  : const_tensor(bn, 2, "bias").to(torch::kDouble);
        const double eps = number(bn, 7, "eps");
        const torch::Tensor k = g / (var.tensor.to(torch::kDouble) + eps).sqrt();
        w = w * k.view({-1, 1, 1, 1});
        b = (b - mean.tensor.to(torch::kDouble)) * k + beta;
        skip_.insert(bn);
        result = bn->output();
      }
    }
    const Val& weight = get(in[1]);
    onnx::NodeProto* p =
        emit_for(result, "Conv",
                 {runtime(in[0], "x"), initializer(w, "conv_w"), initializer(b, "conv_b")}, n);
    p->set_doc_string(weight.path.empty() ? scope(n) : "module " + weight.path);
    attr(p, "kernel_shape", {w.size(2), w.size(3)});
    attr(p, "strides", s2);
    attr(p, "pads", {p2[0], p2[1], p2[0], p2[1]});
    attr(p, "dilations", d2);
    attr(p, "group", groups);
  }

  void batch_norm(const Node* n) {
    if (boolean(n, 5, "training")) fail(n, "batch_norm in training mode (export in eval mode)");
    const torch::Tensor mean = const_tensor(n, 3, "running_mean");
    const std::int64_t c = mean.numel();
    const torch::Tensor g = is_none(n, 1) ? torch::ones({c}) : const_tensor(n, 1, "weight");
    const torch::Tensor b = is_none(n, 2) ? torch::zeros({c}) : const_tensor(n, 2, "bias");
    onnx::NodeProto* p = emit_for(
        n->output(), "BatchNormalization",
        {runtime(n->inputs()[0], "x"), initializer(g, "bn_scale"), initializer(b, "bn_b"),
         initializer(mean, "bn_mean"), initializer(const_tensor(n, 4, "running_var"), "bn_var")},
        n);
    attr_f(p, "epsilon", float(number(n, 7, "eps")));
  }

  void pool(const Node* n, const std::string& op) {
    const bool max = op == "MaxPool";
    auto two = [](std::vector<std::int64_t> v) {
      if (v.size() == 1) v.push_back(v[0]);
      return v;
    };
    const auto k = two(ints(n, 1, "kernel_size"));
    auto s = ints(n, 2, "stride");
    s = s.empty() ? k : two(s);
    const auto p = two(ints(n, 3, "padding"));
    bool ceil_mode;
    std::int64_t count_include_pad = 0;
    if (max) {
      if (two(ints(n, 4, "dilation")) != std::vector<std::int64_t>{1, 1})
        fail(n, "max_pool2d with dilation");
      ceil_mode = boolean(n, 5, "ceil_mode");
    } else {
      ceil_mode = boolean(n, 4, "ceil_mode");
      // PyTorch divides a window clipped by ceil_mode by its clipped size; with zero padding
      // that is ONNX's count_include_pad = 0.
      count_include_pad = (p[0] || p[1]) && boolean(n, 5, "count_include_pad");
      if (!is_none(n, 6)) fail(n, "avg_pool2d with divisor_override");
    }
    onnx::NodeProto* node = emit_for(n->output(), op, {runtime(n->inputs()[0], "x")}, n);
    attr(node, "kernel_shape", k);
    attr(node, "strides", s);
    attr(node, "pads", {p[0], p[1], p[0], p[1]});
    attr(node, "ceil_mode", std::int64_t(ceil_mode));
    if (!max) attr(node, "count_include_pad", count_include_pad);
  }

  std::vector<std::int64_t> axes(const Node* n, std::size_t i, std::size_t rank) {
    std::vector<std::int64_t> a = ints(n, i, "dim");
    for (auto& x : a)
      if (x < 0) x += rank;
    std::sort(a.begin(), a.end());
    return a;
  }

  void mean(const Node* n) {
    const auto s = sizes(n->inputs()[0], n);
    if (n->inputs().size() < 3) fail(n, "aten::mean over all dims");
    const auto a = axes(n, 1, s.size());
    const bool keep = boolean(n, 2, "keepdim");
    if (n->inputs().size() > 3 && !is_none(n, 3)) fail(n, "aten::mean with a dtype");
    const std::string x = runtime(n->inputs()[0], "x");
    if (s.size() == 4 && a == std::vector<std::int64_t>{2, 3}) {
      const std::string pooled = fresh("gap");
      emit("GlobalAveragePool", {x}, {pooled}, scope(n));
      if (keep) {
        alias_name(n->output(), pooled);
      } else {
        attr(emit_for(n->output(), "Flatten", {pooled}, n), "axis", 1);
      }
      return;
    }
    onnx::NodeProto* p = emit_for(n->output(), "ReduceMean", {x}, n);
    attr(p, "axes", a);
    attr(p, "keepdims", std::int64_t(keep));
  }

  void alias_name(const Value* out, const std::string& name) {
    Val v;
    v.kind = Val::kRuntime;
    v.name = name;
    vals_[out] = v;
  }

  void standard_deviation(const Node* n) {
    // aten::std(self, dim, unbiased, keepdim): sqrt(mean((x - mean(x))^2) * n / (n - unbiased)).
    const auto s = sizes(n->inputs()[0], n);
    if (n->inputs().size() != 4) fail(n, "aten::std without (dim, unbiased, keepdim)");
    const auto a = axes(n, 1, s.size());
    const bool unbiased = boolean(n, 2, "unbiased"), keep = boolean(n, 3, "keepdim");
    std::int64_t count = 1;
    for (auto i : a) count *= s[i];
    const std::string x = runtime(n->inputs()[0], "x"), doc = scope(n);
    const std::string m = fresh("std_mean"), d = fresh("std_d"), sq = fresh("std_sq"),
                      v = fresh("std_var");
    auto reduce = [&](const std::string& from, const std::string& to, bool keepdims) {
      onnx::NodeProto* p = emit("ReduceMean", {from}, {to}, doc);
      attr(p, "axes", a);
      attr(p, "keepdims", std::int64_t(keepdims));
    };
    reduce(x, m, true);
    emit("Sub", {x, m}, {d}, doc);
    emit("Mul", {d, d}, {sq}, doc);
    reduce(sq, v, keep);
    std::string var = v;
    if (unbiased) {
      var = fresh("std_var_unbiased");
      emit("Mul", {v, floats({float(double(count) / double(count - 1))}, "bessel")}, {var}, doc);
    }
    emit_for(n->output(), "Sqrt", {var}, n);
  }

  void clip(const Node* n, bool both) {
    // max(x, lo) = Relu(x - lo) + lo and min(y, hi) = hi - Relu(hi - y): OpenCV DNN 4.6 reads
    // Clip only with attributes (opset < 11), and Relu, Add, Sub everywhere.
    const std::string doc = scope(n);
    std::string y = runtime(n->inputs()[0], "x");
    if (!is_none(n, 1)) {
      const std::string lo = floats({float(number(n, 1, "min"))}, "clip_min");
      const std::string d = fresh("clip_d"), r = fresh("clip_r"), m = fresh("clip_max");
      emit("Sub", {y, lo}, {d}, doc);
      emit("Relu", {d}, {r}, doc);
      emit("Add", {r, lo}, {m}, doc);
      y = m;
    }
    if (both && !is_none(n, 2)) {
      const std::string hi = floats({float(number(n, 2, "max"))}, "clip_hi");
      const std::string d = fresh("clip_d"), r = fresh("clip_r"), m = fresh("clip_min");
      emit("Sub", {hi, y}, {d}, doc);
      emit("Relu", {d}, {r}, doc);
      emit("Sub", {hi, r}, {m}, doc);
      y = m;
    }
    alias_name(n->output(), y);
  }

  void upsample(const Node* n) {
    const auto a = sizes(n->inputs()[0], n), b = sizes(n->output(), n);
    std::vector<float> scales{1, 1};
    for (int i = 2; i < 4; ++i) {
      if (b[i] % a[i] != 0)
        fail(n, "nearest upsampling " + join(a) + " -> " + join(b) + " by a non-integer factor");
      scales.push_back(float(b[i] / a[i]));
    }
    onnx::NodeProto* p = emit_for(n->output(), "Resize",
                                  {runtime(n->inputs()[0], "x"),
                                   initializer(torch::zeros({0}), "roi"), floats(scales, "scales")},
                                  n);
    // PyTorch's nearest: source index floor(dst / factor).
    attr_s(p, "mode", "nearest");
    attr_s(p, "coordinate_transformation_mode", "asymmetric");
    attr_s(p, "nearest_mode", "floor");
  }

  void slice(const Node* n) {
    const auto s = sizes(n->inputs()[0], n);
    std::int64_t dim = integer(n, 1, "dim");
    if (dim < 0) dim += s.size();
    std::int64_t start = is_none(n, 2) ? 0 : integer(n, 2, "start");
    std::int64_t end = is_none(n, 3) ? s[dim] : integer(n, 3, "end");
    const std::int64_t step = integer(n, 4, "step");
    if (start < 0) start += s[dim];
    if (end < 0) end += s[dim];
    end = std::min(end, s[dim]);
    if (start == 0 && end == s[dim] && step == 1) {
      alias(n->output(), n->inputs()[0]);  // keeps the whole axis
      return;
    }
    emit_for(n->output(), "Slice",
             {runtime(n->inputs()[0], "x"), int64s({start}, "starts"), int64s({end}, "ends"),
              int64s({dim}, "axes"), int64s({step}, "steps")},
             n);
  }

  void softmax(const Node* n) {
    // Opset 13's Softmax normalises along one axis (PyTorch's); before 13 it flattened the
    // axes from `axis` on, which is PyTorch's only for the last axis.
    const auto s = sizes(n->inputs()[0], n);
    std::int64_t dim = integer(n, 1, "dim");
    if (dim < 0) dim += s.size();
    if (n->inputs().size() > 2 && !is_none(n, 2)) fail(n, "aten::softmax with a dtype");
    const std::int64_t last = std::int64_t(s.size()) - 1;
    if (options_.opset >= 13 || dim == last) {
      attr(emit_for(n->output(), "Softmax", {runtime(n->inputs()[0], "x")}, n), "axis", dim);
      return;
    }
    // Opset 11-12: swap dim with the last axis, Softmax over the last, swap back.
    std::vector<std::int64_t> perm(s.size());
    for (std::size_t i = 0; i < perm.size(); ++i) perm[i] = std::int64_t(i);
    std::swap(perm[dim], perm[last]);
    const std::string doc = scope(n), t = fresh("softmax_t"), sm = fresh("softmax");
    attr(emit("Transpose", {runtime(n->inputs()[0], "x")}, {t}, doc), "perm", perm);
    attr(emit("Softmax", {t}, {sm}, doc), "axis", last);
    attr(emit_for(n->output(), "Transpose", {sm}, n), "perm", perm);
  }

  void pad(const Node* n) {
    // aten::constant_pad_nd(self, pad, value): pad = (last_begin, last_end, prev_begin, ...);
    // ONNX Pad (opset 11+): pads = (begin of every axis..., end of every axis...).
    const auto s = sizes(n->inputs()[0], n);
    const auto p = ints(n, 1, "pad");
    if (p.size() % 2 || p.size() / 2 > s.size()) fail(n, "aten::constant_pad_nd pad " + join(p));
    std::vector<std::int64_t> pads(2 * s.size(), 0);
    for (std::size_t k = 0; k < p.size() / 2; ++k) {
      const std::size_t axis = s.size() - 1 - k;
      if (p[2 * k] < 0 || p[2 * k + 1] < 0) fail(n, "aten::constant_pad_nd with a crop");
      pads[axis] = p[2 * k];
      pads[s.size() + axis] = p[2 * k + 1];
    }
    std::vector<std::string> inputs{runtime(n->inputs()[0], "x"), int64s(pads, "pads")};
    const double value = number(n, 2, "value");
    if (value != 0.0)  // a rank-0 constant_value; absent = 0
      inputs.push_back(initializer(torch::scalar_tensor(value, torch::kFloat), "pad_value"));
    emit_for(n->output(), "Pad", inputs, n);
  }

  void linear(const Node* n) {
    const auto s = sizes(n->inputs()[0], n);
    if (s.size() != 2) fail(n, "aten::linear on a rank-" + std::to_string(s.size()) + " input");
    const torch::Tensor w = const_tensor(n, 1, "weight");
    const torch::Tensor b = is_none(n, 2) ? torch::zeros({w.size(0)}) : const_tensor(n, 2, "bias");
    onnx::NodeProto* p =
        emit_for(n->output(), "Gemm",
                 {runtime(n->inputs()[0], "x"), initializer(w, "fc_w"), initializer(b, "fc_b")}, n);
    attr(p, "transB", 1);
  }

  void squeeze(const Node* n, bool squeeze) {
    const auto s = sizes(n->inputs()[0], n);
    std::vector<std::int64_t> a;
    if (n->inputs().size() > 1) {
      a = ints(n, 1, "dim");
      const std::size_t rank = squeeze ? s.size() : s.size() + 1;
      for (auto& x : a)
        if (x < 0) x += rank;
    } else {
      for (std::size_t i = 0; i < s.size(); ++i)
        if (s[i] == 1) a.push_back(std::int64_t(i));
    }
    if (squeeze) {  // squeezing a dim that is not 1 is a no-op in PyTorch, an error in ONNX
      std::vector<std::int64_t> keep;
      for (auto x : a)
        if (s[x] == 1) keep.push_back(x);
      a = keep;
      if (a.empty()) {
        alias(n->output(), n->inputs()[0]);
        return;
      }
    }
    // A Reshape to the static result shape: OpenCV DNN 4.6 reads no opset-13 Squeeze (axes
    // as an input), and with static shapes the two are the same.
    emit_for(n->output(), "Reshape",
             {runtime(n->inputs()[0], "x"), int64s(sizes(n->output(), n), "shape")}, n);
  }

  const torch::jit::Module& module_;
  const OnnxOptions& options_;
  onnx::GraphProto& g_;
  std::unordered_map<const Value*, Val> vals_;
  std::unordered_map<const Value*, std::string> const_names_;
  std::unordered_map<std::string, std::pair<int, int>> producer_;  // value -> (node, slot)
  std::unordered_set<const Node*> skip_;
  int counter_ = 0, index_ = 0;
};

}  // namespace

std::string to_onnx(const torch::jit::Module& traced, const OnnxOptions& options) {
  if (options.opset < 11 || options.opset > 13)
    usage_error("--opset: " + std::to_string(options.opset) + " is not supported (11 to 13)");
  std::shared_ptr<torch::jit::Graph> graph = traced.get_method("forward").graph()->copy();
  torch::jit::EliminateDeadCode(graph);

  onnx::ModelProto model;
  model.set_ir_version(onnx::IR_VERSION);
  model.set_producer_name("airtrack");
  model.set_producer_version("0.1.0");
  model.set_doc_string("exported by airtrack export (traced LibTorch graph, BatchNorm folded)");
  auto* opset = model.add_opset_import();
  opset->set_domain("");
  opset->set_version(options.opset);
  onnx::GraphProto* g = model.mutable_graph();
  g->set_name(options.graph_name);
  Converter(traced, options, *g).convert(graph);

  std::string bytes;
  if (!model.SerializeToString(&bytes))
    runtime_error("ONNX export of " + options.graph_name + ": serialisation failed");
  check_onnx(bytes, "ONNX export of " + options.graph_name);
  return bytes;
}

void check_onnx(const std::string& bytes, const std::string& where) {
  onnx::ModelProto model;
  if (!model.ParseFromString(bytes)) runtime_error(where + ": not an ONNX ModelProto");
  try {
    onnx::checker::check_model(model);
  } catch (const std::exception& e) {
    std::string what = e.what();
    runtime_error(where + ": onnx checker: " + what.substr(0, what.find('\n')));
  }
}

std::vector<std::string> onnx_op_types(const std::string& bytes) {
  onnx::ModelProto model;
  if (!model.ParseFromString(bytes)) runtime_error("not an ONNX ModelProto");
  std::vector<std::string> ops;
  for (const auto& n : model.graph().node()) ops.push_back(n.op_type());
  return ops;
}

}  // namespace airtrack::exporter
