#pragma once
/// @file
/// @brief The NPR objective of the seed (pipeline.md section 3) between a predicted limb
/// specification and a target one, templated on the scalar (double, float, ceres::Jet), and the
/// smooth residual form the IK minimises.
///
/// A limb specification is 4 limbs x [px, py, pz, qw, qx, qy, qz] (rows: left arm, right arm, left
/// leg, right leg; positions normalised by the limb length, unit quaternions).
///
/// The seed's loss, exactly:
///   L_trans = 219.6 * MSE(arm positions) + 248.09 * MSE(leg positions), each MSE the mean of the
///             squared differences over 2 limbs x 3 coordinates;
///   L_quat  = mean over the 4 limbs of 2 acos(min(|w|, 1 - 1e-6)) in DEGREES, w the scalar part of
///             q_target * q_pred^-1 (so L_quat is never below 0.162 degrees: the clamp's floor);
///   L       = w_trans L_trans + w_quat L_quat (seed: 1, 1).
///
/// What the IK minimises (npr_residuals): a sum of squared residuals equal to
///   w_trans L_trans + w_quat * mean_k rho(theta_k) (+ the IK's smoothness term),
/// theta_k the exact rotation error 2 atan2(|v|, |w|) in degrees (no clamp) and
/// rho(theta) = delta (sqrt(1 + (theta / delta)^2) - 1) (pseudo-Huber, delta =
/// rotation_smoothing_deg). rho is within delta of theta (theta - delta <= rho <= theta) and
/// quadratic below delta: L_quat's acos has an infinite slope at a perfect match and |theta| a
/// cone, which stall gradient methods; rho has neither, and its minimiser is the same exact match
/// when the target is reachable. Each limb's rotation residual is the 3-vector
/// sqrt(w_quat / 4 * rho(theta)) * v / |v|, smooth through v = 0 (or, for Ceres, a residual linear
/// in theta under a SoftLOne loss that applies the same rho: see NprResidualWeights).

#include <array>
#include <cmath>
#include <string>

namespace h3d::mapper {

/// @brief Limbs of a specification, in its row order.
inline constexpr int kNprLimbs = 4;
/// @brief The seed's clamp of |w| before acos.
inline constexpr double kNprQuatClamp = 1 - 1e-6;
inline constexpr double kNprPi = 3.14159265358979323846;

/// @brief Weights of the NPR objective. Defaults: the seed's loss.
struct NprWeights {
  double trans = 1;  ///< w_trans
  double quat = 1;   ///< w_quat
  /// Factor of each limb's squared position error, divided by the 6 values of its pair (the seed's
  /// limb lengths in mm: 219.6 for arms, 248.09 for legs).
  std::array<double, 4> position_scale{219.6, 219.6, 248.09, 248.09};
  std::array<double, 4> limb_position{1, 1, 1, 1};  ///< per-limb multiplier of the position term
  std::array<double, 4> limb_rotation{1, 1, 1, 1};  ///< per-limb multiplier of the rotation term

  /// @brief All finite and >= 0. On false, *why (when given) says which.
  bool IsValid(std::string* why) const;
};

/// @brief One limb's error.
struct LimbError {
  double position = 0;      ///< |p - p_target|, normalised (spec units)
  double position_m = 0;    ///< the same in metres (times the robot's limb length)
  double rotation_deg = 0;  ///< exact angle of q_target * q_pred^-1, degrees (no clamp)
};

/// @brief The seed's NPR numbers of one prediction (or their mean over frames).
struct NprReport {
  double trans = 0;  ///< L_trans
  double quat = 0;   ///< L_quat, degrees (with the seed's clamp)
  double total = 0;  ///< w_trans L_trans + w_quat L_quat
  std::array<LimbError, 4> limbs{};
};

/// @brief Coefficients of npr_residuals() derived once from the weights.
///
/// Two forms of the rotation residual, with the same sum of squares after the loss:
/// - smooth (default): the pseudo-Huber is inside the residual, |r|^2 = w_quat / 4 * rho(theta);
/// - linear: |r| = sqrt(b / (2 delta)) * theta (b = w_quat * limb_rotation / 4), linear in the
///   angle, for a solver that applies the pseudo-Huber itself as a robust loss on |r|^2:
///   2 a^2 (sqrt(1 + |r|^2 / a^2) - 1) with a = loss_scale (Ceres's SoftLOneLoss(a)) gives back
///   b * rho(theta). Gauss-Newton models the linear form far better.
struct NprResidualWeights {
  std::array<double, 4> position{};  ///< sqrt(w_trans * limb_position * position_scale / 6)
  /// smooth: sqrt(b / delta) * 360 / pi; linear: sqrt(b / (2 delta)) * 360 / pi
  std::array<double, 4> rotation{};
  std::array<double, 4> loss_scale{};  ///< linear form: a = sqrt(b delta / 2)
  double x_per_rad = 0;                ///< 360 / (pi delta): theta / delta per rad of atan2(|v|, w)
  bool linear = false;
  static NprResidualWeights from(const NprWeights& w, double rotation_smoothing_deg,
                                 bool linear = false);
};

/// @brief Residuals of the rotation and position of one limb: 6 values (3 position, 3 rotation).
/// `pred7`, `target7`: [p, q]; quaternions unit (normalise the target once beforehand).
template <class S, class T>
void npr_limb_residuals(int limb, const S* pred7, const T* target7, const NprResidualWeights& w,
                        S* r6) {
  using std::atan2;
  using std::sqrt;
  const double a = w.position[static_cast<std::size_t>(limb)];
  for (int i = 0; i < 3; ++i) r6[i] = static_cast<S>(a) * (pred7[i] - static_cast<S>(target7[i]));
  // e = q_target * conj(q_pred), sign chosen so that its scalar part is >= 0.
  const S tw = static_cast<S>(target7[3]), tx = static_cast<S>(target7[4]),
          ty = static_cast<S>(target7[5]), tz = static_cast<S>(target7[6]);
  const S& pw = pred7[3];
  const S& px = pred7[4];
  const S& py = pred7[5];
  const S& pz = pred7[6];
  S ew = tw * pw + tx * px + ty * py + tz * pz;
  S ex = pw * tx - tw * px - (ty * pz - tz * py);
  S ey = pw * ty - tw * py - (tz * px - tx * pz);
  S ez = pw * tz - tw * pz - (tx * py - ty * px);
  if (ew < S(0)) ew = -ew, ex = -ex, ey = -ey, ez = -ez;
  const S s2 = ex * ex + ey * ey + ez * ez;
  // A = atan2(s, w) / s, smooth in s (its series below 1e-8).
  S A, s;
  if (s2 > S(1e-16)) {
    s = sqrt(s2);
    A = atan2(s, ew) / s;
  } else {
    s = S(0);
    A = (S(1) - s2 / (S(3) * ew * ew)) / ew;
  }
  S F = static_cast<S>(w.rotation[static_cast<std::size_t>(limb)]) * A;
  if (!w.linear) {
    const S x = static_cast<S>(w.x_per_rad) * (s * A);  // theta / delta
    F = F / sqrt(sqrt(S(1) + x * x) + S(1));
  }
  r6[3] = F * ex;
  r6[4] = F * ey;
  r6[5] = F * ez;
}

/// @brief npr_limb_residuals() of the 4 limbs: 24 values, limb k at 6k.
template <class S, class T>
void npr_residuals(const S* pred28, const T* target28, const NprResidualWeights& w, S* r24) {
  for (int k = 0; k < kNprLimbs; ++k)
    npr_limb_residuals(k, pred28 + 7 * k, target28 + 7 * k, w, r24 + 6 * k);
}

/// @brief |w| of q_target * q_pred^-1 (the cosine of half the rotation error).
template <class S, class T>
S npr_abs_w(const S* q_pred, const T* q_target) {
  using std::abs;
  return abs(static_cast<S>(q_target[0]) * q_pred[0] + static_cast<S>(q_target[1]) * q_pred[1] +
             static_cast<S>(q_target[2]) * q_pred[2] + static_cast<S>(q_target[3]) * q_pred[3]);
}

/// @brief The seed's NPR loss L (see the file comment), its terms in *l_trans and *l_quat (degrees)
/// when given. Quaternions are used as given.
template <class S, class T>
S npr_loss(const S* pred28, const T* target28, const NprWeights& w = {}, S* l_trans = nullptr,
           S* l_quat = nullptr) {
  using std::acos;
  S trans = S(0), quat = S(0);
  for (int k = 0; k < kNprLimbs; ++k) {
    const S* p = pred28 + 7 * k;
    const T* t = target28 + 7 * k;
    const std::size_t ku = static_cast<std::size_t>(k);
    S d2 = S(0);
    for (int i = 0; i < 3; ++i) {
      const S d = p[i] - static_cast<S>(t[i]);
      d2 += d * d;
    }
    trans += static_cast<S>(w.limb_position[ku] * w.position_scale[ku] / 6) * d2;
    S aw = npr_abs_w(p + 3, t + 3);
    if (aw > S(kNprQuatClamp)) aw = S(kNprQuatClamp);
    quat += static_cast<S>(w.limb_rotation[ku] * 2 * 180 / kNprPi / kNprLimbs) * acos(aw);
  }
  if (l_trans) *l_trans = trans;
  if (l_quat) *l_quat = quat;
  return static_cast<S>(w.trans) * trans + static_cast<S>(w.quat) * quat;
}

/// @brief The seed's NPR numbers and each limb's errors of a prediction (double). The target's
/// quaternions are normalised first. `limb_length_m`: the robot's limb lengths (the spec's
/// normalisation), for the errors in metres.
NprReport npr_report(const double* pred28, const double* target28,
                     const std::array<double, 4>& limb_length_m, const NprWeights& w = {});

/// @brief Exact rotation angle (rad) between two unit quaternions (w,x,y,z): 2 atan2(|v|, |w|) of
/// a * b^-1.
double quaternion_angle(const double* a, const double* b);

/// @brief Running mean of reports: add() each frame, then mean().
class NprMean {
 public:
  void add(const NprReport& r);
  NprReport mean() const;
  std::size_t count() const { return n_; }

 private:
  NprReport sum_{};
  std::size_t n_ = 0;
};

extern template void npr_residuals<double, double>(const double*, const double*,
                                                   const NprResidualWeights&, double*);
extern template double npr_loss<double, double>(const double*, const double*, const NprWeights&,
                                                double*, double*);
extern template float npr_loss<float, float>(const float*, const float*, const NprWeights&, float*,
                                             float*);

}  // namespace h3d::mapper
