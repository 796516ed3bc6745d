#pragma once
/// @file
/// @brief The angle signal network of the seed paper: limb specification (28) -> joint angles (21),
/// q = sigmoid(raw) * (q_max - q_min) + q_min. Model files are .npz archives with the tensor names
/// of the seed's PyTorch state dict ("network.0.weight", ...), "joint_limits" (21, 2), and a small
/// metadata entry ("h3d_metadata", JSON bytes) with the spec mode, the architecture and the
/// training settings.
///
/// Two architectures:
/// - full (the seed's): one MLP 28 -> hidden... -> 21.
/// - limbs (h3dkit's): the kinematic structure built in. An arm MLP maps one arm's 7 spec values
///   (and, with LimbNetSpec::arm_sees_legs, both legs') to that arm's joints, a leg MLP maps one
///   leg's 7 values and the other leg's 7 to that leg's joints; the right limbs go through the same
///   MLPs in the mirrored world (y -> -y: the right leg's sample is [mirror(right leg), mirror(left
///   leg)], the left's [left leg, right leg]), and a joint both legs share (NAO's HipYawPitch)
///   takes the mean of the two legs' raw outputs. Both sides stay within their own limits (the
///   sigmoid output), the coupling holds by construction, and a frame costs a fraction of the full
///   MLP's arithmetic for the same accuracy. Tensors "arm.network.K..." and "leg.network.K...", the
///   joint layout in "limb_arm_joints", "limb_leg_joints" (2 x n, controlled joint indices, left
///   row first) and "limb_arm_sign", "limb_leg_sign" (right = sign x mirrored left).

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "nn/nn.hpp"

namespace h3d::mapper {
class RobotModel;
}

namespace h3d::mapper {

/// @brief What a model file says about itself.
struct AngleNetInfo {
  std::string spec_mode = "paper";   ///< the limb specification the model was trained on
  std::string hand_offset = "seed";  ///< the arm frames of the robot spec it was trained against
  std::string source;                ///< file it was loaded from
  std::string training;              ///< training settings and results, JSON text ("" = unknown)
};

/// @brief How the controlled joints sit on the four limbs, for the limbs architecture.
struct LimbLayout {
  std::array<std::vector<int>, 2> arm, leg;  ///< [left, right]: controlled joint per chain joint
  std::vector<double> arm_sign, leg_sign;    ///< right angle = sign x the mirrored left angle
  /// @brief From a robot model: the controlled joints on the chains from the base link to each
  /// limb's link, mirror signs from the joint axes at the zero pose. @throws h3d::Error when the
  /// robot is not left-right symmetric in that sense, a controlled joint is on no limb, or a joint
  /// both legs share does not mirror onto itself.
  static LimbLayout from_model(const RobotModel& model);
  /// @brief Every controlled joint in [0, dof) appears, the sides have equal lengths.
  bool IsValid(std::size_t dof, std::string* why) const;
  /// @brief 1 for a leg joint of its own, 0.5 for one both legs share.
  double leg_share(std::size_t k) const { return leg[0][k] == leg[1][k] ? 0.5 : 1.0; }
};

/// @brief The mirror (y -> -y) of one limb's 7 spec values [px py pz qw qx qy qz].
inline constexpr std::array<double, 7> kSpecMirror{1, -1, 1, 1, -1, 1, -1};

/// @brief Inputs per limb of the limbs architecture's feature sets (LimbNetSpec::features).
inline constexpr int limb_feature_count(int features) {
  return features == 0 ? 7 : features == 1 ? 12 : 20;
}

/// @brief Names of the feature sets, by index: raw, frame, rich.
inline constexpr const char* kLimbFeatureNames[3] = {"raw", "frame", "rich"};

/// @brief Shape of a limbs network.
struct LimbNetSpec {
  std::vector<int> arm_hidden{64, 64}, leg_hidden{32, 32};
  /// Each limb's inputs, computed from its 7 spec values [p, q] (position, quaternion):
  /// 0 (raw): p, q (7); 1 (frame): p and the 9 entries of q's rotation matrix R (the target
  /// frame's axes, on which the angles depend more simply than on q) (12); 2 (rich): p, q, R, |p|
  /// and p / |p| (the limb's reach and direction, which the elbow and knee angles follow) (20).
  int features = 2;
  /// The arm MLP also sees both legs: [its arm, the leg of its side, the other leg] (mirrored with
  /// the arm for the right side). Where a thigh is (a leg swung forward or out) decides how far a
  /// hanging arm must stay out to keep clear of it; an arm MLP that cannot see the legs must keep
  /// clear of every thigh position the training poses hold.
  bool arm_sees_legs = false;
  int limb_inputs() const { return limb_feature_count(features); }
  int arm_inputs() const { return (arm_sees_legs ? 3 : 1) * limb_inputs(); }
};

/// @brief One limb's network inputs (LimbNetSpec::limb_inputs() values) from its 7 spec values,
/// mirrored first when `mirror`.
template <class S>
inline void limb_inputs(const S* v, bool mirror, int features, S* out) {
  S m[7];
  for (std::size_t k = 0; k < 7; ++k) m[k] = mirror ? static_cast<S>(kSpecMirror[k]) * v[k] : v[k];
  int n = 0;
  for (int k = 0; k < 3; ++k) out[n++] = m[k];
  if (features != 1)
    for (int k = 3; k < 7; ++k) out[n++] = m[k];
  if (features == 0) return;
  const S w = m[3], x = m[4], y = m[5], z = m[6];
  S* R = out + n;  // row-major rotation matrix of (w, x, y, z)
  R[0] = 1 - 2 * (y * y + z * z), R[1] = 2 * (x * y - w * z), R[2] = 2 * (x * z + w * y);
  R[3] = 2 * (x * y + w * z), R[4] = 1 - 2 * (x * x + z * z), R[5] = 2 * (y * z - w * x);
  R[6] = 2 * (x * z - w * y), R[7] = 2 * (y * z + w * x), R[8] = 1 - 2 * (x * x + y * y);
  if (features == 1) return;
  using std::sqrt;
  const S r = sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
  const S inv = r > S(1e-6) ? S(1) / r : S(0);
  out[16] = r, out[17] = m[0] * inv, out[18] = m[1] * inv, out[19] = m[2] * inv;
}

enum class NetArch { kFull, kLimbs };

/// @brief The output layer: sigmoid(raw) scaled to the limits (the seed's), or clamp: linear over
/// the limits and clamped, which reaches a limit exactly (the IK's optimum lies on a limit in
/// 10-20% of frames for many joints) where a sigmoid only approaches it.
enum class NetOutput { kSigmoid, kClamp };
/// @brief Training a clamp output: beyond its limit a raw output gets only the gradients that bring
/// it back, plus this weight times its squared excess, so that it neither dies nor drifts away.
inline constexpr double kClampPull = 1.0;

class AngleNet {
 public:
  AngleNet() = default;
  /// @brief A fresh network with joint limits (one entry per output).
  /// trainable = false (what load() makes): the networks' gradients and optimiser moments are
  /// made when training first needs them.
  AngleNet(const nn::MlpSpec& spec, Eigen::VectorXd lower, Eigen::VectorXd upper,
           bool trainable = true);
  /// @brief A fresh limbs network: `batch_norm`, `activation` of `spec` are used for both the arm
  /// and the leg MLP, their widths and inputs come from `limbs`.
  AngleNet(const nn::MlpSpec& spec, const LimbNetSpec& limbs, const LimbLayout& layout,
           Eigen::VectorXd lower, Eigen::VectorXd upper, bool trainable = true);

  NetArch arch() const { return arch_; }
  NetOutput output() const { return output_; }
  void set_output(NetOutput o) { output_ = o; }
  const char* arch_name() const { return arch_ == NetArch::kFull ? "full" : "limbs"; }
  const LimbLayout& layout() const { return layout_; }
  const LimbNetSpec& limb_spec() const { return limbs_; }
  int outputs() const { return static_cast<int>(lower_.size()); }
  /// @brief Hidden widths (of the arm and leg MLPs for limbs).
  const std::vector<int>& hidden() const;
  /// @brief Multiply-adds per frame of inference.
  std::size_t macs_per_frame() const;

  // Training interface, the same for both architectures. Samples are columns.
  void init(nn::Rng& rng);
  /// @brief Raw outputs (outputs x batch) of specs X (28 x batch).
  const nn::Mat<double>& forward(const nn::Mat<double>& X, bool train);
  /// @brief Accumulates the parameter gradients for dL/draw of the last forward(train).
  void backward(const nn::Mat<double>& draw);
  std::vector<nn::Param<double>*> params();
  void zero_grad();
  /// @brief Named tensors (see the file comment) and their loading.
  std::vector<nn::Tensor> state() const;
  /// @brief state()'s names, in its order, without copying the values.
  std::vector<std::string> state_names() const;
  void load_state(const std::vector<nn::Tensor>& tensors, const std::string& source);

  /// @brief Loads a model file (the seed's weights or one written by save()); the architecture is
  /// read from the tensor shapes. @throws h3d::Error naming the file and the missing or bad tensor.
  static AngleNet load(const std::string& path);
  /// @brief Writes the model atomically. @throws h3d::Error naming the file.
  void save(const std::string& path) const;

  /// @brief The full MLP (full), the arm MLP (limbs).
  nn::Mlp<double>& mlp() { return mlp_; }
  const nn::Mlp<double>& mlp() const { return mlp_; }
  /// @brief The leg MLP (limbs only).
  nn::Mlp<double>& leg_mlp() { return leg_; }
  const nn::Mlp<double>& leg_mlp() const { return leg_; }
  const Eigen::VectorXd& lower() const { return lower_; }
  const Eigen::VectorXd& upper() const { return upper_; }
  AngleNetInfo& info() { return info_; }
  const AngleNetInfo& info() const { return info_; }

  /// @brief Raw outputs -> angles (outputs x batch) by the output layer, in place.
  void scale_outputs(nn::Mat<double>& raw_to_q) const;
  /// @brief dL/draw of output `joint` for its raw value and dL/dq (training): the chain rule
  /// through the output layer, with the clamp output's rule beyond the limits (kClampPull).
  double output_gradient(int joint, double raw, double dL_dq) const;

 private:
  NetArch arch_ = NetArch::kFull;
  NetOutput output_ = NetOutput::kSigmoid;
  nn::Mlp<double> mlp_, leg_;
  LimbLayout layout_;
  LimbNetSpec limbs_;
  Eigen::VectorXd lower_, upper_;
  AngleNetInfo info_;
  nn::Mat<double> xa_, xl_, dya_, dyl_, out_;
};

/// @brief The bundled default model: data/nao/angle_net.npz (or $H3D_DATA/nao/angle_net.npz).
std::string default_model_path();
/// @brief The bundled fast model: data/nao/angle_net_fast.npz (or under $H3D_DATA).
std::string fast_model_path();
/// @brief A --model argument: "" or "default" -> default_model_path(), "fast" ->
/// fast_model_path() (unless files of those names exist), anything else a path.
std::string resolve_model_path(const std::string& arg);

/// @brief Fast inference (float, eval mode) for one thread; make one per worker.
/// BatchNorm is folded into the linear layers (eval mode); blocks of 32 samples (frames, or limbs
/// for the limbs architecture: 16 frames x 2 sides) go through register-blocked loops whose tile
/// fits the instruction set's registers (AVX-512: 8 outputs x 32 samples; AVX2 + FMA: 6 x 16;
/// otherwise 4 x 8 of 4-wide vectors), one variant chosen at run time (detail::predictor_isa(),
/// $H3D_ISA); the output sigmoid is a vectorised polynomial exp. An input that is zero in every
/// sample of a tile (a ReLU unit off in all its frames: 44% of the default model's hidden inputs
/// over 16 consecutive frames) is left out of that tile's sums, which adding w * 0 would not change
/// (the layer's weights are all finite; only a sum of exactly -0 could come out +0 instead).
class AnglePredictor {
 public:
  explicit AnglePredictor(const AngleNet& net);
  /// @brief spec: row-major (frames, 28); q: row-major (frames, 21) written, rad, within the
  /// limits.
  void predict(const float* spec, std::size_t frames, float* q);

  /// @brief One folded layer: y = act(W x + b); outputs padded to a multiple of 8, W stored as
  /// (out/8) groups of (in x 8).
  struct Layer {
    int in = 0, out = 0, out_padded = 0;
    bool relu = false, elu = false;
    bool finite = true;  // every weight finite: zero inputs may be skipped
    std::vector<float> W, b;
  };

 private:
  NetArch arch_ = NetArch::kFull;
  std::vector<Layer> layers_, leg_layers_;
  LimbLayout layout_;
  int features_ = 0;
  bool arm_sees_legs_ = false;
  bool clamp_ = false;
  std::vector<float> lower_, range_, upper_;
  std::vector<float> a_, b_, c_, d_, z_, S_;  // block activations, (width x block) each
  std::vector<int> active_;                   // a layer's non-zero inputs, per tile
};

}  // namespace h3d::mapper
