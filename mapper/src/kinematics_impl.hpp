#pragma once
// Internal: definitions of the kinematics templates. Included by kinematics.cpp (double, float) and
// by the translation units that instantiate them for ceres::Jet.

#include <cmath>
#include <vector>

#include "mapper/kinematics.hpp"

namespace h3d::mapper {

namespace detail {
// R(axis, a) by Rodrigues' formula, axis unit.
template <class S>
Mat3<S> axis_rotation(const Eigen::Vector3d& k, const S& a) {
  using std::cos;
  using std::sin;
  const S c = cos(a), s = sin(a), t = S(1) - c;
  const S x = static_cast<S>(k.x()), y = static_cast<S>(k.y()), z = static_cast<S>(k.z());
  Mat3<S> R;
  R << t * x * x + c, t * x * y - s * z, t * x * z + s * y,  //
      t * x * y + s * z, t * y * y + c, t * y * z - s * x,   //
      t * x * z - s * y, t * y * z + s * x, t * z * z + c;
  return R;
}

// R <- R Rot(e_i, a) for a coordinate axis i: two columns turn, the third stays.
template <class S>
void rotate_about_axis(Mat3<S>& R, int i, const S& a) {
  using std::cos;
  using std::sin;
  const S c = cos(a), s = sin(a);
  const int u = (i + 1) % 3, v = (i + 2) % 3;  // Rot(e_i) turns e_u towards e_v
  const Vec3<S> cu = R.col(u), cv = R.col(v);
  R.col(u) = cu * c + cv * s;
  R.col(v) = cv * c - cu * s;
}

// The child frame of joint j from its parent's (X indexed by link). Joint origins without a
// rotation and axes along a coordinate axis (every joint of NAO but HipYawPitch) take the short
// paths.
template <class S>
void fk_joint(const Joint& j, const S* q, std::vector<Frame<S>>& X) {
  const Frame<S>& P = X[static_cast<std::size_t>(j.parent)];
  Frame<S>& C = X[static_cast<std::size_t>(j.child)];
  if (j.R_PJ == Eigen::Matrix3d::Identity())
    C.R = P.R;
  else
    C.R = P.R * j.R_PJ.template cast<S>();
  C.p = P.p + P.R * j.p_PJ.template cast<S>();
  if (!j.moves()) return;
  const S value = j.value_dof >= 0
                      ? static_cast<S>(j.scale) * q[j.value_dof] + static_cast<S>(j.shift)
                      : static_cast<S>(j.shift);
  if (j.type == Joint::Type::kPrismatic) {
    C.p += C.R * (j.axis.template cast<S>() * value);
    return;
  }
  for (int i = 0; i < 3; ++i) {
    const double a = j.axis[i];
    if ((a == 1 || a == -1) && j.axis[(i + 1) % 3] == 0 && j.axis[(i + 2) % 3] == 0) {
      rotate_about_axis(C.R, i, a > 0 ? value : S(-value));
      return;
    }
  }
  C.R = C.R * detail::axis_rotation(j.axis, value);
}

template <class S>
void fk_in_base(const Frame<S>& X_RL, const Mat3<S>& Bt, const Vec3<S>& Bp, Frame<S>& X_BL) {
  X_BL.R = Bt * X_RL.R;
  X_BL.p = Bt * (X_RL.p - Bp);
}

// X_BL of the given links (all when `chain` is null: every joint's child and the root).
template <class S>
void fk_all_in_base(const RobotModel& model, FkData<S>& data, const std::vector<int>* chain) {
  const std::size_t base = static_cast<std::size_t>(model.base_link());
  const std::size_t root = static_cast<std::size_t>(model.root_link());
  const auto& joints = model.joints();
  if (base == root) {  // the usual case: the base frame is the root frame, a copy
    data.X_BL[root] = data.X_RL[root];
    if (!chain) {
      for (std::size_t i = 0; i < data.X_RL.size(); ++i) data.X_BL[i] = data.X_RL[i];
    } else {
      for (int ji : *chain) {
        const std::size_t c = static_cast<std::size_t>(joints[static_cast<std::size_t>(ji)].child);
        data.X_BL[c] = data.X_RL[c];
      }
    }
    return;
  }
  const Frame<S>& B = data.X_RL[base];
  const Mat3<S> Bt = B.R.transpose();
  if (!chain) {
    for (std::size_t i = 0; i < data.X_RL.size(); ++i)
      fk_in_base(data.X_RL[i], Bt, B.p, data.X_BL[i]);
    return;
  }
  fk_in_base(data.X_RL[root], Bt, B.p, data.X_BL[root]);
  fk_in_base(data.X_RL[base], Bt, B.p, data.X_BL[base]);
  for (int ji : *chain) {
    const std::size_t c = static_cast<std::size_t>(joints[static_cast<std::size_t>(ji)].child);
    fk_in_base(data.X_RL[c], Bt, B.p, data.X_BL[c]);
  }
}
}  // namespace detail

template <class S>
void forward_kinematics(const RobotModel& model, const S* q, FkData<S>& data) {
  const auto& links = model.links();
  const auto& joints = model.joints();
  data.X_RL.resize(links.size());
  data.X_BL.resize(links.size());
  data.X_RL[static_cast<std::size_t>(model.root_link())] = Frame<S>{};
  for (int ji : model.order()) detail::fk_joint(joints[static_cast<std::size_t>(ji)], q, data.X_RL);
  detail::fk_all_in_base(model, data, static_cast<const std::vector<int>*>(nullptr));
}

template <class S>
void forward_kinematics(const RobotModel& model, const S* q, FkData<S>& data,
                        const std::vector<int>& chain) {
  const auto& links = model.links();
  const auto& joints = model.joints();
  data.X_RL.resize(links.size());
  data.X_BL.resize(links.size());
  data.X_RL[static_cast<std::size_t>(model.root_link())] = Frame<S>{};
  for (int ji : chain) detail::fk_joint(joints[static_cast<std::size_t>(ji)], q, data.X_RL);
  detail::fk_all_in_base(model, data, &chain);
}

template <class S>
void matrix_to_quaternion(const Mat3<S>& R, S* q) {
  using std::sqrt;
  const S tr = R(0, 0) + R(1, 1) + R(2, 2);
  S w, x, y, z;
  if (tr > S(0)) {
    const S s = sqrt(tr + S(1)) * S(2);
    w = S(0.25) * s;
    x = (R(2, 1) - R(1, 2)) / s;
    y = (R(0, 2) - R(2, 0)) / s;
    z = (R(1, 0) - R(0, 1)) / s;
  } else if (R(0, 0) > R(1, 1) && R(0, 0) > R(2, 2)) {
    const S s = sqrt(S(1) + R(0, 0) - R(1, 1) - R(2, 2)) * S(2);
    w = (R(2, 1) - R(1, 2)) / s;
    x = S(0.25) * s;
    y = (R(0, 1) + R(1, 0)) / s;
    z = (R(0, 2) + R(2, 0)) / s;
  } else if (R(1, 1) > R(2, 2)) {
    const S s = sqrt(S(1) + R(1, 1) - R(0, 0) - R(2, 2)) * S(2);
    w = (R(0, 2) - R(2, 0)) / s;
    x = (R(0, 1) + R(1, 0)) / s;
    y = S(0.25) * s;
    z = (R(1, 2) + R(2, 1)) / s;
  } else {
    const S s = sqrt(S(1) + R(2, 2) - R(0, 0) - R(1, 1)) * S(2);
    w = (R(1, 0) - R(0, 1)) / s;
    x = (R(0, 2) + R(2, 0)) / s;
    y = (R(1, 2) + R(2, 1)) / s;
    z = S(0.25) * s;
  }
  if (w < S(0)) w = -w, x = -x, y = -y, z = -z;
  q[0] = w, q[1] = x, q[2] = y, q[3] = z;
}

template <class S>
void robot_spec(const RobotModel& model, const FkData<S>& data, S* spec) {
  const JointMap& map = model.map();
  const Vec3<S> origin = map.spec_origin.template cast<S>();
  for (std::size_t k = 0; k < map.limbs.size(); ++k) {
    const LimbFrame& limb = map.limbs[k];
    const Frame<S>& X = data.X_BL[static_cast<std::size_t>(model.limb_links()[k])];
    const Vec3<S> end = X.p + X.R * limb.offset.template cast<S>();
    const Vec3<S> rel = (end - origin - limb.base.template cast<S>()) / static_cast<S>(limb.length);
    S* o = spec + 7 * k;
    o[0] = rel.x(), o[1] = rel.y(), o[2] = rel.z();
    matrix_to_quaternion(X.R, o + 3);
  }
}

template <class S>
void robot_spec(const RobotModel& model, const S* q, FkData<S>& data, S* spec) {
  forward_kinematics(model, q, data);
  robot_spec(model, data, spec);
}

}  // namespace h3d::mapper
