#include "mapper/angle_net.hpp"

#include <cmath>
#include <cstdlib>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/npz.hpp"

#ifndef H3D_SOURCE_DATA_DIR
#define H3D_SOURCE_DATA_DIR "data"
#endif

namespace h3d::mapper {

std::string default_model_path() {
  const char* env = std::getenv("H3D_DATA");
  return std::string(env ? env : H3D_SOURCE_DATA_DIR) + "/nao/angle_net.npz";
}

AngleNet::AngleNet(const nn::MlpSpec& spec, Eigen::VectorXd lower, Eigen::VectorXd upper)
    : mlp_(spec), lower_(std::move(lower)), upper_(std::move(upper)) {
  if (lower_.size() != spec.outputs || upper_.size() != spec.outputs)
    throw Error("angle network: " + std::to_string(spec.outputs) + " outputs but " +
                std::to_string(lower_.size()) + " joint limits");
}

AngleNet AngleNet::load(const std::string& path) {
  const npz::Archive a = npz::Archive::load(path);
  AngleNetInfo info;
  info.source = path;
  std::string activation = "relu";
  if (a.contains("h3d_metadata")) {
    const auto bytes = a.get<std::uint8_t>("h3d_metadata");
    try {
      const auto j = nlohmann::json::parse(std::string(bytes.data.begin(), bytes.data.end()));
      info.spec_mode = j.value("spec_mode", info.spec_mode);
      info.hand_offset = j.value("hand_offset", info.hand_offset);
      activation = j.value("activation", activation);
      if (j.contains("training")) info.training = j["training"].dump();
    } catch (const nlohmann::json::exception& e) {
      throw Error(path, std::string("its h3d_metadata entry is not JSON: ") + e.what());
    }
  }
  // The architecture from the tensor shapes: Linear layers are the 2-d "network.K.weight".
  nn::MlpSpec spec;
  spec.hidden.clear();
  std::vector<int> widths;
  int inputs = -1;
  bool bn = false;
  for (int k = 0; k < 64; ++k) {
    const std::string w = "network." + std::to_string(k) + ".weight";
    if (!a.contains(w)) continue;
    const auto t = a.get<double>(w);
    if (t.rank() == 2) {
      if (inputs < 0) inputs = static_cast<int>(t.dim(1));
      widths.push_back(static_cast<int>(t.dim(0)));
    } else if (a.contains("network." + std::to_string(k) + ".running_mean")) {
      bn = true;
    }
  }
  if (widths.empty()) throw Error(path, "has no network.K.weight tensors: not an angle network");
  spec.inputs = inputs;
  spec.outputs = widths.back();
  spec.hidden.assign(widths.begin(), widths.end() - 1);
  spec.batch_norm = bn;
  spec.activation = activation == "elu" ? nn::Activation::kELU : nn::Activation::kReLU;
  if (!a.contains("joint_limits")) throw Error(path, "has no joint_limits tensor");
  const auto lim = a.get<double>("joint_limits");
  if (lim.rank() != 2 || lim.dim(1) != 2 || static_cast<int>(lim.dim(0)) != spec.outputs)
    throw Error(path, "joint_limits has shape " + npy::shape_str(lim.shape) + ", expected (" +
                          std::to_string(spec.outputs) + ", 2)");
  Eigen::VectorXd lo(spec.outputs), hi(spec.outputs);
  for (int i = 0; i < spec.outputs; ++i) {
    lo[i] = lim.data[2 * static_cast<std::size_t>(i)];
    hi[i] = lim.data[2 * static_cast<std::size_t>(i) + 1];
    if (!(lo[i] < hi[i])) throw Error(path, "joint_limits row " + std::to_string(i) + " is empty");
  }
  AngleNet net(spec, lo, hi);
  std::vector<nn::Tensor> tensors;
  for (const auto& t : net.mlp_.state()) {
    if (!a.contains(t.name)) {
      if (t.name.size() > 20 && t.name.compare(t.name.size() - 19, 19, "num_batches_tracked") == 0)
        continue;
      throw Error(path, "has no tensor '" + t.name + "'");
    }
    const auto v = a.get<double>(t.name);
    tensors.push_back({t.name, v.shape, v.data});
  }
  net.mlp_.load_state(tensors, path);
  net.info_ = info;
  return net;
}

void AngleNet::save(const std::string& path) const {
  npz::Writer w;
  for (const auto& t : mlp_.state()) {
    if (t.name.size() > 19 && t.name.compare(t.name.size() - 19, 19, "num_batches_tracked") == 0) {
      const std::int64_t n = static_cast<std::int64_t>(t.data.at(0));
      w.add(t.name, {}, &n);
    } else {
      const std::vector<float> f(t.data.begin(), t.data.end());
      w.add(t.name, t.shape, f.data());
    }
  }
  std::vector<float> lim(2 * static_cast<std::size_t>(lower_.size()));
  for (Eigen::Index i = 0; i < lower_.size(); ++i) {
    lim[2 * static_cast<std::size_t>(i)] = static_cast<float>(lower_[i]);
    lim[2 * static_cast<std::size_t>(i) + 1] = static_cast<float>(upper_[i]);
  }
  w.add("joint_limits", {static_cast<std::size_t>(lower_.size()), 2}, lim.data());
  nlohmann::ordered_json meta;
  meta["format"] = "h3dkit angle signal network 1";
  meta["spec_mode"] = info_.spec_mode;
  meta["hand_offset"] = info_.hand_offset;
  meta["activation"] = mlp_.spec().activation == nn::Activation::kELU ? "elu" : "relu";
  meta["inputs"] = mlp_.spec().inputs;
  meta["hidden"] = mlp_.spec().hidden;
  meta["outputs"] = mlp_.spec().outputs;
  meta["batch_norm"] = mlp_.spec().batch_norm;
  if (!info_.training.empty()) meta["training"] = nlohmann::ordered_json::parse(info_.training);
  const std::string text = meta.dump(1);
  const std::vector<std::uint8_t> bytes(text.begin(), text.end());
  w.add("h3d_metadata", {bytes.size()}, bytes.data());
  w.save(path);
}

void AngleNet::scale_outputs(nn::Mat<double>& z, nn::Mat<double>* dq_draw) const {
  if (dq_draw) dq_draw->resize(z.rows(), z.cols());
  for (Eigen::Index c = 0; c < z.cols(); ++c)
    for (Eigen::Index r = 0; r < z.rows(); ++r) {
      const double s = 1.0 / (1.0 + std::exp(-z(r, c)));
      const double range = upper_[r] - lower_[r];
      z(r, c) = s * range + lower_[r];
      if (dq_draw) (*dq_draw)(r, c) = s * (1 - s) * range;
    }
}

namespace {

constexpr int kBlock = 32;  // frames per block: the accumulators of one output stay in registers

// Y (out x kBlock) = act(W X + b) for X (in x kBlock).
__attribute__((target_clones("avx512f", "avx2", "default"))) void block_layer(
    const AnglePredictor::Layer& l, const float* X, float* Y) {
  for (int o = 0; o < l.out; ++o) {
    float acc[kBlock];
    for (int k = 0; k < kBlock; ++k) acc[k] = l.b[static_cast<std::size_t>(o)];
    const float* w = l.W.data() + static_cast<std::size_t>(o) * static_cast<std::size_t>(l.in);
    for (int i = 0; i < l.in; ++i) {
      const float wi = w[i];
      const float* x = X + static_cast<std::size_t>(i) * kBlock;
      for (int k = 0; k < kBlock; ++k) acc[k] += wi * x[k];
    }
    float* y = Y + static_cast<std::size_t>(o) * kBlock;
    if (l.relu) {
      for (int k = 0; k < kBlock; ++k) y[k] = acc[k] > 0.0f ? acc[k] : 0.0f;
    } else if (l.elu) {
      for (int k = 0; k < kBlock; ++k) y[k] = acc[k] > 0.0f ? acc[k] : std::expm1(acc[k]);
    } else {
      for (int k = 0; k < kBlock; ++k) y[k] = acc[k];
    }
  }
}

}  // namespace

AnglePredictor::AnglePredictor(const AngleNet& net) {
  const nn::Mlp<double>& mlp = net.mlp();
  const double eps = mlp.spec().bn_eps;
  int width = mlp.spec().inputs;
  for (const auto& L : mlp.layers) {
    Layer l;
    l.in = static_cast<int>(L.W.value.cols());
    l.out = static_cast<int>(L.W.value.rows());
    l.relu = L.act && mlp.spec().activation == nn::Activation::kReLU;
    l.elu = L.act && mlp.spec().activation == nn::Activation::kELU;
    l.W.resize(static_cast<std::size_t>(l.in * l.out));
    l.b.resize(static_cast<std::size_t>(l.out));
    for (int o = 0; o < l.out; ++o) {
      // Eval-mode BatchNorm folded in: gamma (W x + b - mean) / sqrt(var + eps) + beta.
      double scale = 1, shift = 0;
      if (L.bn) {
        scale = L.gamma.value(o, 0) / std::sqrt(L.running_var[o] + eps);
        shift = L.beta.value(o, 0) - scale * L.running_mean[o];
      }
      for (int i = 0; i < l.in; ++i)
        l.W[static_cast<std::size_t>(o * l.in + i)] = static_cast<float>(scale * L.W.value(o, i));
      l.b[static_cast<std::size_t>(o)] = static_cast<float>(scale * L.b.value(o, 0) + shift);
    }
    width = std::max(width, l.out);
    layers_.push_back(std::move(l));
  }
  a_.resize(static_cast<std::size_t>(width) * kBlock);
  b_.resize(static_cast<std::size_t>(width) * kBlock);
  for (Eigen::Index i = 0; i < net.lower().size(); ++i) {
    lower_.push_back(static_cast<float>(net.lower()[i]));
    range_.push_back(static_cast<float>(net.upper()[i] - net.lower()[i]));
  }
}

void AnglePredictor::predict(const float* spec, std::size_t frames, float* q) {
  const int in = layers_.front().in, out = layers_.back().out;
  for (std::size_t t0 = 0; t0 < frames; t0 += kBlock) {
    const std::size_t n = std::min<std::size_t>(kBlock, frames - t0);
    for (int i = 0; i < in; ++i)
      for (std::size_t k = 0; k < kBlock; ++k)
        a_[static_cast<std::size_t>(i) * kBlock + k] =
            k < n ? spec[(t0 + k) * static_cast<std::size_t>(in) + static_cast<std::size_t>(i)]
                  : 0.0f;
    float* x = a_.data();
    float* y = b_.data();
    for (const Layer& l : layers_) {
      block_layer(l, x, y);
      std::swap(x, y);
    }
    for (std::size_t k = 0; k < n; ++k) {
      float* row = q + (t0 + k) * static_cast<std::size_t>(out);
      for (int r = 0; r < out; ++r) {
        const float z = x[static_cast<std::size_t>(r) * kBlock + k];
        const float sgm = 1.0f / (1.0f + std::exp(-z));
        // Within the limits also after rounding: the sigmoid can round to exactly 0 or 1.
        row[r] =
            std::min(std::max(sgm * range_[static_cast<std::size_t>(r)] +
                                  lower_[static_cast<std::size_t>(r)],
                              lower_[static_cast<std::size_t>(r)]),
                     lower_[static_cast<std::size_t>(r)] + range_[static_cast<std::size_t>(r)]);
      }
    }
  }
}

}  // namespace h3d::mapper
