#include "mapper/angle_net.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npz.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::mapper {

std::string default_model_path() {
  return files::data_dir() + "/nao/angle_net.npz";
}

std::string fast_model_path() {
  return files::data_dir() + "/nao/angle_net_fast.npz";
}

std::string resolve_model_path(const std::string& arg) {
  std::error_code ec;
  if (arg.empty() || (arg == "default" && !std::filesystem::exists(arg, ec)))
    return default_model_path();
  if (arg == "fast" && !std::filesystem::exists(arg, ec)) return fast_model_path();
  return arg;
}

AngleNet::AngleNet(const nn::MlpSpec& spec, Eigen::VectorXd lower, Eigen::VectorXd upper)
    : mlp_(spec), lower_(std::move(lower)), upper_(std::move(upper)) {
  if (lower_.size() != spec.outputs || upper_.size() != spec.outputs)
    throw Error("angle network: " + std::to_string(spec.outputs) + " outputs but " +
                std::to_string(lower_.size()) + " joint limits");
}

namespace {
nn::MlpSpec sub_spec(const nn::MlpSpec& spec, int inputs, const std::vector<int>& hidden,
                     int outputs) {
  nn::MlpSpec s = spec;
  s.inputs = inputs;
  s.hidden = hidden;
  s.outputs = outputs;
  return s;
}
}  // namespace

AngleNet::AngleNet(const nn::MlpSpec& spec, const LimbNetSpec& limbs, const LimbLayout& layout,
                   Eigen::VectorXd lower, Eigen::VectorXd upper)
    : arch_(NetArch::kLimbs),
      mlp_(sub_spec(spec, limbs.arm_inputs(), limbs.arm_hidden,
                    static_cast<int>(layout.arm[0].size()))),
      leg_(sub_spec(spec, 2 * limbs.limb_inputs(), limbs.leg_hidden,
                    static_cast<int>(layout.leg[0].size()))),
      layout_(layout),
      limbs_(limbs),
      lower_(std::move(lower)),
      upper_(std::move(upper)) {
  std::string why;
  if (lower_.size() != upper_.size() ||
      !layout_.IsValid(static_cast<std::size_t>(lower_.size()), &why))
    throw Error("angle network (limbs): " + (why.empty() ? "limits of unequal sizes" : why));
}

bool LimbLayout::IsValid(std::size_t dof, std::string* why) const {
  auto no = [why](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (arm[0].empty() || leg[0].empty()) return no("a limb without joints");
  if (arm[0].size() != arm[1].size() || leg[0].size() != leg[1].size() ||
      arm_sign.size() != arm[0].size() || leg_sign.size() != leg[0].size())
    return no("the left and right limbs have different numbers of joints");
  std::vector<int> seen(dof, 0);
  for (const auto* side : {&arm[0], &arm[1], &leg[0], &leg[1]})
    for (int j : *side) {
      if (j < 0 || static_cast<std::size_t>(j) >= dof)
        return no("joint index " + std::to_string(j) + " out of range");
      ++seen[static_cast<std::size_t>(j)];
    }
  for (std::size_t k = 0; k < leg[0].size(); ++k)
    if (leg[0][k] == leg[1][k]) {
      if (leg_sign[k] != 1) return no("a joint both legs share must mirror onto itself");
      --seen[static_cast<std::size_t>(leg[0][k])];
    }
  for (std::size_t j = 0; j < dof; ++j)
    if (seen[j] != 1)
      return no("controlled joint " + std::to_string(j) + (seen[j] ? " is on two limbs" : " is on no limb"));
  return true;
}

LimbLayout LimbLayout::from_model(const RobotModel& model) {
  const auto& limbs = model.map().limbs;
  if (limbs.size() != 4 || model.limb_links().size() != 4)
    throw Error(model.source(), "the limbs architecture needs the four limbs of the joint map");
  struct ChainJoint {
    int dof;  // controlled joint index
    double scale;
    Eigen::Vector3d axis;  // base frame, zero pose
    std::string name;
  };
  auto chain = [&](int limb) {
    std::vector<int> up;
    int l = model.limb_links()[static_cast<std::size_t>(limb)];
    while (l != model.base_link()) {
      const int j = model.links()[static_cast<std::size_t>(l)].parent_joint;
      if (j < 0)
        throw Error(model.source(), "limb " + limbs[static_cast<std::size_t>(limb)].name +
                                        " is not below the base link");
      up.push_back(j);
      l = model.joints()[static_cast<std::size_t>(j)].parent;
    }
    std::vector<ChainJoint> out;
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    for (auto it = up.rbegin(); it != up.rend(); ++it) {
      const Joint& J = model.joints()[static_cast<std::size_t>(*it)];
      R = R * J.R_PJ;
      if (!J.moves() || J.value_dof < 0) continue;
      if (J.shift != 0 || std::abs(std::abs(J.scale) - 1) > 1e-12)
        throw Error(model.source(), "joint " + J.name +
                                        " mimics with a scale other than +-1 or an offset: the "
                                        "limbs architecture cannot mirror it");
      out.push_back({J.value_dof, J.scale, R * J.axis, J.name});
    }
    return out;
  };
  LimbLayout L;
  for (int pair = 0; pair < 2; ++pair) {
    const auto left = chain(2 * pair), right = chain(2 * pair + 1);
    if (left.size() != right.size())
      throw Error(model.source(), "limbs " + limbs[static_cast<std::size_t>(2 * pair)].name + " and " +
                                      limbs[static_cast<std::size_t>(2 * pair + 1)].name +
                                      " have different numbers of joints");
    auto& side = pair == 0 ? L.arm : L.leg;
    auto& sign = pair == 0 ? L.arm_sign : L.leg_sign;
    for (std::size_t k = 0; k < left.size(); ++k) {
      if (left[k].scale != 1)
        throw Error(model.source(), "left joint " + left[k].name + " is not directly controlled");
      const Eigen::Vector3d m(left[k].axis.x(), -left[k].axis.y(), left[k].axis.z());
      double s;
      if ((right[k].axis + m).norm() < 1e-6)
        s = 1;  // the mirror of a rotation about a is a rotation about -M a by the same angle
      else if ((right[k].axis - m).norm() < 1e-6)
        s = -1;
      else
        throw Error(model.source(), "joints " + left[k].name + " and " + right[k].name +
                                        " are not mirror images (axes)");
      s /= right[k].scale;
      side[0].push_back(left[k].dof);
      side[1].push_back(right[k].dof);
      sign.push_back(s);
    }
  }
  std::string why;
  if (!L.IsValid(model.dof(), &why))
    throw Error(model.source(), "the limbs architecture does not fit this robot: " + why);
  return L;
}

const std::vector<int>& AngleNet::hidden() const { return mlp_.spec().hidden; }

std::size_t AngleNet::macs_per_frame() const {
  auto macs = [](const nn::Mlp<double>& m) {
    std::size_t n = 0;
    for (const auto& l : m.layers)
      n += static_cast<std::size_t>(l.W.value.rows() * l.W.value.cols());
    return n;
  };
  return arch_ == NetArch::kFull ? macs(mlp_) : 2 * (macs(mlp_) + macs(leg_));
}

void AngleNet::init(nn::Rng& rng) {
  mlp_.init(rng);
  if (arch_ == NetArch::kLimbs) leg_.init(rng);
}

const nn::Mat<double>& AngleNet::forward(const nn::Mat<double>& X, bool train) {
  if (arch_ == NetArch::kFull) return mlp_.forward(X, train);
  if (X.rows() != 28)
    throw Error("network input has " + std::to_string(X.rows()) + " features, expected 28");
  const Eigen::Index B = X.cols();
  const int n = limbs_.limb_inputs();
  xa_.resize(limbs_.arm_inputs(), 2 * B);
  xl_.resize(2 * n, 2 * B);
  for (Eigen::Index j = 0; j < B; ++j) {
    const double* x = X.col(j).data();
    limb_inputs(x, false, limbs_.features, xa_.col(j).data());
    limb_inputs(x + 7, true, limbs_.features, xa_.col(B + j).data());
    if (limbs_.arm_sees_legs) {  // [arm, its side's leg, the other leg], mirrored for the right
      limb_inputs(x + 14, false, limbs_.features, xa_.col(j).data() + n);
      limb_inputs(x + 21, false, limbs_.features, xa_.col(j).data() + 2 * n);
      limb_inputs(x + 21, true, limbs_.features, xa_.col(B + j).data() + n);
      limb_inputs(x + 14, true, limbs_.features, xa_.col(B + j).data() + 2 * n);
    }
    // The left leg's sample: [left leg, right leg]; the right's, in the mirrored world:
    // [mirror(right leg), mirror(left leg)].
    limb_inputs(x + 14, false, limbs_.features, xl_.col(j).data());
    limb_inputs(x + 21, false, limbs_.features, xl_.col(j).data() + n);
    limb_inputs(x + 21, true, limbs_.features, xl_.col(B + j).data());
    limb_inputs(x + 14, true, limbs_.features, xl_.col(B + j).data() + n);
  }
  const nn::Mat<double>& ya = mlp_.forward(xa_, train);
  const nn::Mat<double>& yl = leg_.forward(xl_, train);
  out_.setZero(lower_.size(), B);
  const LimbLayout& L = layout_;
  for (Eigen::Index j = 0; j < B; ++j) {
    for (std::size_t k = 0; k < L.arm[0].size(); ++k) {
      const auto r = static_cast<Eigen::Index>(k);
      out_(L.arm[0][k], j) += ya(r, j);
      out_(L.arm[1][k], j) += L.arm_sign[k] * ya(r, B + j);
    }
    for (std::size_t k = 0; k < L.leg[0].size(); ++k) {
      const auto r = static_cast<Eigen::Index>(k);
      const double w = L.leg_share(k);
      out_(L.leg[0][k], j) += w * yl(r, j);
      out_(L.leg[1][k], j) += w * L.leg_sign[k] * yl(r, B + j);
    }
  }
  return out_;
}

void AngleNet::backward(const nn::Mat<double>& dz) {
  if (arch_ == NetArch::kFull) {
    mlp_.backward(dz);
    return;
  }
  const Eigen::Index B = dz.cols();
  const LimbLayout& L = layout_;
  dya_.resize(static_cast<Eigen::Index>(L.arm[0].size()), 2 * B);
  dyl_.resize(static_cast<Eigen::Index>(L.leg[0].size()), 2 * B);
  for (Eigen::Index j = 0; j < B; ++j) {
    for (std::size_t k = 0; k < L.arm[0].size(); ++k) {
      const auto r = static_cast<Eigen::Index>(k);
      dya_(r, j) = dz(L.arm[0][k], j);
      dya_(r, B + j) = L.arm_sign[k] * dz(L.arm[1][k], j);
    }
    for (std::size_t k = 0; k < L.leg[0].size(); ++k) {
      const auto r = static_cast<Eigen::Index>(k);
      const double w = L.leg_share(k);
      dyl_(r, j) = w * dz(L.leg[0][k], j);
      dyl_(r, B + j) = w * L.leg_sign[k] * dz(L.leg[1][k], j);
    }
  }
  mlp_.backward(dya_);
  leg_.backward(dyl_);
}

std::vector<nn::Param<double>*> AngleNet::params() {
  std::vector<nn::Param<double>*> p = mlp_.params();
  if (arch_ == NetArch::kLimbs)
    for (auto* q : leg_.params()) p.push_back(q);
  return p;
}

void AngleNet::zero_grad() {
  mlp_.zero_grad();
  if (arch_ == NetArch::kLimbs) leg_.zero_grad();
}

std::vector<nn::Tensor> AngleNet::state() const {
  if (arch_ == NetArch::kFull) return mlp_.state();
  std::vector<nn::Tensor> t;
  for (auto x : mlp_.state()) {
    x.name = "arm." + x.name;
    t.push_back(std::move(x));
  }
  for (auto x : leg_.state()) {
    x.name = "leg." + x.name;
    t.push_back(std::move(x));
  }
  return t;
}

void AngleNet::load_state(const std::vector<nn::Tensor>& tensors, const std::string& source) {
  if (arch_ == NetArch::kFull) {
    mlp_.load_state(tensors, source);
    return;
  }
  auto sub = [&](const std::string& prefix, nn::Mlp<double>& m) {
    std::vector<nn::Tensor> part;
    for (const auto& x : tensors)
      if (x.name.compare(0, prefix.size(), prefix) == 0) {
        part.push_back(x);
        part.back().name = x.name.substr(prefix.size());
      }
    m.load_state(part, source + " (" + prefix.substr(0, prefix.size() - 1) + " network)");
  };
  sub("arm.", mlp_);
  sub("leg.", leg_);
}

AngleNet AngleNet::load(const std::string& path) {
  const npz::Archive a = npz::Archive::load(path);
  AngleNetInfo info;
  info.source = path;
  std::string activation = "relu", output = "sigmoid";
  if (a.contains("h3d_metadata")) {
    const auto bytes = a.get<std::uint8_t>("h3d_metadata");
    try {
      const auto j = nlohmann::json::parse(std::string(bytes.data.begin(), bytes.data.end()));
      info.spec_mode = j.value("spec_mode", info.spec_mode);
      info.hand_offset = j.value("hand_offset", info.hand_offset);
      activation = j.value("activation", activation);
      output = j.value("output", output);
      if (j.contains("training")) info.training = j["training"].dump();
    } catch (const nlohmann::json::exception& e) {
      throw Error(path, std::string("its h3d_metadata entry is not JSON: ") + e.what());
    }
  }
  if (output != "sigmoid" && output != "clamp")
    throw Error(path, "h3d_metadata names an unknown output \"" + output + "\"");
  // The architecture from the tensor shapes: Linear layers are the 2-d "network.K.weight".
  auto read_spec = [&](const std::string& prefix) {
    nn::MlpSpec spec;
    spec.hidden.clear();
    std::vector<int> widths;
    int inputs = -1;
    bool bn = false;
    for (int k = 0; k < 64; ++k) {
      const std::string w = prefix + "network." + std::to_string(k) + ".weight";
      if (!a.contains(w)) continue;
      const auto t = a.get<double>(w);
      if (t.rank() == 2) {
        if (inputs < 0) inputs = static_cast<int>(t.dim(1));
        widths.push_back(static_cast<int>(t.dim(0)));
      } else if (a.contains(prefix + "network." + std::to_string(k) + ".running_mean")) {
        bn = true;
      }
    }
    if (widths.empty())
      throw Error(path, "has no " + prefix + "network.K.weight tensors: not an angle network");
    spec.inputs = inputs;
    spec.outputs = widths.back();
    spec.hidden.assign(widths.begin(), widths.end() - 1);
    spec.batch_norm = bn;
    spec.activation = activation == "elu" ? nn::Activation::kELU : nn::Activation::kReLU;
    std::string why;
    if (!spec.IsValid(&why)) throw Error(path, prefix + "network: " + why);
    return spec;
  };
  const bool limbs = a.contains("arm.network.0.weight");
  const nn::MlpSpec spec = read_spec(limbs ? "arm." : "");
  LimbLayout layout;
  LimbNetSpec limbs_spec;
  int outputs = spec.outputs;
  if (limbs) {
    const nn::MlpSpec leg = read_spec("leg.");
    if (leg.batch_norm != spec.batch_norm)
      throw Error(path, "arm and leg networks differ in BatchNorm");
    limbs_spec.arm_hidden = spec.hidden;
    limbs_spec.leg_hidden = leg.hidden;
    limbs_spec.features = -1;
    for (int f = 0; f < 3; ++f)
      if (leg.inputs == 2 * limb_feature_count(f)) limbs_spec.features = f;
    limbs_spec.arm_sees_legs = limbs_spec.features >= 0 && spec.inputs == 3 * leg.inputs / 2;
    if (limbs_spec.features < 0 || (spec.inputs != leg.inputs / 2 && !limbs_spec.arm_sees_legs))
      throw Error(path, "arm network takes " + std::to_string(spec.inputs) + " and leg network " +
                            std::to_string(leg.inputs) +
                            " inputs, expected 7 (or 21) and 14, 12 (or 36) and 24 or 20 (or 60) "
                            "and 40");
    for (const char* n : {"limb_arm_joints", "limb_leg_joints", "limb_arm_sign", "limb_leg_sign"})
      if (!a.contains(n)) throw Error(path, std::string("has no tensor '") + n + "'");
    const auto aj = a.get<std::int64_t>("limb_arm_joints"), lj = a.get<std::int64_t>("limb_leg_joints");
    const auto as = a.get<double>("limb_arm_sign"), ls = a.get<double>("limb_leg_sign");
    if (aj.rank() != 2 || aj.dim(0) != 2 || lj.rank() != 2 || lj.dim(0) != 2 ||
        as.data.size() != aj.dim(1) || ls.data.size() != lj.dim(1) ||
        static_cast<int>(aj.dim(1)) != spec.outputs || static_cast<int>(lj.dim(1)) != leg.outputs)
      throw Error(path, "the limb layout tensors do not fit the arm and leg networks");
    for (int side = 0; side < 2; ++side) {
      for (std::size_t k = 0; k < aj.dim(1); ++k)
        layout.arm[static_cast<std::size_t>(side)].push_back(
            static_cast<int>(aj.data[static_cast<std::size_t>(side) * aj.dim(1) + k]));
      for (std::size_t k = 0; k < lj.dim(1); ++k)
        layout.leg[static_cast<std::size_t>(side)].push_back(
            static_cast<int>(lj.data[static_cast<std::size_t>(side) * lj.dim(1) + k]));
    }
    layout.arm_sign = as.data;
    layout.leg_sign = ls.data;
    outputs = 0;
    for (int j : layout.arm[0]) outputs = std::max(outputs, j + 1);
    for (const auto* side : {&layout.arm[1], &layout.leg[0], &layout.leg[1]})
      for (int j : *side) outputs = std::max(outputs, j + 1);
  }
  if (!a.contains("joint_limits")) throw Error(path, "has no joint_limits tensor");
  const auto lim = a.get<double>("joint_limits");
  if (lim.rank() != 2 || lim.dim(1) != 2 || static_cast<int>(lim.dim(0)) != outputs)
    throw Error(path, "joint_limits has shape " + npy::shape_str(lim.shape) + ", expected (" +
                          std::to_string(outputs) + ", 2)");
  Eigen::VectorXd lo(outputs), hi(outputs);
  for (int i = 0; i < outputs; ++i) {
    lo[i] = lim.data[2 * static_cast<std::size_t>(i)];
    hi[i] = lim.data[2 * static_cast<std::size_t>(i) + 1];
    if (!(lo[i] < hi[i])) throw Error(path, "joint_limits row " + std::to_string(i) + " is empty");
  }
  AngleNet net = limbs ? AngleNet(spec, limbs_spec, layout, lo, hi) : AngleNet(spec, lo, hi);
  std::vector<nn::Tensor> tensors;
  for (const auto& t : net.state()) {
    if (!a.contains(t.name)) {
      if (t.name.size() > 20 && t.name.compare(t.name.size() - 19, 19, "num_batches_tracked") == 0)
        continue;
      throw Error(path, "has no tensor '" + t.name + "'");
    }
    const auto v = a.get<double>(t.name);
    tensors.push_back({t.name, v.shape, v.data});
  }
  net.load_state(tensors, path);
  net.output_ = output == "clamp" ? NetOutput::kClamp : NetOutput::kSigmoid;
  net.info_ = info;
  return net;
}

void AngleNet::save(const std::string& path) const {
  npz::Writer w;
  for (const auto& t : state()) {
    if (t.name.size() > 19 && t.name.compare(t.name.size() - 19, 19, "num_batches_tracked") == 0) {
      const std::int64_t n = static_cast<std::int64_t>(t.data.at(0));
      w.add(t.name, {}, &n);
    } else {
      const std::vector<float> f(t.data.begin(), t.data.end());
      w.add(t.name, t.shape, f.data());
    }
  }
  // float64: limits rounded to float32 could lie outside the robot's (the seed's file has float32).
  std::vector<double> lim(2 * static_cast<std::size_t>(lower_.size()));
  for (Eigen::Index i = 0; i < lower_.size(); ++i) {
    lim[2 * static_cast<std::size_t>(i)] = lower_[i];
    lim[2 * static_cast<std::size_t>(i) + 1] = upper_[i];
  }
  w.add("joint_limits", {static_cast<std::size_t>(lower_.size()), 2}, lim.data());
  if (arch_ == NetArch::kLimbs) {
    auto joints = [&](const std::array<std::vector<int>, 2>& side, const char* name) {
      std::vector<std::int64_t> v;
      for (const auto& s : side) v.insert(v.end(), s.begin(), s.end());
      w.add(name, {2, side[0].size()}, v.data());
    };
    joints(layout_.arm, "limb_arm_joints");
    joints(layout_.leg, "limb_leg_joints");
    w.add("limb_arm_sign", {layout_.arm_sign.size()}, layout_.arm_sign.data());
    w.add("limb_leg_sign", {layout_.leg_sign.size()}, layout_.leg_sign.data());
  }
  nlohmann::ordered_json meta;
  meta["format"] = "h3dkit angle signal network 1";
  meta["architecture"] = arch_name();
  meta["spec_mode"] = info_.spec_mode;
  meta["hand_offset"] = info_.hand_offset;
  meta["activation"] = mlp_.spec().activation == nn::Activation::kELU ? "elu" : "relu";
  meta["output"] = output_ == NetOutput::kClamp ? "clamp" : "sigmoid";
  meta["inputs"] = 28;
  meta["hidden"] = mlp_.spec().hidden;
  if (arch_ == NetArch::kLimbs) {
    meta["leg_hidden"] = leg_.spec().hidden;
    meta["limb_features"] = kLimbFeatureNames[limbs_.features];
    meta["arm_inputs"] = limbs_.arm_sees_legs ? "arm+legs" : "arm";
  }
  meta["outputs"] = lower_.size();
  meta["batch_norm"] = mlp_.spec().batch_norm;
  meta["macs_per_frame"] = macs_per_frame();
  if (!info_.training.empty()) meta["training"] = nlohmann::ordered_json::parse(info_.training);
  const std::string text = meta.dump(1);
  const std::vector<std::uint8_t> bytes(text.begin(), text.end());
  w.add("h3d_metadata", {bytes.size()}, bytes.data());
  w.save(path);
}

void AngleNet::scale_outputs(nn::Mat<double>& z) const {
  for (Eigen::Index c = 0; c < z.cols(); ++c)
    for (Eigen::Index r = 0; r < z.rows(); ++r) {
      const double range = upper_[r] - lower_[r];
      if (output_ == NetOutput::kClamp) {  // linear over the range, clamped
        z(r, c) = std::min(std::max(lower_[r] + range * 0.5 * (1 + z(r, c)), lower_[r]), upper_[r]);
      } else {
        const double s = 1.0 / (1.0 + std::exp(-z(r, c)));
        z(r, c) = s * range + lower_[r];
      }
    }
}

double AngleNet::output_gradient(int joint, double raw, double g) const {
  const double range = upper_[joint] - lower_[joint];
  if (output_ == NetOutput::kSigmoid) {
    const double s = 1.0 / (1.0 + std::exp(-raw));
    return g * s * (1 - s) * range;
  }
  const double d = g * 0.5 * range;  // as if linear beyond the limit
  if (raw > 1) return (d > 0 ? d : 0.0) + 2 * kClampPull * (raw - 1);
  if (raw < -1) return (d < 0 ? d : 0.0) + 2 * kClampPull * (raw + 1);
  return d;
}

namespace {

constexpr int kBlock = 32;  // samples per block
constexpr int kGroup = 8;   // outputs whose accumulators stay in registers together
constexpr int kHalf = kBlock / 2;

#pragma GCC diagnostic ignored "-Wpsabi"
typedef float v16sf __attribute__((vector_size(64)));
typedef int v16si __attribute__((vector_size(64)));

__attribute__((always_inline)) inline v16sf load16(const float* p) {
  v16sf v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
__attribute__((always_inline)) inline void store16(float* p, v16sf v) { std::memcpy(p, &v, sizeof v); }

// Y (out_padded x kBlock) = act(W X + b) for X (in x kBlock); accumulators of kGroup outputs x
// kBlock samples (16 vectors with AVX-512) stay in registers over the whole input loop.
__attribute__((always_inline)) inline void layer_impl(const AnglePredictor::Layer& l,
                                                      const float* X, float* Y) {
  // Locals: the stores below are byte copies, after which members would be read again.
  const int groups = l.out_padded / kGroup, in = l.in;
  const bool relu = l.relu, elu = l.elu;
  const float* const W = l.W.data();
  const float* const B = l.b.data();
  const v16sf zero = {};
  for (int g = 0; g < groups; ++g) {
    v16sf acc[kGroup][2];
    const float* bias = B + static_cast<std::size_t>(g) * kGroup;
#pragma GCC unroll 8
    for (int r = 0; r < kGroup; ++r) acc[r][0] = acc[r][1] = zero + bias[r];
    const float* w = W + static_cast<std::size_t>(g) * static_cast<std::size_t>(in) * kGroup;
    for (int i = 0; i < in; ++i) {
      const v16sf x0 = load16(X + static_cast<std::size_t>(i) * kBlock);
      const v16sf x1 = load16(X + static_cast<std::size_t>(i) * kBlock + 16);
      const float* wi = w + static_cast<std::size_t>(i) * kGroup;
#pragma GCC unroll 8
      for (int r = 0; r < kGroup; ++r) {
        acc[r][0] += wi[r] * x0;
        acc[r][1] += wi[r] * x1;
      }
    }
    float* y = Y + static_cast<std::size_t>(g) * kGroup * kBlock;
    if (relu) {
#pragma GCC unroll 8
      for (int r = 0; r < kGroup; ++r) {
        acc[r][0] = acc[r][0] > zero ? acc[r][0] : zero;
        acc[r][1] = acc[r][1] > zero ? acc[r][1] : zero;
      }
    }
#pragma GCC unroll 8
    for (int r = 0; r < kGroup; ++r) {
      store16(y + r * kBlock, acc[r][0]);
      store16(y + r * kBlock + 16, acc[r][1]);
    }
    if (elu)
      for (int k = 0; k < kGroup * kBlock; ++k) y[k] = y[k] > 0.0f ? y[k] : std::expm1(y[k]);
  }
}

// exp for x in [-87, 88] (clamped): 2^n p(r), Cody-Waite reduction and a degree-6 polynomial on
// [-ln2/2, ln2/2]; relative error ~2 ulp.
__attribute__((always_inline)) inline v16sf exp16(v16sf x) {
  const v16sf hi = {} , lo = {};
  x = x < hi + 88.0f ? x : hi + 88.0f;
  x = x > lo - 87.0f ? x : lo - 87.0f;
  const v16sf magic = hi + 12582912.0f;  // 1.5 * 2^23: adding and subtracting it rounds
  const v16sf n = (x * 1.44269504088896341f + magic) - magic;
  const v16sf r = (x - n * 0.693359375f) - n * -2.12194440e-4f;
  v16sf p = hi + 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * (r * r) + r + 1.0f;
  const v16si e = (__builtin_convertvector(n, v16si) + 127) << 23;
  v16sf scale;
  std::memcpy(&scale, &e, sizeof scale);
  return p * scale;
}

// out = clamp(sigmoid(z) * range + lo, lo, lo + range), or with `clamp` clamp(lo + range (1 + z) / 2,
// lo, lo + range), for n (a multiple of 16) values.
__attribute__((always_inline)) inline void output_impl(const float* z, int n, float lo, float range,
                                                       float hi, bool clamp, float* out) {
  const v16sf one = v16sf{} + 1.0f, vlo = v16sf{} + lo, vhi = v16sf{} + hi;
  for (int k = 0; k < n; k += 16) {
    const v16sf x = load16(z + k);
    const v16sf s = clamp ? 0.5f * (one + x) : one / (one + exp16(-x));
    v16sf q = s * range + vlo;
    q = q > vlo ? q : vlo;
    q = q < vhi ? q : vhi;
    store16(out + k, q);
  }
}

// One limb's input rows for 16 frames (lanes) from the transposed spec S (28 x 16), as
// limb_inputs() computes them (feature set `features`), written as rows of a (features x kBlock)
// block starting at dst.
__attribute__((always_inline)) inline void limb_rows(const float* S, int limb, bool mirror,
                                                     int features, float* dst) {
  v16sf v[7];
  for (int k = 0; k < 7; ++k) {
    v[k] = load16(S + (limb * 7 + k) * kHalf);
    if (mirror && kSpecMirror[static_cast<std::size_t>(k)] < 0) v[k] = -v[k];
  }
  int n = 0;
  for (int k = 0; k < 3; ++k) store16(dst + (n++) * kBlock, v[k]);
  if (features != 1)
    for (int k = 3; k < 7; ++k) store16(dst + (n++) * kBlock, v[k]);
  if (features == 0) return;
  const v16sf w = v[3], x = v[4], y = v[5], z = v[6], one = v16sf{} + 1.0f;
  const v16sf R[9] = {one - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                      2 * (x * y + w * z), one - 2 * (x * x + z * z), 2 * (y * z - w * x),
                      2 * (x * z - w * y), 2 * (y * z + w * x), one - 2 * (x * x + y * y)};
  for (int i = 0; i < 9; ++i) store16(dst + (n++) * kBlock, R[i]);
  if (features == 1) return;
  const v16sf r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
  float r2s[16], rs[16], invs[16];
  store16(r2s, r2);
  for (int k = 0; k < 16; ++k) {
    rs[k] = std::sqrt(r2s[k]);
    invs[k] = rs[k] > 1e-6f ? 1.0f / rs[k] : 0.0f;
  }
  const v16sf inv = load16(invs);
  store16(dst + 16 * kBlock, load16(rs));
  for (int k = 0; k < 3; ++k) store16(dst + (17 + k) * kBlock, v[k] * inv);
}

// What a block of frames needs: the folded layers, the output layer and scratch buffers.
struct Block {
  const std::vector<AnglePredictor::Layer>* arm;  // the full MLP, or the arm MLP
  const std::vector<AnglePredictor::Layer>* leg;  // limbs only
  const LimbLayout* layout;
  int features;
  bool clamp;
  const float *lower, *range, *upper;
  std::size_t out;
  float *S, *xa, *ya, *xl, *yl, *z;  // scratch
};

__attribute__((always_inline)) inline const float* run_layers(
    const std::vector<AnglePredictor::Layer>& layers, float* x, float* y) {
  for (const auto& l : layers) {
    layer_impl(l, x, y);
    std::swap(x, y);
  }
  return x;
}

// Raw outputs z (out x lanes) -> angles, then n frames out as rows of q.
__attribute__((always_inline)) inline void finish_block(const Block& b, int lanes, std::size_t n,
                                                        float* q) {
  const auto stride = static_cast<std::size_t>(lanes);
  for (std::size_t j = 0; j < b.out; ++j)
    output_impl(b.z + j * stride, lanes, b.lower[j], b.range[j], b.upper[j], b.clamp,
                b.z + j * stride);
  for (std::size_t k = 0; k < n; ++k)
    for (std::size_t j = 0; j < b.out; ++j) q[k * b.out + j] = b.z[j * stride + k];
}

// Full architecture: angles of n <= 32 frames (rows of 28 spec values) into q.
__attribute__((target_clones("avx512f", "avx2", "default"))) void full_block(
    const Block& b, const float* spec, std::size_t n, float* q) {
  for (std::size_t i = 0; i < 28; ++i)
    for (std::size_t k = 0; k < kBlock; ++k) b.xa[i * kBlock + k] = k < n ? spec[k * 28 + i] : 0.0f;
  const float* y = run_layers(*b.arm, b.xa, b.ya);
  std::memcpy(b.z, y, b.out * kBlock * sizeof(float));
  finish_block(b, kBlock, n, q);
}

// Limbs architecture: angles of n <= 16 frames into q.
__attribute__((target_clones("avx512f", "avx2", "default"))) void limbs_block(
    const Block& b, const float* spec, std::size_t n, float* q) {
  for (std::size_t k = 0; k < kHalf; ++k) {
    const float* f = spec + std::min(k, n - 1) * 28;  // pad with the last frame
    for (std::size_t i = 0; i < 28; ++i) b.S[i * kHalf + k] = f[i];
  }
  const int ni = limb_feature_count(b.features);
  limb_rows(b.S, 0, false, b.features, b.xa);
  limb_rows(b.S, 1, true, b.features, b.xa + kHalf);
  // Legs: [left, right] for the left leg, [mirror(right), mirror(left)] for the right leg.
  limb_rows(b.S, 2, false, b.features, b.xl);
  limb_rows(b.S, 3, false, b.features, b.xl + ni * kBlock);
  limb_rows(b.S, 3, true, b.features, b.xl + kHalf);
  limb_rows(b.S, 2, true, b.features, b.xl + ni * kBlock + kHalf);
  const float* ya = run_layers(*b.arm, b.xa, b.ya);
  const float* yl = run_layers(*b.leg, b.xl, b.yl);
  const LimbLayout& L = *b.layout;
  for (std::size_t j = 0; j < b.out; ++j) store16(b.z + j * kHalf, v16sf{});
  auto add = [&](int joint, const float* src, float w) {
    float* zj = b.z + static_cast<std::size_t>(joint) * kHalf;
    store16(zj, load16(zj) + w * load16(src));
  };
  for (std::size_t r = 0; r < L.arm[0].size(); ++r) {
    add(L.arm[0][r], ya + r * kBlock, 1.0f);
    add(L.arm[1][r], ya + r * kBlock + kHalf, static_cast<float>(L.arm_sign[r]));
  }
  for (std::size_t r = 0; r < L.leg[0].size(); ++r) {
    const float w = static_cast<float>(L.leg_share(r));
    add(L.leg[0][r], yl + r * kBlock, w);
    add(L.leg[1][r], yl + r * kBlock + kHalf, w * static_cast<float>(L.leg_sign[r]));
  }
  finish_block(b, kHalf, n, q);
}

AnglePredictor::Layer fold(const nn::Mlp<double>& mlp, const nn::Mlp<double>::Layer& L) {
  const double eps = mlp.spec().bn_eps;
  AnglePredictor::Layer l;
  l.in = static_cast<int>(L.W.value.cols());
  l.out = static_cast<int>(L.W.value.rows());
  l.out_padded = (l.out + kGroup - 1) / kGroup * kGroup;
  l.relu = L.act && mlp.spec().activation == nn::Activation::kReLU;
  l.elu = L.act && mlp.spec().activation == nn::Activation::kELU;
  l.W.assign(static_cast<std::size_t>(l.in * l.out_padded), 0.0f);
  l.b.assign(static_cast<std::size_t>(l.out_padded), 0.0f);
  for (int o = 0; o < l.out; ++o) {
    // Eval-mode BatchNorm folded in: gamma (W x + b - mean) / sqrt(var + eps) + beta.
    double scale = 1, shift = 0;
    if (L.bn) {
      scale = L.gamma.value(o, 0) / std::sqrt(L.running_var[o] + eps);
      shift = L.beta.value(o, 0) - scale * L.running_mean[o];
    }
    const int g = o / kGroup, r = o % kGroup;
    for (int i = 0; i < l.in; ++i)
      l.W[static_cast<std::size_t>((g * l.in + i) * kGroup + r)] =
          static_cast<float>(scale * L.W.value(o, i));
    l.b[static_cast<std::size_t>(o)] = static_cast<float>(scale * L.b.value(o, 0) + shift);
  }
  return l;
}

std::size_t max_width(const std::vector<AnglePredictor::Layer>& layers) {
  std::size_t w = static_cast<std::size_t>(layers.front().in);
  for (const auto& l : layers) w = std::max(w, static_cast<std::size_t>(l.out_padded));
  return w;
}

}  // namespace

AnglePredictor::AnglePredictor(const AngleNet& net)
    : arch_(net.arch()), layout_(net.layout()), features_(net.limb_spec().features),
      clamp_(net.output() == NetOutput::kClamp) {
  for (const auto& L : net.mlp().layers) layers_.push_back(fold(net.mlp(), L));
  if (arch_ == NetArch::kLimbs)
    for (const auto& L : net.leg_mlp().layers) leg_layers_.push_back(fold(net.leg_mlp(), L));
  std::size_t width = max_width(layers_);
  if (!leg_layers_.empty()) width = std::max(width, max_width(leg_layers_));
  for (auto* v : {&a_, &b_, &c_, &d_}) v->assign(width * kBlock, 0.0f);
  z_.assign(static_cast<std::size_t>(net.outputs()) * kBlock, 0.0f);
  S_.assign(28 * kHalf, 0.0f);
  for (Eigen::Index i = 0; i < net.lower().size(); ++i) {
    // The float limits inside the double ones, so that no rounded angle is outside its limit.
    float lo = static_cast<float>(net.lower()[i]), hi = static_cast<float>(net.upper()[i]);
    if (static_cast<double>(lo) < net.lower()[i]) lo = std::nextafter(lo, hi);
    if (static_cast<double>(hi) > net.upper()[i]) hi = std::nextafter(hi, lo);
    lower_.push_back(lo);
    upper_.push_back(hi);
    range_.push_back(static_cast<float>(net.upper()[i] - net.lower()[i]));
  }
}

void AnglePredictor::predict(const float* spec, std::size_t frames, float* q) {
  const std::size_t out = lower_.size();
  const Block b{&layers_,       &leg_layers_,  &layout_,      features_, clamp_,
                lower_.data(),  range_.data(), upper_.data(), out,       S_.data(),
                a_.data(),      b_.data(),     c_.data(),     d_.data(), z_.data()};
  // Frames per block: 32 (full), 16 (limbs: each frame gives two arm and two leg samples).
  const bool full = arch_ == NetArch::kFull;
  const std::size_t per = full ? kBlock : kHalf;
  for (std::size_t t0 = 0; t0 < frames; t0 += per) {
    const std::size_t n = std::min(per, frames - t0);
    (full ? full_block : limbs_block)(b, spec + t0 * 28, n, q + t0 * out);
  }
}

}  // namespace h3d::mapper
