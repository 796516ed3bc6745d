// The IK problem (groups, residuals, analytic Jacobians), the options, the frame and clip solvers
// and their summaries. The solver back ends are in ik_nlopt.cpp and ik_ceres.cpp.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <numeric>

#include "formats/error.hpp"
#include "mapper/ik.hpp"
#include "mapper/src/ik_problem.hpp"

namespace h3d::mapper {

// ---------------------------------------------------------------------------------------------
// Options

const char* ik_method_name(IkMethod m) {
  return m == IkMethod::kCeres ? "ceres" : "nlopt";
}

IkMethod parse_ik_method(const std::string& name) {
  if (name == "nlopt") return IkMethod::kNlopt;
  if (name == "ceres") return IkMethod::kCeres;
  throw Error("unknown IK method '" + name + "' (expected nlopt or ceres)");
}

namespace {
const char* const kNloptAlgorithms[] = {"LD_LBFGS",      "LD_SLSQP",  "LD_TNEWTON_PRECOND_RESTART",
                                        "LD_VAR2",       "LN_BOBYQA", "LN_COBYLA",
                                        "LN_NELDERMEAD", "LN_SBPLX"};
const char* const kCeresAlgorithms[] = {"LEVENBERG_MARQUARDT", "DOGLEG"};
}  // namespace

bool IkOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (!algorithm.empty()) {
    bool known = false;
    if (method == IkMethod::kNlopt) {
      for (const char* a : kNloptAlgorithms) known = known || algorithm == a;
    } else {
      for (const char* a : kCeresAlgorithms) known = known || algorithm == a;
    }
    if (!known) {
      std::string list;
      if (method == IkMethod::kNlopt) {
        for (const char* a : kNloptAlgorithms) list += std::string(list.empty() ? "" : ", ") + a;
      } else {
        for (const char* a : kCeresAlgorithms) list += std::string(list.empty() ? "" : ", ") + a;
      }
      return fail("unknown " + std::string(ik_method_name(method)) + " algorithm '" + algorithm +
                  "' (expected one of " + list + ")");
    }
  }
  std::string w;
  if (!weights.IsValid(&w)) return fail(w);
  if (!(rotation_smoothing_deg > 0) || !std::isfinite(rotation_smoothing_deg))
    return fail("rotation_smoothing_deg must be > 0, got " +
                std::to_string(rotation_smoothing_deg));
  if (!(smooth_weight >= 0) || !std::isfinite(smooth_weight))
    return fail("smooth_weight must be finite and >= 0, got " + std::to_string(smooth_weight));
  if (max_iterations < 1)
    return fail("max_iterations must be >= 1, got " + std::to_string(max_iterations));
  if (!(function_tolerance >= 0) || !(parameter_tolerance >= 0) || !(gradient_tolerance >= 0))
    return fail("tolerances must be >= 0");
  if (!(target_cost >= 0)) return fail("target_cost must be >= 0");
  if (cold_seeds.empty() && random_starts < 1)
    return fail("a cold start needs at least one seed or random start");
  if (random_starts < 0) return fail("random_starts must be >= 0");
  if (!(reseed_cost >= 0)) return fail("reseed_cost must be >= 0");
  if (!collision.IsValid(&w)) return fail(w);
  if (!(collision_exclude_m >= 0) || !std::isfinite(collision_exclude_m))
    return fail("collision_exclude_m must be finite and >= 0");
  return true;
}

std::array<double, 4> limb_lengths(const RobotModel& model) {
  std::array<double, 4> l{1, 1, 1, 1};
  const auto& limbs = model.map().limbs;
  for (std::size_t k = 0; k < 4 && k < limbs.size(); ++k) l[k] = limbs[k].length;
  return l;
}

namespace detail {

// ---------------------------------------------------------------------------------------------
// The problem

namespace {
std::vector<int> joints_above(const RobotModel& m, int link) {
  std::vector<int> out;
  int j = m.links()[static_cast<std::size_t>(link)].parent_joint;
  while (j >= 0) {
    out.push_back(j);
    const int parent = m.joints()[static_cast<std::size_t>(j)].parent;
    j = m.links()[static_cast<std::size_t>(parent)].parent_joint;
  }
  return out;
}

int find_root(std::vector<int>& parent, int i) {
  while (parent[static_cast<std::size_t>(i)] != i) i = parent[static_cast<std::size_t>(i)];
  return i;
}
}  // namespace

IkProblem::IkProblem(const RobotModel& model, const IkOptions& options)
    : model_(model), options_(options) {
  std::string why;
  if (!options_.IsValid(&why)) throw Error("invalid IK options: " + why);
  const auto& limbs = model.map().limbs;
  if (limbs.size() != kNprLimbs || model.limb_links().size() != kNprLimbs)
    throw Error(model.source(),
                "the IK needs the 4 limbs of a limb specification, the joint map has " +
                    std::to_string(limbs.size()));
  weights_ = NprResidualWeights::from(options_.weights, options_.rotation_smoothing_deg);
  residual_weights_ = weights_;
  const std::vector<int> base_chain = joints_above(model, model.base_link());
  for (std::size_t k = 0; k < kNprLimbs; ++k) {
    LimbChain c;
    c.link = model.limb_links()[k];
    c.offset = limbs[k].offset;
    c.length = limbs[k].length;
    const std::vector<int> chain = joints_above(model, c.link);
    auto add = [&](int ji, double sign) {
      const Joint& j = model.joints()[static_cast<std::size_t>(ji)];
      if (!j.moves() || j.value_dof < 0 || j.scale == 0) return;
      c.joints.push_back({ji, j.value_dof, sign * j.scale, j.type == Joint::Type::kPrismatic});
    };
    for (int ji : chain)
      if (std::find(base_chain.begin(), base_chain.end(), ji) == base_chain.end()) add(ji, 1);
    for (int ji : base_chain)
      if (std::find(chain.begin(), chain.end(), ji) == chain.end()) add(ji, -1);
    chains_.push_back(std::move(c));
  }
  // Limbs that share a joint go into one group.
  std::vector<int> parent(kNprLimbs);
  std::iota(parent.begin(), parent.end(), 0);
  for (int a = 0; a < kNprLimbs; ++a) {
    for (int b = a + 1; b < kNprLimbs; ++b) {
      bool share = !options_.decouple;
      for (const auto& ja : chains_[static_cast<std::size_t>(a)].joints)
        for (const auto& jb : chains_[static_cast<std::size_t>(b)].joints)
          share = share || ja.dof == jb.dof;
      if (share) parent[static_cast<std::size_t>(find_root(parent, b))] = find_root(parent, a);
    }
  }
  smooth_rows_ = options_.smooth_weight > 0;
  smooth_sqrt_ = std::sqrt(options_.smooth_weight);
  const int dof = static_cast<int>(model.dof());
  for (int k = 0; k < kNprLimbs; ++k) {
    if (find_root(parent, k) != k) continue;
    IkGroup g;
    std::vector<bool> used(static_cast<std::size_t>(dof), false);
    for (int l = 0; l < kNprLimbs; ++l) {
      if (find_root(parent, l) != k) continue;
      g.limbs.push_back(l);
      for (const auto& cj : chains_[static_cast<std::size_t>(l)].joints)
        used[static_cast<std::size_t>(cj.dof)] = true;
    }
    for (int d = 0; d < dof; ++d)
      if (used[static_cast<std::size_t>(d)]) g.dofs.push_back(d);
    if (g.dofs.empty()) continue;  // a limb no joint moves: nothing to solve
    max_dofs_ = std::max(max_dofs_, static_cast<int>(g.dofs.size()));
    groups_.push_back(std::move(g));
  }
  // Solved in this order: groups with a leg first (the legs carry the robot; an arm avoids them,
  // not the other way round), then the others, each in limb order.
  std::stable_sort(groups_.begin(), groups_.end(), [](const IkGroup& a, const IkGroup& b) {
    auto has_leg = [](const IkGroup& x) {
      return std::any_of(x.limbs.begin(), x.limbs.end(), [](int l) { return l >= 2; });
    };
    return has_leg(a) && !has_leg(b);
  });
  for (const IkGroup& g : groups_) {
    std::vector<int> col(static_cast<std::size_t>(dof), -1);
    for (std::size_t c = 0; c < g.dofs.size(); ++c)
      col[static_cast<std::size_t>(g.dofs[c])] = static_cast<int>(c);
    col_of_dof_.push_back(std::move(col));
  }
  // Self-collision: each capsule pair belongs to the last group (in solving order) that moves
  // one of its capsules; pairs no group moves are constant and left out.
  if (options_.collision.weight > 0) {
    collision_ = std::make_unique<SelfCollision>(model, options_.collision_exclude_m);
    collision_sqrt_ = std::sqrt(options_.collision.weight);
    const auto& caps = collision_->capsules();
    auto moved_by = [&](int capsule, std::size_t g) {
      for (const auto& c : collision_->chain(caps[static_cast<std::size_t>(capsule)].link))
        if (col_of_dof_[g][static_cast<std::size_t>(c.dof)] >= 0) return true;
      return false;
    };
    const auto& cps = collision_->capsule_pairs();
    for (std::size_t i = 0; i < cps.size(); ++i) {
      int owner = -1;
      for (std::size_t g = 0; g < groups_.size(); ++g)
        if (moved_by(cps[i].a, g) || moved_by(cps[i].b, g)) owner = static_cast<int>(g);
      if (owner >= 0)
        groups_[static_cast<std::size_t>(owner)].collision_pairs.push_back(static_cast<int>(i));
    }
    for (std::size_t g = 0; g < groups_.size(); ++g)
      for (std::size_t c = 0; c < caps.size(); ++c)
        if (moved_by(static_cast<int>(c), g))
          groups_[g].moving_capsules.push_back(static_cast<int>(c));
    cap_a_.resize(caps.size());
    cap_b_.resize(caps.size());
    for (const Capsule& c : caps) bound_.push_back((c.b - c.a).norm() / 2 + c.radius);
  }
  for (IkGroup& g : groups_) {
    g.collision_row =
        6 * static_cast<int>(g.limbs.size()) + (smooth_rows_ ? static_cast<int>(g.dofs.size()) : 0);
    g.residuals = g.collision_row + static_cast<int>(g.collision_pairs.size());
    // The restricted kinematics covers the limbs and the links whose capsules the group moves.
    std::vector<int> links;
    for (int l : g.limbs) links.push_back(chains_[static_cast<std::size_t>(l)].link);
    for (int c : g.moving_capsules)
      links.push_back(collision_->capsules()[static_cast<std::size_t>(c)].link);
    group_chain_.push_back(chain_joints(model, links));
  }
  q_ = model.default_pose();
  model.clamp(q_.data());
  prev_ = Eigen::VectorXd::Zero(dof);
  forward_kinematics(model_, q_.data(), fk_);  // sizes the workspace once
}

void IkProblem::set_linear_rotation(bool linear) {
  residual_weights_ =
      NprResidualWeights::from(options_.weights, options_.rotation_smoothing_deg, linear);
}

void IkProblem::set_target(const double* spec) {
  prepared_group_ = -1;
  for (int k = 0; k < kNprLimbs; ++k) {
    const double* t = spec + 7 * k;
    double* o = target_ + 7 * k;
    for (int i = 0; i < 7; ++i)
      if (!std::isfinite(t[i])) throw Error("the target limb specification is not finite");
    const double n = std::sqrt(t[3] * t[3] + t[4] * t[4] + t[5] * t[5] + t[6] * t[6]);
    if (!(n > 1e-9)) throw Error("the target quaternion of limb " + std::to_string(k) + " is zero");
    for (int i = 0; i < 3; ++i) o[i] = t[i];
    for (int i = 3; i < 7; ++i) o[i] = t[i] / n;
  }
}

void IkProblem::set_previous(const double* q_prev) {
  has_prev_ = q_prev != nullptr && smooth_rows_;
  if (has_prev_)
    for (Eigen::Index i = 0; i < prev_.size(); ++i) prev_[i] = q_prev[i];
}

void IkProblem::set_group(int g, const double* x) {
  const auto& dofs = groups_[static_cast<std::size_t>(g)].dofs;
  for (std::size_t c = 0; c < dofs.size(); ++c) q_[dofs[c]] = x[c];
}

void IkProblem::get_group(int g, double* x) const {
  const auto& dofs = groups_[static_cast<std::size_t>(g)].dofs;
  for (std::size_t c = 0; c < dofs.size(); ++c) x[c] = q_[dofs[c]];
}

void IkProblem::limb_rows(int g, const double* pred, const NprResidualWeights& w, double* r) const {
  const auto& limbs = groups_[static_cast<std::size_t>(g)].limbs;
  for (std::size_t i = 0; i < limbs.size(); ++i) {
    const int k = limbs[i];
    npr_limb_residuals(k, pred + 7 * k, target_ + 7 * k, w, r + 6 * i);
  }
}

void IkProblem::smooth_residuals(int g, const double* x, double* r, double* J) const {
  if (!smooth_rows_) return;
  const auto& grp = groups_[static_cast<std::size_t>(g)];
  const std::size_t n = grp.dofs.size();
  for (std::size_t c = 0; c < n; ++c) {
    r[c] = has_prev_ ? smooth_sqrt_ * (x[c] - prev_[grp.dofs[c]]) : 0.0;
    if (J) {
      for (std::size_t cc = 0; cc < n; ++cc) J[c * n + cc] = 0;
      J[c * n + c] = has_prev_ ? smooth_sqrt_ : 0.0;
    }
  }
}

void IkProblem::begin_group(int g) {
  prepared_group_ = -1;
  prepare_collision(g);
}

void IkProblem::prepare_collision(int g) {
  if (!collision_ || prepared_group_ == g) return;
  // Every link's frame at q(); the capsules that g does not move stay where they are now.
  forward_kinematics(model_, q_.data(), fk_all_);
  const auto& caps = collision_->capsules();
  for (std::size_t c = 0; c < caps.size(); ++c) {
    const Frame<double>& X = fk_all_.X_RL[static_cast<std::size_t>(caps[c].link)];
    cap_a_[c] = X.R * caps[c].a + X.p;
    cap_b_[c] = X.R * caps[c].b + X.p;
  }
  fk_ = fk_all_;  // the restricted kinematics of g then updates its own chain only
  prepared_group_ = g;
}

void IkProblem::collision_terms(int g, double* cost, double* grad, double* r, double* J) {
  const IkGroup& grp = groups_[static_cast<std::size_t>(g)];
  if (!collision_ || grp.collision_pairs.empty()) return;
  const auto& caps = collision_->capsules();
  for (int c : grp.moving_capsules) {
    const Capsule& cap = caps[static_cast<std::size_t>(c)];
    const Frame<double>& X = fk_.X_RL[static_cast<std::size_t>(cap.link)];
    cap_a_[static_cast<std::size_t>(c)] = X.R * cap.a + X.p;
    cap_b_[static_cast<std::size_t>(c)] = X.R * cap.b + X.p;
  }
  const auto& col = col_of_dof_[static_cast<std::size_t>(g)];
  const std::size_t n = grp.dofs.size();
  const CollisionPenalty& pen = options_.collision;
  const auto& cps = collision_->capsule_pairs();
  Eigen::Vector3d pa, pb;
  for (std::size_t i = 0; i < grp.collision_pairs.size(); ++i) {
    const SelfCollision::CapsulePair& cp = cps[static_cast<std::size_t>(grp.collision_pairs[i])];
    const auto ia = static_cast<std::size_t>(cp.a), ib = static_cast<std::size_t>(cp.b);
    double* Jrow = J ? J + i * n : nullptr;
    if (Jrow) std::fill(Jrow, Jrow + n, 0.0);
    if (r) r[i] = 0;
    // Bounding spheres first: most pairs are far apart.
    const double reach = bound_[ia] + bound_[ib] + pen.margin_m;
    if ((cap_a_[ia] + cap_b_[ia] - cap_a_[ib] - cap_b_[ib]).squaredNorm() > 4 * reach * reach)
      continue;
    const double d = capsule_closest(cap_a_[ia], cap_b_[ia], caps[ia].radius, cap_a_[ib],
                                     cap_b_[ib], caps[ib].radius, pa, pb);
    if (!(d < pen.margin_m)) continue;
    double slope = 0;
    const double e = SelfCollision::pair_penalty(d, pen, &slope);
    if (cost) *cost += e;
    // Residual form: r = sqrt(penalty); dr/dd = slope / (2 r).
    const double ri = std::sqrt(e);
    if (r) r[i] = ri;
    if (!grad && !Jrow) continue;
    const Eigen::Vector3d diff = pa - pb;
    const double len = diff.norm();
    if (!(len > 1e-12)) continue;  // axes crossing: no direction to push along
    const Eigen::Vector3d nrm = diff / len;
    const double dr_dd = ri > 0 ? slope / (2 * ri) : -collision_sqrt_ / pen.margin_m;
    auto add = [&](int link, const Eigen::Vector3d& point, double sign) {
      for (const auto& c : collision_->chain(link)) {
        const int k = col[static_cast<std::size_t>(c.dof)];
        if (k < 0) continue;  // a joint of another group: fixed here
        const Joint& j = model_.joints()[static_cast<std::size_t>(c.joint)];
        const Frame<double>& C = fk_.X_RL[static_cast<std::size_t>(j.child)];
        const Eigen::Vector3d axis = C.R * j.axis;
        const double v =
            sign * c.coeff * (c.prismatic ? nrm.dot(axis) : nrm.dot(axis.cross(point - C.p)));
        if (grad) grad[k] += slope * v;
        if (Jrow) Jrow[k] += dr_dd * v;
      }
    };
    add(caps[ia].link, pa, 1);
    add(caps[ib].link, pb, -1);
  }
}

void IkProblem::collision_residuals(int g, const double* x, double* r, double* J) {
  const IkGroup& grp = groups_[static_cast<std::size_t>(g)];
  if (!collision_ || grp.collision_pairs.empty()) return;
  prepare_collision(g);
  set_group(g, x);
  forward_kinematics(model_, q_.data(), fk_, chain(g));
  collision_terms(g, nullptr, nullptr, r + grp.collision_row,
                  J ? J + static_cast<std::size_t>(grp.collision_row) * grp.dofs.size() : nullptr);
}

double IkProblem::min_distance(const double* q) {
  // Without the term (weight 0) the result is still measured, by a checker of the same capsules.
  if (!collision_ && !checker_)
    checker_ = std::make_unique<SelfCollision>(model_, options_.collision_exclude_m);
  forward_kinematics(model_, q, fk_all_);
  prepared_group_ = -1;
  return (collision_ ? collision_ : checker_)->min_distance(fk_all_);
}

double IkProblem::residuals(int g, const double* x, double* r) {
  ++evaluations;
  prepare_collision(g);
  set_group(g, x);
  forward_kinematics(model_, q_.data(), fk_, chain(g));
  robot_spec(model_, fk_, pred_);
  const auto& grp = groups_[static_cast<std::size_t>(g)];
  limb_rows(g, pred_, residual_weights_, r);
  smooth_residuals(g, x, r + 6 * grp.limbs.size(), nullptr);
  collision_terms(g, nullptr, nullptr, r + grp.collision_row, nullptr);
  double c = 0;
  for (int i = 0; i < grp.residuals; ++i) c += r[i] * r[i];
  return c;
}

double IkProblem::cost(int g, const double* x) {
  double r[6 * kNprLimbs];
  ++evaluations;
  prepare_collision(g);
  set_group(g, x);
  forward_kinematics(model_, q_.data(), fk_, chain(g));
  robot_spec(model_, fk_, pred_);
  const auto& grp = groups_[static_cast<std::size_t>(g)];
  limb_rows(g, pred_, weights_, r);
  double c = 0;
  for (std::size_t i = 0; i < 6 * grp.limbs.size(); ++i) c += r[i] * r[i];
  if (has_prev_) {
    for (std::size_t k = 0; k < grp.dofs.size(); ++k) {
      const double d = x[k] - prev_[grp.dofs[k]];
      c += options_.smooth_weight * d * d;
    }
  }
  collision_terms(g, &c, nullptr, nullptr, nullptr);
  return c;
}

namespace {

// Residuals of one limb and their derivatives: d r_pos / d p = a I (a = w.position[limb]), and
// d r_rot / d omega (3x3), omega the limb frame's angular velocity in the base frame.
void limb_derivatives(int limb, const double* pred7, const double* target7,
                      const NprResidualWeights& w, double* r6, Eigen::Matrix3d& dr_domega) {
  const double a = w.position[static_cast<std::size_t>(limb)];
  for (int i = 0; i < 3; ++i) r6[i] = a * (pred7[i] - target7[i]);
  const double tw = target7[3], tx = target7[4], ty = target7[5], tz = target7[6];
  const double pw = pred7[3], px = pred7[4], py = pred7[5], pz = pred7[6];
  double ew = tw * pw + tx * px + ty * py + tz * pz;
  Eigen::Vector3d v(pw * tx - tw * px - (ty * pz - tz * py),
                    pw * ty - tw * py - (tz * px - tx * pz),
                    pw * tz - tw * pz - (tx * py - ty * px));
  if (ew < 0) ew = -ew, v = -v;
  const double s2 = v.squaredNorm();
  const double n2 = s2 + ew * ew;  // 1 up to rounding
  double A, As;                    // atan2(s, w) / s and (w / n2 - A) / s^2
  if (s2 > 1e-16) {
    const double s = std::sqrt(s2);
    A = std::atan2(s, ew) / s;
  } else {
    A = (1 - s2 / (3 * ew * ew)) / ew;
  }
  if (s2 > 1e-8) {
    As = (ew / n2 - A) / s2;
  } else {
    const double w3 = ew * ew * ew;
    As = -2 / (3 * w3) + 4 * s2 / (5 * w3 * ew * ew);
  }
  const double K = w.x_per_rad;
  const double C = w.rotation[static_cast<std::size_t>(limb)];
  double G = 1, H = 0;  // the linear form: no pseudo-Huber inside the residual
  if (!w.linear) {
    const double x = K * std::sqrt(s2) * A;
    const double root = std::sqrt(1 + x * x);
    G = 1 / std::sqrt(root + 1);
    H = -0.5 * G * G * G / root;  // G'(x) / x
  }
  const double F = C * A * G;
  const double alpha = C * (G * As + A * A * H * K * K * ew / n2);
  const double beta = C * (-G / n2 - A * A * H * K * K * s2 / n2);
  r6[3] = F * v.x();
  r6[4] = F * v.y();
  r6[5] = F * v.z();
  // d r / d omega = -(F / 2)(w I + [v]x) + ((beta - alpha w) / 2) v v^T
  Eigen::Matrix3d vx;
  vx << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  dr_domega = -(F / 2) * (ew * Eigen::Matrix3d::Identity() + vx) +
              ((beta - alpha * ew) / 2) * (v * v.transpose());
}

}  // namespace

double IkProblem::residuals_jacobian(int g, const double* x, double* r, double* J) {
  ++evaluations;
  prepare_collision(g);
  set_group(g, x);
  forward_kinematics(model_, q_.data(), fk_, chain(g));
  robot_spec(model_, fk_, pred_);
  const auto& grp = groups_[static_cast<std::size_t>(g)];
  const auto& col = col_of_dof_[static_cast<std::size_t>(g)];
  const std::size_t n = grp.dofs.size();
  std::fill(J, J + static_cast<std::size_t>(grp.residuals) * n, 0.0);
  const Frame<double>& B = fk_.X_RL[static_cast<std::size_t>(model_.base_link())];
  const Eigen::Matrix3d Bt = B.R.transpose();
  for (std::size_t i = 0; i < grp.limbs.size(); ++i) {
    const int k = grp.limbs[i];
    const LimbChain& ch = chains_[static_cast<std::size_t>(k)];
    Eigen::Matrix3d M;
    limb_derivatives(k, pred_ + 7 * k, target_ + 7 * k, residual_weights_, r + 6 * i, M);
    const double a = residual_weights_.position[static_cast<std::size_t>(k)] / ch.length;
    const Frame<double>& L = fk_.X_RL[static_cast<std::size_t>(ch.link)];
    const Eigen::Vector3d p_end = L.p + L.R * ch.offset;
    double* Jl = J + 6 * i * n;
    for (const ChainJoint& cj : ch.joints) {
      const Joint& j = model_.joints()[static_cast<std::size_t>(cj.joint)];
      const Frame<double>& C = fk_.X_RL[static_cast<std::size_t>(j.child)];
      const Eigen::Vector3d axis = C.R * j.axis;
      Eigen::Vector3d dp, dw;
      if (cj.prismatic) {
        dp = Bt * axis;
        dw.setZero();
      } else {
        dp = Bt * axis.cross(p_end - C.p);
        dw = Bt * axis;
      }
      const std::size_t c = static_cast<std::size_t>(col[static_cast<std::size_t>(cj.dof)]);
      const Eigen::Vector3d jr = M * dw;
      for (int row = 0; row < 3; ++row) {
        Jl[static_cast<std::size_t>(row) * n + c] += cj.coeff * a * dp[row];
        Jl[static_cast<std::size_t>(row + 3) * n + c] += cj.coeff * jr[row];
      }
    }
  }
  smooth_residuals(g, x, r + 6 * grp.limbs.size(), J + 6 * grp.limbs.size() * n);
  collision_terms(g, nullptr, nullptr, r + grp.collision_row,
                  J + static_cast<std::size_t>(grp.collision_row) * n);
  double c = 0;
  for (int i = 0; i < grp.residuals; ++i) c += r[i] * r[i];
  return c;
}

double IkProblem::cost_gradient(int g, const double* x, double* grad) {
  ++evaluations;
  prepare_collision(g);
  set_group(g, x);
  forward_kinematics(model_, q_.data(), fk_, chain(g));
  robot_spec(model_, fk_, pred_);
  const auto& grp = groups_[static_cast<std::size_t>(g)];
  const auto& col = col_of_dof_[static_cast<std::size_t>(g)];
  const std::size_t n = grp.dofs.size();
  std::fill(grad, grad + n, 0.0);
  const Frame<double>& B = fk_.X_RL[static_cast<std::size_t>(model_.base_link())];
  double c = 0;
  for (const int k : grp.limbs) {
    const LimbChain& ch = chains_[static_cast<std::size_t>(k)];
    double r[6];
    Eigen::Matrix3d M;
    limb_derivatives(k, pred_ + 7 * k, target_ + 7 * k, weights_, r, M);
    for (double v : r) c += v * v;
    // grad_j = 2 coeff (U_p . (axis x (p_end - o)) + U_w . axis), U in the root frame.
    const double a = weights_.position[static_cast<std::size_t>(k)] / ch.length;
    const Eigen::Vector3d Up = B.R * (a * Eigen::Vector3d(r[0], r[1], r[2]));
    const Eigen::Vector3d Uw = B.R * (M.transpose() * Eigen::Vector3d(r[3], r[4], r[5]));
    const Frame<double>& L = fk_.X_RL[static_cast<std::size_t>(ch.link)];
    const Eigen::Vector3d p_end = L.p + L.R * ch.offset;
    for (const ChainJoint& cj : ch.joints) {
      const Joint& j = model_.joints()[static_cast<std::size_t>(cj.joint)];
      const Frame<double>& C = fk_.X_RL[static_cast<std::size_t>(j.child)];
      const Eigen::Vector3d axis = C.R * j.axis;
      const double d = cj.prismatic ? Up.dot(axis) : axis.dot((p_end - C.p).cross(Up) + Uw);
      grad[col[static_cast<std::size_t>(cj.dof)]] += 2 * cj.coeff * d;
    }
  }
  if (has_prev_) {
    for (std::size_t k = 0; k < n; ++k) {
      const double d = x[k] - prev_[grp.dofs[k]];
      c += options_.smooth_weight * d * d;
      grad[k] += 2 * options_.smooth_weight * d;
    }
  }
  collision_terms(g, &c, grad, nullptr, nullptr);
  return c;
}

}  // namespace detail

// ---------------------------------------------------------------------------------------------
// The solver

namespace {
constexpr double kTieTolerance = 1e-6;  // relative: starts whose costs differ less are tied

// splitmix64: reproducible on every platform.
struct SplitMix {
  std::uint64_t s;
  double uniform() {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return static_cast<double>(z >> 11) * 0x1.0p-53;
  }
};
}  // namespace

struct IkSolver::Impl {
  Impl(const RobotModel& m, const IkOptions& o) : model(m), opt(o), problem(m, o) {
    backend = o.method == IkMethod::kCeres ? detail::make_ceres_backend(problem)
                                           : detail::make_nlopt_backend(problem);
    const Eigen::Index n = static_cast<Eigen::Index>(m.dof());
    for (IkSeed s : o.cold_seeds) {
      Eigen::VectorXd q(n);
      switch (s) {
        case IkSeed::kDefaultPose:
          q = m.default_pose();
          break;
        case IkSeed::kZero:
          q.setZero();
          break;
        case IkSeed::kMidRange:
          q = (m.lower() + m.upper()) / 2;
          break;
      }
      m.clamp(q.data());
      seeds.push_back(q);
    }
    start = Eigen::VectorXd::Zero(n);
    x.resize(static_cast<std::size_t>(problem.max_group_dofs()));
    best.resize(x.size());
    lengths = limb_lengths(m);
    forward_kinematics(m, start.data(), fk);
  }

  const RobotModel& model;
  IkOptions opt;
  detail::IkProblem problem;
  std::unique_ptr<detail::IkBackend> backend;
  std::vector<Eigen::VectorXd> seeds;
  Eigen::VectorXd start;
  std::vector<double> x, best;
  std::array<double, 4> lengths{};
  FkData<double> fk;
};

IkSolver::IkSolver(const RobotModel& model, const IkOptions& options)
    : impl_(std::make_unique<Impl>(model, options)) {}
IkSolver::~IkSolver() = default;
IkSolver::IkSolver(IkSolver&&) noexcept = default;
IkSolver& IkSolver::operator=(IkSolver&&) noexcept = default;

const IkOptions& IkSolver::options() const {
  return impl_->opt;
}
const RobotModel& IkSolver::model() const {
  return impl_->model;
}

IkFrameSummary IkSolver::solve(const double* target, double* q, bool warm, const double* q_prev) {
  IkFrameSummary s;
  solve(target, q, warm, q_prev, s);
  return s;
}

void IkSolver::solve(const double* target, double* q, bool warm, const double* q_prev,
                     IkFrameSummary& s) {
  Impl& I = *impl_;
  const RobotModel& m = I.model;
  detail::IkProblem& P = I.problem;
  P.set_target(target);
  P.set_previous(q_prev);
  const Eigen::Index n = static_cast<Eigen::Index>(m.dof());
  Eigen::Map<Eigen::VectorXd> qv(q, n);
  if (warm) {
    m.clamp(q);
  } else {
    qv = I.seeds.empty() ? m.default_pose() : I.seeds.front();
    m.clamp(q);
  }
  P.q() = qv;
  s.converged = true;
  s.iterations = s.evaluations = s.starts = 0;
  s.warm_started = warm;
  s.initial_cost = s.cost = 0;
  s.message = "";
  double worst = -1;
  const int evals0 = P.evaluations;
  SplitMix rng{I.opt.random_seed};
  for (int g = 0; g < static_cast<int>(P.groups().size()); ++g) {
    const auto& dofs = P.groups()[static_cast<std::size_t>(g)].dofs;
    double best_cost = std::numeric_limits<double>::infinity();
    detail::GroupResult best_res;
    bool first = true, have = false;
    auto try_start = [&](const double* qs) {
      for (std::size_t c = 0; c < dofs.size(); ++c) {
        const Eigen::Index d = dofs[c];
        I.x[c] = std::min(std::max(qs[d], m.lower()[d]), m.upper()[d]);
      }
      if (first) {
        s.initial_cost += P.cost(g, I.x.data());
        first = false;
      }
      const detail::GroupResult r = I.backend->solve(g, I.x.data());
      ++s.starts;
      s.iterations += r.iterations;
      const double rc = std::isnan(r.cost) ? std::numeric_limits<double>::infinity() : r.cost;
      // A later start must be better by more than rounding: distinct minima of (nearly) equal
      // cost (mirror-image branches) are then chosen by start order, not by the last bits of the
      // target, so that a clip and the same clip turned or moved map alike.
      if (!have || rc < best_cost - kTieTolerance * (1 + std::abs(best_cost))) {
        have = true;
        best_cost = rc;
        best_res = r;
        std::copy(I.x.begin(), I.x.begin() + static_cast<long>(dofs.size()), I.best.begin());
      }
    };
    auto cold = [&]() {
      for (const Eigen::VectorXd& seed : I.seeds) {
        if (best_cost <= I.opt.target_cost) return;
        try_start(seed.data());
      }
      for (int k = 0; k < I.opt.random_starts && best_cost > I.opt.target_cost; ++k) {
        for (Eigen::Index d = 0; d < n; ++d)
          I.start[d] = m.lower()[d] + rng.uniform() * (m.upper()[d] - m.lower()[d]);
        try_start(I.start.data());
      }
    };
    if (warm) {
      try_start(q);
      if (best_cost > I.opt.reseed_cost) cold();
    } else {
      cold();
    }
    for (std::size_t c = 0; c < dofs.size(); ++c) q[dofs[c]] = I.best[c];
    P.set_group(g, I.best.data());
    s.cost += best_cost;
    s.converged = s.converged && best_res.converged;
    if (best_cost > worst) {
      worst = best_cost;
      s.message = best_res.message;
    }
  }
  m.clamp(q);
  s.evaluations = P.evaluations - evals0;
  double pred[28];
  robot_spec(m, q, I.fk, pred);
  s.npr = npr_report(pred, P.target(), I.lengths);
  s.min_distance = P.min_distance(q);
}

void IkSolver::solve_clip(const double* targets, std::size_t frames, double* q_out,
                          IkClipSummary& summary) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::size_t n = impl_->model.dof();
  summary.frames.resize(frames);
  summary.guarded_frames = 0;
  const bool smooth = impl_->opt.smooth_weight > 0;
  for (std::size_t t = 0; t < frames; ++t) {
    double* q = q_out + t * n;
    const bool warm = impl_->opt.warm_start && t > 0;
    if (warm) std::copy(q - n, q, q);
    try {
      solve(targets + 28 * t, q, warm, smooth && t > 0 ? q - n : nullptr, summary.frames[t]);
    } catch (const Error& e) {
      throw Error("frame " + std::to_string(t) + ": " + e.what());
    }
  }
  summary.finish();
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void IkClipSummary::finish() {
  NprMean m;
  converged = 0;
  iterations = 0;
  contact_frames = 0;
  min_distance = std::numeric_limits<double>::infinity();
  for (const IkFrameSummary& f : frames) {
    converged += f.converged ? 1 : 0;
    iterations += f.iterations;
    m.add(f.npr);
    contact_frames += f.min_distance < 0 ? 1 : 0;
    min_distance = std::min(min_distance, f.min_distance);
  }
  mean = m.mean();
}

// ---------------------------------------------------------------------------------------------
// JSON

namespace {
void num(std::string& o, double v) {
  char b[32];
  if (!std::isfinite(v)) {
    o += "null";
    return;
  }
  std::snprintf(b, sizeof b, "%.6g", v);
  o += b;
}
void str(std::string& o, const std::string& s) {
  o += '"';
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    o += c;
  }
  o += '"';
}
const char* const kLimbNames[] = {"left_arm", "right_arm", "left_leg", "right_leg"};

void report(std::string& o, const NprReport& r) {
  o += "{\"npr\": ";
  num(o, r.total);
  o += ", \"npr_trans\": ";
  num(o, r.trans);
  o += ", \"npr_quat_deg\": ";
  num(o, r.quat);
  o += ", \"limbs\": {";
  for (std::size_t k = 0; k < 4; ++k) {
    if (k) o += ", ";
    str(o, kLimbNames[k]);
    o += ": {\"position\": ";
    num(o, r.limbs[k].position);
    o += ", \"position_m\": ";
    num(o, r.limbs[k].position_m);
    o += ", \"rotation_deg\": ";
    num(o, r.limbs[k].rotation_deg);
    o += "}";
  }
  o += "}}";
}
}  // namespace

std::string IkClipSummary::to_json(const IkOptions& opt, const JsonOptions& jo) const {
  const bool per_frame = jo.per_frame;
  const std::string& method_members = jo.method_members;
  std::string o;
  o.reserve(512 + (per_frame ? frames.size() * 200 : 0));
  if (method_members.empty()) {
    o += "{\n  \"method\": ";
    str(o, ik_method_name(opt.method));
    o += ",\n  \"algorithm\": ";
    str(o, opt.algorithm.empty()
               ? (opt.method == IkMethod::kCeres ? "LEVENBERG_MARQUARDT" : "LD_LBFGS")
               : opt.algorithm);
    o += ",\n  \"derivatives\": ";
    str(o, opt.derivatives == IkDerivatives::kAutoDiff ? "autodiff" : "analytic");
  } else {
    o += "{\n  " + method_members;
  }
  if (!jo.spec_mode.empty()) {
    o += ",\n  \"spec_mode\": ";
    str(o, jo.spec_mode);
  }
  o += ",\n  \"weights\": {\"trans\": ";
  num(o, opt.weights.trans);
  o += ", \"quat\": ";
  num(o, opt.weights.quat);
  o += ", \"rotation_smoothing_deg\": ";
  num(o, opt.rotation_smoothing_deg);
  o += ", \"smooth\": ";
  num(o, opt.smooth_weight);
  o += "},\n  \"frames\": ";
  o += std::to_string(frames.size());
  o += ",\n  \"converged\": ";
  o += std::to_string(converged);
  if (jo.iterations) {
    o += ",\n  \"iterations\": ";
    o += std::to_string(iterations);
  }
  o += ",\n  \"mean\": ";
  report(o, mean);
  o += ",\n  \"not_converged\": [";
  bool first = true;
  for (std::size_t t = 0; t < frames.size(); ++t) {
    if (frames[t].converged) continue;
    o += first ? "" : ", ";
    o += std::to_string(t);
    first = false;
  }
  o += "],\n  \"self_collision\": {\"weight\": ";
  num(o, opt.collision.weight);
  o += ", \"margin_m\": ";
  num(o, opt.collision.margin_m);
  o += ", \"frames_in_contact\": " + std::to_string(contact_frames);
  o += ", \"min_distance_m\": ";
  num(o, min_distance);
  o += ", \"guarded_frames\": " + std::to_string(guarded_frames) + "}";
  o += ",\n  \"limbs\": [\"left_arm\", \"right_arm\", \"left_leg\", \"right_leg\"]";
  if (!per_frame) {
    o += "\n}\n";
    return o;
  }
  o += ",\n  \"per_frame\": [";
  for (std::size_t t = 0; t < frames.size(); ++t) {
    const IkFrameSummary& f = frames[t];
    o += t ? ",\n    " : "\n    ";
    o += "{\"converged\": ";
    o += f.converged ? "true" : "false";
    o += ", \"iterations\": " + std::to_string(f.iterations);
    o += ", \"starts\": " + std::to_string(f.starts);
    o += ", \"cost\": ";
    num(o, f.cost);
    o += ", \"npr\": ";
    num(o, f.npr.total);
    o += ", \"position\": [";
    for (std::size_t k = 0; k < 4; ++k) {
      if (k) o += ", ";
      num(o, f.npr.limbs[k].position);
    }
    o += "], \"rotation_deg\": [";
    for (std::size_t k = 0; k < 4; ++k) {
      if (k) o += ", ";
      num(o, f.npr.limbs[k].rotation_deg);
    }
    o += "], \"min_distance_m\": ";
    num(o, f.min_distance);
    o += ", \"message\": ";
    str(o, f.message);
    o += "}";
  }
  o += "\n  ]\n}\n";
  return o;
}

}  // namespace h3d::mapper
