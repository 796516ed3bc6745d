#include "mapper/angle_net.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npz.hpp"
#include "mapper/robot_model.hpp"
#include "mapper/src/predictor_isa.hpp"

#if defined(__x86_64__) || defined(__i386__)
#define H3D_X86_VARIANTS 1
#include <immintrin.h>
#else
#define H3D_X86_VARIANTS 0
#endif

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

AngleNet::AngleNet(const nn::MlpSpec& spec, Eigen::VectorXd lower, Eigen::VectorXd upper,
                   bool trainable)
    : mlp_(spec, trainable), lower_(std::move(lower)), upper_(std::move(upper)) {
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
                   Eigen::VectorXd lower, Eigen::VectorXd upper, bool trainable)
    : arch_(NetArch::kLimbs),
      mlp_(sub_spec(spec, limbs.arm_inputs(), limbs.arm_hidden,
                    static_cast<int>(layout.arm[0].size())),
           trainable),
      leg_(sub_spec(spec, 2 * limbs.limb_inputs(), limbs.leg_hidden,
                    static_cast<int>(layout.leg[0].size())),
           trainable),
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
      return no("controlled joint " + std::to_string(j) +
                (seen[j] ? " is on two limbs" : " is on no limb"));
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
      throw Error(model.source(), "limbs " + limbs[static_cast<std::size_t>(2 * pair)].name +
                                      " and " + limbs[static_cast<std::size_t>(2 * pair + 1)].name +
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

const std::vector<int>& AngleNet::hidden() const {
  return mlp_.spec().hidden;
}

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
  std::vector<nn::Tensor> t = mlp_.state();
  for (auto& x : leg_.state()) t.push_back(std::move(x));
  const std::vector<std::string> names = state_names();  // "arm." and "leg." prefixed
  for (std::size_t i = 0; i < t.size(); ++i) t[i].name = names[i];
  return t;
}

std::vector<std::string> AngleNet::state_names() const {
  if (arch_ == NetArch::kFull) return mlp_.state_names();
  std::vector<std::string> names;
  for (const auto& n : mlp_.state_names()) names.push_back("arm." + n);
  for (const auto& n : leg_.state_names()) names.push_back("leg." + n);
  return names;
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
    const auto aj = a.get<std::int64_t>("limb_arm_joints"),
               lj = a.get<std::int64_t>("limb_leg_joints");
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
  // Not trainable: the networks' gradients and moments (3x the weights) are made only if the
  // model is ever trained further, not at every start of h3d map.
  AngleNet net =
      limbs ? AngleNet(spec, limbs_spec, layout, lo, hi, false) : AngleNet(spec, lo, hi, false);
  std::vector<nn::Tensor> tensors;
  for (const std::string& name : net.state_names()) {
    if (!a.contains(name)) {
      if (name.size() > 20 && name.compare(name.size() - 19, 19, "num_batches_tracked") == 0)
        continue;
      throw Error(path, "has no tensor '" + name + "'");
    }
    auto v = a.get<double>(name);
    tensors.push_back({name, std::move(v.shape), std::move(v.data)});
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

// ---- AnglePredictor ---------------------------------------------------------------------------
// Blocks of kBlock samples go through the layers as (width x kBlock) row-major activations. Every
// stage is a template on an instruction-set variant (Isa: its vector type and the layers' register
// blocking), instantiated in block functions compiled for that instruction set (target attributes)
// and chosen at run time (detail::predictor_isa()). The templates use GCC's generic vectors, which
// become the instruction set of the function they are inlined into; a * b + c becomes an FMA where
// the target has one.

namespace {

constexpr int kBlock = 32;  // samples per block: 32 frames (full), 16 frames x 2 sides (limbs)
constexpr int kGroup = 8;   // outputs per weight group: W is (out_padded / 8) groups of (in x 8)
constexpr int kHalf = kBlock / 2;

#pragma GCC diagnostic ignored "-Wpsabi"
typedef float v4sf __attribute__((vector_size(16)));
typedef int v4si __attribute__((vector_size(16)));
typedef float v8sf __attribute__((vector_size(32)));
typedef int v8si __attribute__((vector_size(32)));
typedef float v16sf __attribute__((vector_size(64)));
typedef int v16si __attribute__((vector_size(64)));

// A variant: vectors V (ints VI) of kLanes floats; a layer's accumulators are kRows outputs x
// kCols vectors of samples, which with the kCols input vectors and a broadcast weight fit the
// registers (no spills in the inner loop).
template <class V, class VI, int R, int C>
struct Isa {
  using Vec = V;
  using IVec = VI;
  static constexpr int kLanes = static_cast<int>(sizeof(V) / sizeof(float));
  static constexpr int kRows = R, kCols = C;
  static constexpr int kTile = C * kLanes;  // samples of a layer's tile: blocks are multiples
  // Frames of a limbs half-block are multiples of this: whole vectors, two halves whole tiles.
  static constexpr int kHalfStep = kLanes > kTile / 2 ? kLanes : kTile / 2;
  static_assert(kBlock % kTile == 0 && kHalf % kHalfStep == 0 && 2 * kHalfStep % kTile == 0,
                "the blocking must tile a block");
};
// 16 xmm (SSE2, or NEON's 32): 8 accumulators, 2 inputs, the weight and a product.
using IsaDefault = Isa<v4sf, v4si, 4, 2>;
// 16 ymm: 12 accumulators (two FMA pipes of latency 4 need at least 8 chains), 2 inputs, 1
// broadcast.
using IsaAvx2 = Isa<v8sf, v8si, 6, 2>;
// 32 zmm: 16 accumulators, 2 inputs, 1 broadcast.
using IsaAvx512 = Isa<v16sf, v16si, 8, 2>;

#define H3D_VEC_INLINE __attribute__((always_inline)) inline

template <class V>
H3D_VEC_INLINE V load(const float* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class V>
H3D_VEC_INLINE void store(float* p, V v) {
  std::memcpy(p, &v, sizeof v);
}
// A broadcast. (0 + x costs an addition, for -0, but the alternatives are worse: x - 0 or a
// {x, x, ...} initialiser in these default-target templates GCC 12 builds with chains of inserts.)
template <class V>
H3D_VEC_INLINE V splat(float x) {
  return V{} + x;
}
template <class V>
H3D_VEC_INLINE V vmin(V a, V b) {
  return a < b ? a : b;
}
template <class V>
H3D_VEC_INLINE V vmax(V a, V b) {
  return a > b ? a : b;
}

// The transposes between frames (rows of 28 spec values, of 21 angles) and blocks (a row per
// value, a lane per frame) of the AVX2 and AVX-512 variants (AVX-512 CPUs have AVX2): 8 x 8
// in registers, by intrinsics in functions of their own (a call per 8 frames). The default variant
// copies value by value.
#if H3D_X86_VARIANTS
template <class I>
inline constexpr bool kAvx2Transposes = I::kLanes >= 8;

// r[i][k] <- r[k][i].
__attribute__((target("avx2,fma"), always_inline)) inline void transpose8(__m256 r[8]) {
  __m256 t[8], u[8];
  for (int k = 0; k < 8; k += 2) {
    t[k] = _mm256_unpacklo_ps(r[k], r[k + 1]);
    t[k + 1] = _mm256_unpackhi_ps(r[k], r[k + 1]);
  }
  for (int k = 0; k < 8; k += 4) {
    u[k] = _mm256_shuffle_ps(t[k], t[k + 2], 0x44);
    u[k + 1] = _mm256_shuffle_ps(t[k], t[k + 2], 0xEE);
    u[k + 2] = _mm256_shuffle_ps(t[k + 1], t[k + 3], 0x44);
    u[k + 3] = _mm256_shuffle_ps(t[k + 1], t[k + 3], 0xEE);
  }
  for (int k = 0; k < 4; ++k) {
    r[k] = _mm256_permute2f128_ps(u[k], u[k + 4], 0x20);
    r[k + 4] = _mm256_permute2f128_ps(u[k], u[k + 4], 0x31);
  }
}

// dst[i * stride + k] = f[k][i] for the 28 spec values i of eight frames f[k].
__attribute__((target("avx2,fma"))) void spec_to_lanes8(const float* const f[8], float* dst,
                                                        std::size_t stride) {
  for (std::size_t c0 = 0; c0 < 24; c0 += 8) {
    __m256 r[8];
    for (int k = 0; k < 8; ++k) r[k] = _mm256_loadu_ps(f[k] + c0);
    transpose8(r);
    for (std::size_t i = 0; i < 8; ++i) _mm256_storeu_ps(dst + (c0 + i) * stride, r[i]);
  }
  __m128 lo0 = _mm_loadu_ps(f[0] + 24), lo1 = _mm_loadu_ps(f[1] + 24),
         lo2 = _mm_loadu_ps(f[2] + 24), lo3 = _mm_loadu_ps(f[3] + 24),
         hi0 = _mm_loadu_ps(f[4] + 24), hi1 = _mm_loadu_ps(f[5] + 24),
         hi2 = _mm_loadu_ps(f[6] + 24), hi3 = _mm_loadu_ps(f[7] + 24);
  _MM_TRANSPOSE4_PS(lo0, lo1, lo2, lo3);
  _MM_TRANSPOSE4_PS(hi0, hi1, hi2, hi3);
  const __m128 lo[4] = {lo0, lo1, lo2, lo3}, hi[4] = {hi0, hi1, hi2, hi3};
  for (std::size_t i = 0; i < 4; ++i) {
    _mm_storeu_ps(dst + (24 + i) * stride, lo[i]);
    _mm_storeu_ps(dst + (24 + i) * stride + 4, hi[i]);
  }
}

// q[k * out + j] = z[j * stride + k] for frames k < n (<= 8) and values j < out; q's rows are
// written only within [0, out) (the last values by 4-, 2- and 1-float stores: AMD's masked
// stores are slow).
__attribute__((target("avx2,fma"))) void lanes_to_frames8(const float* z, std::size_t stride,
                                                          std::size_t out, std::size_t n,
                                                          float* q) {
  for (std::size_t j0 = 0; j0 < out; j0 += 8) {
    const std::size_t rows = std::min<std::size_t>(8, out - j0);
    __m256 r[8];
    for (std::size_t i = 0; i < 8; ++i)
      r[i] = i < rows ? _mm256_loadu_ps(z + (j0 + i) * stride) : _mm256_setzero_ps();
    transpose8(r);
    if (rows == 8) {
      for (std::size_t k = 0; k < n; ++k) _mm256_storeu_ps(q + k * out + j0, r[k]);
    } else {
      for (std::size_t k = 0; k < n; ++k) {
        float* d = q + k * out + j0;
        __m128 v = _mm256_castps256_ps128(r[k]);
        std::size_t m = rows;
        if (m >= 4) {
          _mm_storeu_ps(d, v);
          v = _mm256_extractf128_ps(r[k], 1);
          d += 4, m -= 4;
        }
        if (m >= 2) {
          _mm_storel_pi(reinterpret_cast<__m64*>(d), v);
          v = _mm_movehl_ps(v, v);
          d += 2, m -= 2;
        }
        if (m) _mm_store_ss(d, v);
      }
    }
  }
}

// active_inputs() of AVX-512's tiles (32 samples) and AVX2's (16): the inputs i < in of X (rows of
// kBlock, the tile's first sample at X) with any of the tile's samples not zero (NaN counts, -0
// does not), into act; returns their count. A call per layer and tile.
__attribute__((target("avx512f,avx2,fma"))) int active_inputs32(const float* X, int in, int* act) {
  const __m512 z = _mm512_setzero_ps();
  int n = 0;
  for (int i = 0; i < in; ++i, X += kBlock) {
    act[n] = i;
    n += (_mm512_cmp_ps_mask(_mm512_loadu_ps(X), z, _CMP_NEQ_UQ) |
          _mm512_cmp_ps_mask(_mm512_loadu_ps(X + 16), z, _CMP_NEQ_UQ)) != 0;
  }
  return n;
}
__attribute__((target("avx2,fma"))) int active_inputs16(const float* X, int in, int* act) {
  const __m256 z = _mm256_setzero_ps();
  int n = 0;
  for (int i = 0; i < in; ++i, X += kBlock) {
    act[n] = i;
    n += _mm256_movemask_ps(_mm256_or_ps(_mm256_cmp_ps(_mm256_loadu_ps(X), z, _CMP_NEQ_UQ),
                                         _mm256_cmp_ps(_mm256_loadu_ps(X + 8), z, _CMP_NEQ_UQ))) !=
         0;
  }
  return n;
}
#else
template <class I>
inline constexpr bool kAvx2Transposes = false;
#endif

// dst[i * stride + k] = frame k's spec value i, for k < count (a multiple of 8 for the AVX
// variants); frames from n on repeat the last one (pad_last) or are zeros.
template <class I>
H3D_VEC_INLINE void spec_to_lanes(const float* spec, std::size_t n, std::size_t count,
                                  bool pad_last, float* dst, std::size_t stride) {
  static const float zero[28] = {};
  const auto frame = [&](std::size_t k) {
    return k < n ? spec + k * 28 : pad_last ? spec + (n - 1) * 28 : zero;
  };
#if H3D_X86_VARIANTS
  if constexpr (kAvx2Transposes<I>) {
    for (std::size_t k0 = 0; k0 < count; k0 += 8) {
      const float* f[8];
      for (std::size_t k = 0; k < 8; ++k) f[k] = frame(k0 + k);
      spec_to_lanes8(f, dst + k0, stride);
    }
    return;
  }
#endif
  for (std::size_t k = 0; k < count; ++k) {
    const float* f = frame(k);
    for (std::size_t i = 0; i < 28; ++i) dst[i * stride + k] = f[i];
  }
}

// q[k * out + j] = z[j * stride + k] for frames k < n and values j < out.
template <class I>
H3D_VEC_INLINE void lanes_to_frames(const float* z, std::size_t stride, std::size_t out,
                                    std::size_t n, float* q) {
#if H3D_X86_VARIANTS
  if constexpr (kAvx2Transposes<I>) {
    for (std::size_t k0 = 0; k0 < n; k0 += 8)
      lanes_to_frames8(z + k0, stride, out, std::min<std::size_t>(8, n - k0), q + k0 * out);
    return;
  }
#endif
  for (std::size_t k = 0; k < n; ++k)
    for (std::size_t j = 0; j < out; ++j) q[k * out + j] = z[j * stride + k];
}

// exp(x) = scale (1 + q) for x clamped to [-87, 88]: scale = 2^n, n = round(x / ln 2), q = expm1(r)
// of r = x - n ln 2 in [-ln2/2, ln2/2] (Cody-Waite) by a degree-7 polynomial r + r^2 p(r);
// relative error ~2 ulp.
template <class I>
struct ExpParts {
  typename I::Vec scale, q;
};
template <class I>
H3D_VEC_INLINE ExpParts<I> exp_parts(typename I::Vec x) {
  using V = typename I::Vec;
  x = vmin(vmax(x, splat<V>(-87.0f)), splat<V>(88.0f));
  const V magic = splat<V>(12582912.0f);  // 1.5 * 2^23: adding and subtracting it rounds
  const V n = (x * 1.44269504088896341f + magic) - magic;
  const V r = (x - n * 0.693359375f) - n * -2.12194440e-4f;
  V p = splat<V>(1.9875691500e-4f);
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const typename I::IVec e = (__builtin_convertvector(n, typename I::IVec) + 127) << 23;
  ExpParts<I> out;
  std::memcpy(&out.scale, &e, sizeof out.scale);
  out.q = p * (r * r) + r;
  return out;
}
template <class I>
H3D_VEC_INLINE typename I::Vec vexp(typename I::Vec x) {
  const ExpParts<I> e = exp_parts<I>(x);
  return e.scale * e.q + e.scale;
}
// expm1 without exp's cancellation near 0: for |x| < ln2/2 (n = 0) it is q itself.
template <class I>
H3D_VEC_INLINE typename I::Vec vexpm1(typename I::Vec x) {
  const ExpParts<I> e = exp_parts<I>(x);
  return e.scale * e.q + (e.scale - 1.0f);
}

// The inputs of X (in x kBlock) that tile `tile` (samples [tile * kTile, +kTile)) needs: those
// not zero in all its samples (every input unless `skip`), in ascending order, into act; returns
// their count. -0 counts as zero, NaN as not.
template <class I>
H3D_VEC_INLINE int active_inputs(const float* X, int in, int tile, bool skip, int* act) {
  if (!skip) {
    for (int i = 0; i < in; ++i) act[i] = i;
    return in;
  }
  X += tile * I::kTile;
#if H3D_X86_VARIANTS
  if constexpr (I::kTile == 32 && I::kLanes == 16) return active_inputs32(X, in, act);
  if constexpr (I::kTile == 16 && I::kLanes == 8) return active_inputs16(X, in, act);
#endif
  int n = 0;
  for (int i = 0; i < in; ++i, X += kBlock) {
    bool any = false;
    for (int k = 0; k < I::kTile; ++k) any = any || !(X[k] == 0.0f);
    act[n] = i;
    n += any ? 1 : 0;
  }
  return n;
}

// Rows o0 .. o0 + R - 1 of Y (out x kBlock) = act(W X + b) for X (in x kBlock), samples [0, width)
// (a multiple of kTile): tiles of R outputs x kCols vectors of samples whose accumulators stay in
// registers over the whole input loop (per input: kCols loads, R broadcasts, R * kCols FMAs); the
// loop runs over tile t's inputs act[t * in ...] (nact[t] of them: active_inputs()). Row o's
// weight for input i is W[(o / 8 * in + i) * 8 + o % 8]. With OneGroup (the caller knows the rows
// are in one weight group) they are read at constant offsets from one pointer (AVX-512's 8
// pointers would not leave the loop enough general registers); else each row has its own pointer.
template <class I, int R, bool OneGroup>
H3D_VEC_INLINE void layer_rows(const float* W, const float* B, int in, int o0, bool relu,
                               const float* X, float* Y, int width, const int* act,
                               const int* nact) {
  using V = typename I::Vec;
  constexpr int L = I::kLanes, C = I::kCols, S = C * L;
  const float* w[R];
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r) {
    const auto o = static_cast<std::size_t>(o0 + r);
    w[r] = W + o / kGroup * static_cast<std::size_t>(in) * kGroup + o % kGroup;
  }
  for (int s0 = 0, t = 0; s0 < width; s0 += S, ++t) {
    V acc[R][C];
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
      for (int c = 0; c < C; ++c) acc[r][c] = splat<V>(B[o0 + r]);
    const int* const a = act + static_cast<std::size_t>(t) * static_cast<std::size_t>(in);
    const int na = nact[t];
    for (int k = 0; k < na; ++k) {
      const auto i = static_cast<std::size_t>(a[k]);
      const float* const x = X + s0 + i * kBlock;
      V xv[C];
#pragma GCC unroll 4
      for (int c = 0; c < C; ++c) xv[c] = load<V>(x + c * L);
#pragma GCC unroll 8
      for (int r = 0; r < R; ++r) {
        const float wr = OneGroup ? w[0][i * kGroup + r] : w[r][i * kGroup];
#pragma GCC unroll 4
        for (int c = 0; c < C; ++c) acc[r][c] += wr * xv[c];
      }
    }
    if (relu) {
#pragma GCC unroll 8
      for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
        for (int c = 0; c < C; ++c) acc[r][c] = vmax(acc[r][c], V{});
    }
    float* const y = Y + static_cast<std::size_t>(o0) * kBlock + s0;
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
      for (int c = 0; c < C; ++c) store(y + r * kBlock + c * L, acc[r][c]);
  }
}

// Rows of a layer fewer than a tile: `rows` (< R) of them from o0.
template <class I, int R, bool OneGroup>
H3D_VEC_INLINE void layer_tail(const float* W, const float* B, int in, int o0, int rows, bool relu,
                               const float* X, float* Y, int width, const int* act,
                               const int* nact) {
  if constexpr (R > 1) {
    if (rows == R - 1)
      layer_rows<I, R - 1, OneGroup>(W, B, in, o0, relu, X, Y, width, act, nact);
    else
      layer_tail<I, R - 1, OneGroup>(W, B, in, o0, rows, relu, X, Y, width, act, nact);
  }
}

// Y (out x kBlock) = act(W X + b) for X (in x kBlock), samples [0, width): tiles of kRows outputs,
// then the rest; only the `out` real rows (the next layer reads no padding). After a ReLU layer
// (after_relu) with finite weights, each tile leaves out the inputs that are zero in all its
// samples (act: scratch for their indices): adding w * 0 would change no sum. A rest of less than
// half a tile goes with the last whole tile into two tiles of about equal rows: a tile of few rows
// has too few accumulators to keep the FMA pipes busy.
template <class I>
H3D_VEC_INLINE void layer_impl(const AnglePredictor::Layer& l, const float* X, float* Y, int width,
                               bool after_relu, int* act) {
  using V = typename I::Vec;
  constexpr int R = I::kRows;
  // Locals: the stores are byte copies, after which members would be read again.
  const int in = l.in, out = l.out;
  const bool relu = l.relu, elu = l.elu;
  const float* const W = l.W.data();
  const float* const B = l.b.data();
  int nact[kBlock / I::kTile] = {};
  for (int t = 0; t * I::kTile < width; ++t)
    nact[t] = active_inputs<I>(X, in, t, after_relu && l.finite,
                               act + static_cast<std::size_t>(t) * static_cast<std::size_t>(in));
  // Tiles from multiples of R are in one weight group where R divides the group.
  constexpr bool aligned = kGroup % R == 0;
  int tiles = out / R;
  if (const int rest = out % R; rest > 0 && 2 * rest < R && tiles > 0) --tiles;
  int o0 = 0;
  for (int t = 0; t < tiles; ++t, o0 += R)
    layer_rows<I, R, aligned>(W, B, in, o0, relu, X, Y, width, act, nact);
  if (out - o0 > R) {  // the last whole tile and a small rest
    const int a = (out - o0 + 1) / 2;
    layer_tail<I, R, aligned>(W, B, in, o0, a, relu, X, Y, width, act, nact);
    o0 += a;
    layer_tail<I, R, false>(W, B, in, o0, out - o0, relu, X, Y, width, act, nact);
  } else {
    layer_tail<I, R, aligned>(W, B, in, o0, out - o0, relu, X, Y, width, act, nact);
  }
  if (elu) {  // on the values written, in L1
    const V zero{};
    for (std::size_t o = 0; o < static_cast<std::size_t>(out); ++o)
#pragma GCC unroll 1
      for (int k = 0; k < width; k += I::kLanes) {
        float* const y = Y + o * kBlock + k;
        const V v = load<V>(y);
        store(y, v > zero ? v : vexpm1<I>(v));
      }
  }
}

// out = clamp(sigmoid(z) * range + lo, lo, hi), or with `clamp` clamp(lo + range (1 + z) / 2, lo,
// hi), for n (a multiple of kLanes) values.
template <class I>
H3D_VEC_INLINE void output_impl(const float* z, int n, float lo, float range, float hi, bool clamp,
                                float* out) {
  using V = typename I::Vec;
  const V one = splat<V>(1.0f), vlo = splat<V>(lo), vhi = splat<V>(hi);
  for (int k = 0; k < n; k += I::kLanes) {
    const V x = load<V>(z + k);
    const V s = clamp ? 0.5f * (one + x) : one / (one + vexp<I>(-x));
    store(out + k, vmin(vmax(s * range + vlo, vlo), vhi));
  }
}

// One limb's input rows for h frames (lanes; a multiple of kHalfStep) from the transposed spec S
// (28 x 16), as limb_inputs() computes them (feature set `features`), written as rows of a
// (features x kBlock) block starting at dst.
template <class I>
H3D_VEC_INLINE void limb_rows(const float* S, int limb, bool mirror, int features, float* dst,
                              int h) {
  using V = typename I::Vec;
  constexpr int L = I::kLanes;
  const V one = splat<V>(1.0f);
  for (int c = 0; c < h; c += L) {
    V v[7];
#pragma GCC unroll 7
    for (int k = 0; k < 7; ++k) {
      v[k] = load<V>(S + (limb * 7 + k) * kHalf + c);
      if (mirror && kSpecMirror[static_cast<std::size_t>(k)] < 0) v[k] = -v[k];
    }
    float* const d = dst + c;
    int n = 0;
    for (int k = 0; k < 3; ++k) store(d + (n++) * kBlock, v[k]);
    if (features != 1)
      for (int k = 3; k < 7; ++k) store(d + (n++) * kBlock, v[k]);
    if (features == 0) continue;
    const V w = v[3], x = v[4], y = v[5], z = v[6];
    const V R[9] = {
        one - 2 * (y * y + z * z), 2 * (x * y - w * z),       2 * (x * z + w * y),
        2 * (x * y + w * z),       one - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y),       2 * (y * z + w * x),       one - 2 * (x * x + y * y)};
    for (int i = 0; i < 9; ++i) store(d + (n++) * kBlock, R[i]);
    if (features == 1) continue;
    const V r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    V r;
#pragma GCC unroll 16
    for (int k = 0; k < L; ++k) r[k] = std::sqrt(r2[k]);
    const V inv = r > splat<V>(1e-6f) ? one / r : V{};
    store(d + 16 * kBlock, r);
    for (int k = 0; k < 3; ++k) store(d + (17 + k) * kBlock, v[k] * inv);
  }
}

// What a block of frames needs: the folded layers, the output layer and scratch buffers.
struct Block {
  const std::vector<AnglePredictor::Layer>* arm;  // the full MLP, or the arm MLP
  const std::vector<AnglePredictor::Layer>* leg;  // limbs only
  const LimbLayout* layout;
  int* active;  // scratch of layer_impl: (tiles x in) input indices
  int features;
  bool arm_sees_legs;
  bool clamp;
  const float *lower, *range, *upper;
  std::size_t out;
  float *S, *xa, *ya, *xl, *yl, *z;  // scratch
};

template <class I>
H3D_VEC_INLINE float* run_layers(const std::vector<AnglePredictor::Layer>& layers, float* x,
                                 float* y, int width, int* active) {
  bool after_relu = false;
  for (const auto& l : layers) {
    layer_impl<I>(l, x, y, width, after_relu, active);
    after_relu = l.relu;
    std::swap(x, y);
  }
  return x;
}

// Raw outputs z (out rows of `stride`, `lanes` of them used) -> angles in place, then the first n
// frames out as rows of q.
template <class I>
H3D_VEC_INLINE void finish_block(const Block& b, float* z, std::size_t stride, int lanes,
                                 std::size_t n, float* q) {
  for (std::size_t j = 0; j < b.out; ++j)
    output_impl<I>(z + j * stride, lanes, b.lower[j], b.range[j], b.upper[j], b.clamp,
                   z + j * stride);
  lanes_to_frames<I>(z, stride, b.out, n, q);
}

// Full architecture: angles of n <= 32 frames (rows of 28 spec values) into q; the block is n
// rounded up to whole tiles.
template <class I>
H3D_VEC_INLINE void full_block(const Block& b, const float* spec, std::size_t n, float* q) {
  constexpr auto S = static_cast<std::size_t>(I::kTile);
  const std::size_t width = (n + S - 1) / S * S;
  spec_to_lanes<I>(spec, n, width, false, b.xa, kBlock);
  float* y = run_layers<I>(*b.arm, b.xa, b.ya, static_cast<int>(width), b.active);
  finish_block<I>(b, y, kBlock, static_cast<int>(width), n, q);
}

// Limbs architecture: angles of n <= 16 frames into q. The block is [left side | right side] of
// h frames each, n rounded up to a multiple of kHalfStep.
template <class I>
H3D_VEC_INLINE void limbs_block(const Block& b, const float* spec, std::size_t n, float* q) {
  using V = typename I::Vec;
  constexpr int L = I::kLanes;
  constexpr auto step = static_cast<std::size_t>(I::kHalfStep);
  const std::size_t hs = (n + step - 1) / step * step;
  const int h = static_cast<int>(hs);
  spec_to_lanes<I>(spec, n, hs, true, b.S, kHalf);
  const std::size_t ni = static_cast<std::size_t>(limb_feature_count(b.features));
  limb_rows<I>(b.S, 0, false, b.features, b.xa, h);
  limb_rows<I>(b.S, 1, true, b.features, b.xa + hs, h);
  if (b.arm_sees_legs) {  // [arm, its side's leg, the other leg], mirrored for the right arm
    limb_rows<I>(b.S, 2, false, b.features, b.xa + ni * kBlock, h);
    limb_rows<I>(b.S, 3, false, b.features, b.xa + 2 * ni * kBlock, h);
    limb_rows<I>(b.S, 3, true, b.features, b.xa + ni * kBlock + hs, h);
    limb_rows<I>(b.S, 2, true, b.features, b.xa + 2 * ni * kBlock + hs, h);
  }
  // Legs: [left, right] for the left leg, [mirror(right), mirror(left)] for the right leg.
  limb_rows<I>(b.S, 2, false, b.features, b.xl, h);
  limb_rows<I>(b.S, 3, false, b.features, b.xl + ni * kBlock, h);
  limb_rows<I>(b.S, 3, true, b.features, b.xl + hs, h);
  limb_rows<I>(b.S, 2, true, b.features, b.xl + ni * kBlock + hs, h);
  const float* ya = run_layers<I>(*b.arm, b.xa, b.ya, 2 * h, b.active);
  const float* yl = run_layers<I>(*b.leg, b.xl, b.yl, 2 * h, b.active);
  const LimbLayout& Lay = *b.layout;
  for (std::size_t j = 0; j < b.out; ++j)
    for (int c = 0; c < h; c += L) store(b.z + j * kHalf + c, V{});
  auto add = [&](int joint, const float* src, float w) {
    float* zj = b.z + static_cast<std::size_t>(joint) * kHalf;
    for (int c = 0; c < h; c += L) store(zj + c, load<V>(zj + c) + w * load<V>(src + c));
  };
  for (std::size_t r = 0; r < Lay.arm[0].size(); ++r) {
    add(Lay.arm[0][r], ya + r * kBlock, 1.0f);
    add(Lay.arm[1][r], ya + r * kBlock + hs, static_cast<float>(Lay.arm_sign[r]));
  }
  for (std::size_t r = 0; r < Lay.leg[0].size(); ++r) {
    const float w = static_cast<float>(Lay.leg_share(r));
    add(Lay.leg[0][r], yl + r * kBlock, w);
    add(Lay.leg[1][r], yl + r * kBlock + hs, w * static_cast<float>(Lay.leg_sign[r]));
  }
  finish_block<I>(b, b.z, kHalf, h, n, q);
}

// The block functions of each variant, compiled for its instruction set.
using BlockFn = void (*)(const Block&, const float*, std::size_t, float*);
struct BlockFns {
  BlockFn full, limbs;
};

void full_block_default(const Block& b, const float* spec, std::size_t n, float* q) {
  full_block<IsaDefault>(b, spec, n, q);
}
void limbs_block_default(const Block& b, const float* spec, std::size_t n, float* q) {
  limbs_block<IsaDefault>(b, spec, n, q);
}

#if H3D_X86_VARIANTS
__attribute__((target("avx2,fma"))) void full_block_avx2(const Block& b, const float* spec,
                                                         std::size_t n, float* q) {
  full_block<IsaAvx2>(b, spec, n, q);
}
__attribute__((target("avx2,fma"))) void limbs_block_avx2(const Block& b, const float* spec,
                                                          std::size_t n, float* q) {
  limbs_block<IsaAvx2>(b, spec, n, q);
}
__attribute__((target("avx512f,avx2,fma"))) void full_block_avx512(const Block& b,
                                                                   const float* spec, std::size_t n,
                                                                   float* q) {
  full_block<IsaAvx512>(b, spec, n, q);
}
__attribute__((target("avx512f,avx2,fma"))) void limbs_block_avx512(const Block& b,
                                                                    const float* spec,
                                                                    std::size_t n, float* q) {
  limbs_block<IsaAvx512>(b, spec, n, q);
}
#endif

#undef H3D_VEC_INLINE

BlockFns block_fns(detail::PredictorIsa isa) {
#if H3D_X86_VARIANTS
  if (isa == detail::PredictorIsa::kAvx512) return {full_block_avx512, limbs_block_avx512};
  if (isa == detail::PredictorIsa::kAvx2) return {full_block_avx2, limbs_block_avx2};
#endif
  (void)isa;
  return {full_block_default, limbs_block_default};
}

// -1 until the first predictor_isa() or set_predictor_isa().
std::atomic<int> g_isa{-1};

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
  for (const float w : l.W) l.finite = l.finite && std::isfinite(w);
  return l;
}

std::size_t max_width(const std::vector<AnglePredictor::Layer>& layers) {
  std::size_t w = static_cast<std::size_t>(layers.front().in);
  for (const auto& l : layers) w = std::max(w, static_cast<std::size_t>(l.out_padded));
  return w;
}

}  // namespace

namespace detail {

const char* isa_name(PredictorIsa isa) {
  switch (isa) {
    case PredictorIsa::kAvx2:
      return "avx2";
    case PredictorIsa::kAvx512:
      return "avx512";
    default:
      return "default";
  }
}

bool isa_compiled(PredictorIsa isa) {
  return isa == PredictorIsa::kDefault || H3D_X86_VARIANTS;
}

bool isa_supported(PredictorIsa isa) {
  if (isa == PredictorIsa::kDefault) return true;
#if H3D_X86_VARIANTS
  __builtin_cpu_init();
  const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return isa == PredictorIsa::kAvx2 ? avx2 : avx2 && __builtin_cpu_supports("avx512f");
#else
  return false;
#endif
}

PredictorIsa predictor_isa() {
  const int v = g_isa.load(std::memory_order_relaxed);
  if (v >= 0) return static_cast<PredictorIsa>(v);
  PredictorIsa isa = PredictorIsa::kDefault;
  if (const char* env = std::getenv("H3D_ISA"); env != nullptr && *env != '\0') {
    const std::string name = env;
    bool known = false;
    for (PredictorIsa i : kPredictorIsas)
      if (name == isa_name(i)) isa = i, known = true;
    if (!known) throw Error("H3D_ISA=" + name + ": expected default, avx2 or avx512");
    if (!isa_supported(isa))
      throw Error("H3D_ISA=" + name + ": this CPU or build cannot run that variant");
  } else {
    for (PredictorIsa i : kPredictorIsas)
      if (isa_supported(i)) isa = i;  // the list is in ascending order
  }
  g_isa.store(static_cast<int>(isa), std::memory_order_relaxed);
  return isa;
}

void set_predictor_isa(PredictorIsa isa) {
  if (!isa_supported(isa))
    throw Error(std::string("the predictor variant ") + isa_name(isa) +
                " does not run on this CPU or is not built in");
  g_isa.store(static_cast<int>(isa), std::memory_order_relaxed);
}

}  // namespace detail

AnglePredictor::AnglePredictor(const AngleNet& net)
    : arch_(net.arch()),
      layout_(net.layout()),
      features_(net.limb_spec().features),
      arm_sees_legs_(net.limb_spec().arm_sees_legs),
      clamp_(net.output() == NetOutput::kClamp) {
  detail::predictor_isa();  // a bad $H3D_ISA is an error here rather than in predict()
  for (const auto& L : net.mlp().layers) layers_.push_back(fold(net.mlp(), L));
  if (arch_ == NetArch::kLimbs)
    for (const auto& L : net.leg_mlp().layers) leg_layers_.push_back(fold(net.leg_mlp(), L));
  std::size_t width = max_width(layers_);
  if (!leg_layers_.empty()) width = std::max(width, max_width(leg_layers_));
  for (auto* v : {&a_, &b_, &c_, &d_}) v->assign(width * kBlock, 0.0f);
  // A layer's input indices per tile: at most `width` of them for each of the smallest tiles.
  active_.assign(width * (kBlock / IsaDefault::kTile), 0);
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
  if (frames == 0) return;
  const std::size_t out = lower_.size();
  const Block b{&layers_,  &leg_layers_,  &layout_,      active_.data(), features_, arm_sees_legs_,
                clamp_,    lower_.data(), range_.data(), upper_.data(),  out,       S_.data(),
                a_.data(), b_.data(),     c_.data(),     d_.data(),      z_.data()};
  // Frames per block: 32 (full), 16 (limbs: each frame gives two arm and two leg samples).
  const bool full = arch_ == NetArch::kFull;
  const BlockFns fns = block_fns(detail::predictor_isa());
  const BlockFn fn = full ? fns.full : fns.limbs;
  const std::size_t per = full ? kBlock : kHalf;
  for (std::size_t t0 = 0; t0 < frames; t0 += per)
    fn(b, spec + t0 * 28, std::min(per, frames - t0), q + t0 * out);
}

}  // namespace h3d::mapper
