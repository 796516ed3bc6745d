// The policy as an ONNX model (sim/onnx_export.hpp).

#include "sim/onnx_export.hpp"

#include <onnx/checker.h>
#include <onnx/onnx_pb.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "formats/error.hpp"
#include "formats/files.hpp"

namespace h3d::sim {

namespace {

// Opset 10: the last where Clip takes its bounds as attributes, the only form OpenCV 4.6's dnn
// importer reads (a test runs the file there).
constexpr int kOpset = 10;

void add_tensor(onnx::GraphProto& g, const std::string& name, const std::vector<std::int64_t>& dims,
                const float* data, std::size_t n) {
  onnx::TensorProto* t = g.add_initializer();
  t->set_name(name);
  t->set_data_type(onnx::TensorProto::FLOAT);
  for (std::int64_t d : dims) t->add_dims(d);
  t->mutable_raw_data()->assign(reinterpret_cast<const char*>(data), n * sizeof(float));
}

void add_value_info(onnx::ValueInfoProto* v, const std::string& name, std::int64_t cols) {
  v->set_name(name);
  onnx::TypeProto_Tensor* tt = v->mutable_type()->mutable_tensor_type();
  tt->set_elem_type(onnx::TensorProto::FLOAT);
  tt->mutable_shape()->add_dim()->set_dim_value(1);
  tt->mutable_shape()->add_dim()->set_dim_value(cols);
}

onnx::NodeProto* add_node(onnx::GraphProto& g, const std::string& op, const std::string& name,
                          std::initializer_list<std::string> in, const std::string& out) {
  onnx::NodeProto* n = g.add_node();
  n->set_op_type(op);
  n->set_name(name);
  for (const std::string& s : in) n->add_input(s);
  n->add_output(out);
  return n;
}

}  // namespace

bool PolicyGraph::IsValid(std::string* why) const {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (obs_mean.size() == 0) return fail("the policy has no inputs");
  if (obs_std.size() != obs_mean.size()) return fail("obs_std and obs_mean differ in size");
  for (Eigen::Index i = 0; i < obs_std.size(); ++i)
    if (!(obs_std[i] > 0) || !std::isfinite(obs_std[i]) || !std::isfinite(obs_mean[i]))
      return fail("observation statistic " + std::to_string(i) + " is not finite and positive");
  if (!(obs_clip >= 0)) return fail("the observation clip must be >= 0");
  if (W.empty() || W.size() != b.size()) return fail("the policy needs layers with biases");
  Eigen::Index in = obs_mean.size();
  for (std::size_t k = 0; k < W.size(); ++k) {
    if (W[k].cols() != in || W[k].rows() != b[k].size() || W[k].rows() == 0)
      return fail("layer " + std::to_string(k) + " has inconsistent shapes");
    if (!W[k].allFinite() || !b[k].allFinite())
      return fail("layer " + std::to_string(k) + " has non-finite parameters");
    in = W[k].rows();
  }
  return true;
}

Eigen::VectorXf PolicyGraph::forward(const Eigen::VectorXf& obs) const {
  Eigen::VectorXf x = ((obs - obs_mean).array() * obs_std.array().inverse()).matrix();
  if (obs_clip > 0) x = x.cwiseMax(-obs_clip).cwiseMin(obs_clip);
  for (std::size_t k = 0; k < W.size(); ++k) {
    x = W[k] * x + b[k];
    if (k + 1 < W.size())
      x = x.unaryExpr([&](float v) { return v > 0 ? v : elu_alpha * std::expm1(v); });
  }
  return x;
}

std::string policy_onnx_bytes(const PolicyGraph& pg) {
  std::string why;
  if (!pg.IsValid(&why)) throw Error("policy.onnx: " + why);
  onnx::ModelProto m;
  m.set_ir_version(onnx::IR_VERSION);
  m.set_producer_name(pg.producer);
  m.set_producer_version("0.1.0");
  m.set_doc_string(pg.doc);
  for (const auto& [k, v] : pg.metadata) {
    onnx::StringStringEntryProto* e = m.add_metadata_props();
    e->set_key(k);
    e->set_value(v);
  }
  onnx::OperatorSetIdProto* op = m.add_opset_import();
  op->set_domain("");
  op->set_version(kOpset);
  onnx::GraphProto& g = *m.mutable_graph();
  g.set_name("policy");
  add_value_info(g.add_input(), "obs", pg.inputs());
  add_value_info(g.add_output(), "actions", pg.outputs());

  const auto n_obs = static_cast<std::int64_t>(pg.inputs());
  const Eigen::VectorXf inv_std = pg.obs_std.array().inverse();
  add_tensor(g, "obs_mean", {1, n_obs}, pg.obs_mean.data(), pg.obs_mean.size());
  add_tensor(g, "obs_inv_std", {1, n_obs}, inv_std.data(), inv_std.size());
  add_node(g, "Sub", "normalize_sub", {"obs", "obs_mean"}, "obs_centered");
  std::string x = "obs_normalized";
  add_node(g, "Mul", "normalize_mul", {"obs_centered", "obs_inv_std"}, x);
  if (pg.obs_clip > 0) {
    onnx::NodeProto* c = add_node(g, "Clip", "normalize_clip", {x}, "obs_clipped");
    for (const auto& [name, v] : {std::pair<const char*, float>{"min", -pg.obs_clip},
                                  std::pair<const char*, float>{"max", pg.obs_clip}}) {
      onnx::AttributeProto* a = c->add_attribute();
      a->set_name(name);
      a->set_type(onnx::AttributeProto::FLOAT);
      a->set_f(v);
    }
    x = "obs_clipped";
  }
  for (std::size_t k = 0; k < pg.W.size(); ++k) {
    const std::string s = std::to_string(k);
    // Gemm with transB: W is stored out x in, row-major, as PyTorch's Linear.weight.
    Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> Wr = pg.W[k];
    add_tensor(g, "actor." + s + ".weight", {Wr.rows(), Wr.cols()}, Wr.data(),
               static_cast<std::size_t>(Wr.size()));
    add_tensor(g, "actor." + s + ".bias", {pg.b[k].size()}, pg.b[k].data(),
               static_cast<std::size_t>(pg.b[k].size()));
    const bool last = k + 1 == pg.W.size();
    const std::string out = last ? "actions" : "h" + s;
    onnx::NodeProto* n = add_node(g, "Gemm", "linear_" + s,
                                  {x, "actor." + s + ".weight", "actor." + s + ".bias"},
                                  last ? out : out + "_linear");
    onnx::AttributeProto* a = n->add_attribute();
    a->set_name("transB");
    a->set_type(onnx::AttributeProto::INT);
    a->set_i(1);
    if (!last) {
      onnx::NodeProto* e = add_node(g, "Elu", "elu_" + s, {out + "_linear"}, out);
      onnx::AttributeProto* al = e->add_attribute();
      al->set_name("alpha");
      al->set_type(onnx::AttributeProto::FLOAT);
      al->set_f(pg.elu_alpha);
    }
    x = out;
  }
  try {
    onnx::checker::check_model(m);
  } catch (const std::exception& e) {
    throw Error(std::string("policy.onnx: ONNX's checker refuses the graph: ") + e.what());
  }
  std::string bytes;
  if (!m.SerializeToString(&bytes)) throw Error("policy.onnx: the model does not serialize");
  return bytes;
}

void write_policy_onnx(const PolicyGraph& g, const std::string& path) {
  const std::string bytes = policy_onnx_bytes(g);
  files::write_atomic(path, bytes);
}

std::string check_onnx_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return path + ": cannot be read";
  std::stringstream ss;
  ss << in.rdbuf();
  onnx::ModelProto m;
  if (!m.ParseFromString(ss.str())) return path + ": not an ONNX model (protobuf parse failed)";
  try {
    onnx::checker::check_model(m);
  } catch (const std::exception& e) {
    return path + ": " + e.what();
  }
  return "";
}

std::vector<std::pair<std::string, std::string>> onnx_metadata(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path, "cannot be read");
  std::stringstream ss;
  ss << in.rdbuf();
  onnx::ModelProto m;
  if (!m.ParseFromString(ss.str())) throw Error(path, "is not an ONNX model (protobuf parse failed)");
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& e : m.metadata_props()) out.emplace_back(e.key(), e.value());
  return out;
}

}  // namespace h3d::sim
