// Derivatives of the IK objective: the analytic Jacobians (geometric Jacobians of the forward
// kinematics chained through the NPR residuals) and the Jet ones (ceres::Jet through the templated
// kinematics) against central finite differences, for reachable, unreachable and exactly matched
// targets, with the smoothness term, on both of h3dkit's hand offsets.

#include <cmath>
#include <ostream>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"
#include "mapper/src/ik_problem.hpp"

using namespace h3d::mapper;
using h3d::mapper::detail::AutoDiffJacobian;
using h3d::mapper::detail::IkProblem;

namespace {

Eigen::VectorXd random_q(const RobotModel& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  Eigen::VectorXd q(static_cast<Eigen::Index>(m.dof()));
  for (Eigen::Index i = 0; i < q.size(); ++i)
    q[i] = m.lower()[i] + u(rng) * (m.upper()[i] - m.lower()[i]);
  return q;
}

std::vector<double> spec_of(const RobotModel& m, const Eigen::VectorXd& q) {
  FkData<double> fk;
  std::vector<double> s(28);
  robot_spec(m, q.data(), fk, s.data());
  return s;
}

// Kinds of targets: another configuration's spec (reachable), a perturbed one (unreachable:
// positions moved, quaternions turned), and the configuration's own spec (zero rotation error: the
// series branch of the residual).
std::vector<double> make_target(const RobotModel& m, const Eigen::VectorXd& q, int kind,
                                std::mt19937& rng) {
  if (kind == 2) return spec_of(m, q);
  std::vector<double> s = spec_of(m, random_q(m, rng));
  if (kind == 1) {
    std::normal_distribution<double> n(0, 0.2);
    for (int k = 0; k < 4; ++k) {
      for (int i = 0; i < 7; ++i) s[static_cast<std::size_t>(7 * k + i)] += n(rng);
    }
  }
  return s;
}

struct Case {
  const char* name;
  double smooth;
  bool decouple;
  bool urdf_hands;
  bool linear = false;  // the rotation residual form Ceres uses (linear in the angle)
};

void PrintTo(const Case& c, std::ostream* os) {
  *os << c.name;
}

class JacobianTest : public ::testing::TestWithParam<Case> {};

TEST_P(JacobianTest, AnalyticAndJetMatchFiniteDifferences) {
  const Case c = GetParam();
  static const RobotModel urdf_model =
      RobotModel::from_urdf_file(RobotModel::nao().source(), JointMap::nao().with_urdf_hands());
  const RobotModel& m = c.urdf_hands ? urdf_model : RobotModel::nao();
  IkOptions o;
  o.smooth_weight = c.smooth;
  o.decouple = c.decouple;
  o.rotation_smoothing_deg = 0.7;
  o.weights.limb_rotation = {1, 2, 0.5, 1.5};
  o.weights.limb_position = {1, 0.5, 2, 1};
  IkProblem p(m, o);
  p.set_linear_rotation(c.linear);
  AutoDiffJacobian ad(p);
  std::mt19937 rng(7);
  const double h = 1e-6;
  double worst_fd = 0, worst_jet = 0, worst_grad = 0;
  for (int trial = 0; trial < 30; ++trial) {
    const Eigen::VectorXd q = random_q(m, rng);
    const std::vector<double> target = make_target(m, q, trial % 3, rng);
    const Eigen::VectorXd prev = random_q(m, rng);
    p.set_target(target.data());
    p.set_previous(prev.data());
    p.q() = random_q(m, rng);  // joints outside the group: arbitrary
    for (int g = 0; g < static_cast<int>(p.groups().size()); ++g) {
      const auto& grp = p.groups()[static_cast<std::size_t>(g)];
      const std::size_t n = grp.dofs.size(), R = static_cast<std::size_t>(grp.residuals);
      std::vector<double> x(n), r(R), J(R * n), rj(R), Jj(R * n), rp(R), rm(R), grad(n), gj(n);
      for (std::size_t i = 0; i < n; ++i) x[i] = q[grp.dofs[i]];
      const double c0 = p.residuals_jacobian(g, x.data(), r.data(), J.data());
      const double cj = ad.residuals_jacobian(g, x.data(), rj.data(), Jj.data());
      EXPECT_NEAR(c0, cj, 1e-12 * (1 + c0));
      const double cg = p.cost_gradient(g, x.data(), grad.data());
      if (!c.linear) {  // the smooth form's sum of squares is the objective itself
        EXPECT_NEAR(p.cost(g, x.data()), c0, 1e-12 * (1 + c0));
        EXPECT_NEAR(cg, c0, 1e-12 * (1 + c0));
        ad.cost_gradient(g, x.data(), gj.data());
      }
      double scale = 1;
      for (double v : J) scale = std::max(scale, std::abs(v));
      for (std::size_t i = 0; i < n; ++i) {
        std::vector<double> xp = x, xm = x;
        xp[i] += h;
        xm[i] -= h;
        p.residuals(g, xp.data(), rp.data());
        p.residuals(g, xm.data(), rm.data());
        const double fd_cost = (p.cost(g, xp.data()) - p.cost(g, xm.data())) / (2 * h);
        for (std::size_t k = 0; k < R; ++k) {
          const double fd = (rp[k] - rm[k]) / (2 * h);
          worst_fd = std::max(worst_fd, std::abs(fd - J[k * n + i]) / scale);
          worst_jet = std::max(worst_jet, std::abs(Jj[k * n + i] - J[k * n + i]) / scale);
        }
        if (!c.linear) {
          double expect = 0;
          for (std::size_t k = 0; k < R; ++k) expect += 2 * r[k] * J[k * n + i];
          EXPECT_NEAR(grad[i], expect, 1e-9 * scale * (1 + std::sqrt(c0)));
          EXPECT_NEAR(gj[i], grad[i], 1e-9 * scale * (1 + std::sqrt(c0)));
        }
        worst_grad = std::max(worst_grad, std::abs(fd_cost - grad[i]) / (scale * (1 + c0)));
      }
    }
  }
  // Central differences with h = 1e-6: truncation ~h^2 * third derivative, rounding ~1e-16 / h.
  EXPECT_LT(worst_fd, 1e-6) << c.name;
  EXPECT_LT(worst_jet, 1e-10) << c.name;
  EXPECT_LT(worst_grad, 1e-6) << c.name;
  std::printf("[%s] max |J - FD| / max|J| = %.2e, |J - Jet| = %.2e, gradient vs FD = %.2e\n",
              c.name, worst_fd, worst_jet, worst_grad);
}

INSTANTIATE_TEST_SUITE_P(Cases, JacobianTest,
                         ::testing::Values(Case{"seed_hands", 0, true, false},
                                           Case{"smooth", 0.3, true, false},
                                           Case{"one_group", 0.3, false, false},
                                           Case{"urdf_hands", 0, true, true},
                                           Case{"linear_form", 0.3, true, false, true}),
                         [](const auto& param_info) { return std::string(param_info.param.name); });

// The groups of the NAO, in solving order: both legs together (HipYawPitch is shared through the
// mimic joint), then the left and the right arm, 11 + 5 + 5 joints covering all 21 once. The
// self-collision pairs of an arm with a leg belong to the arm, those of the two arms to the right
// arm (solved last).
TEST(IkProblem, GroupsFollowSharedJoints) {
  IkProblem p(RobotModel::nao(), IkOptions{});
  ASSERT_EQ(p.groups().size(), 3u);
  EXPECT_EQ(p.groups()[0].limbs, (std::vector<int>{2, 3}));
  EXPECT_EQ(p.groups()[1].limbs, (std::vector<int>{0}));
  EXPECT_EQ(p.groups()[2].limbs, (std::vector<int>{1}));
  EXPECT_EQ(p.groups()[0].dofs.size() + p.groups()[1].dofs.size() + p.groups()[2].dofs.size(), 21u);
  EXPECT_EQ(p.groups()[0].dofs.size(), 11u);
  ASSERT_NE(p.collision(), nullptr);
  const auto& caps = p.collision()->capsules();
  const auto& links = p.model().links();
  auto owner_of = [&](const std::string& a, const std::string& b) {
    for (std::size_t g = 0; g < 3; ++g)
      for (int i : p.groups()[g].collision_pairs) {
        const auto& cp = p.collision()->capsule_pairs()[static_cast<std::size_t>(i)];
        const std::string la =
            links[static_cast<std::size_t>(caps[static_cast<std::size_t>(cp.a)].link)].name;
        const std::string lb =
            links[static_cast<std::size_t>(caps[static_cast<std::size_t>(cp.b)].link)].name;
        if ((la == a && lb == b) || (la == b && lb == a)) return static_cast<int>(g);
      }
    return -1;
  };
  EXPECT_EQ(owner_of("LTibia", "RTibia"), 0);
  EXPECT_EQ(owner_of("LForeArm", "LThigh"), 1);
  EXPECT_EQ(owner_of("LForeArm", "torso"), 1);
  EXPECT_EQ(owner_of("LForeArm", "RForeArm"), 2);
  EXPECT_EQ(owner_of("RForeArm", "LThigh"), 2);
  EXPECT_EQ(IkProblem(RobotModel::nao(),
                      [] {
                        IkOptions o;
                        o.collision.weight = 0;
                        return o;
                      }())
                .collision(),
            nullptr);
  // The right leg's chain reaches LHipYawPitch (dof 10) through RHipYawPitch's mimic.
  bool right_leg_has_hip_yaw = false;
  for (const auto& cj : p.chains()[3].joints)
    right_leg_has_hip_yaw = right_leg_has_hip_yaw || cj.dof == 10;
  EXPECT_TRUE(right_leg_has_hip_yaw);
  IkOptions one;
  one.decouple = false;
  EXPECT_EQ(IkProblem(RobotModel::nao(), one).groups().size(), 1u);
}

// The geometric Jacobian of FK positions alone, through the public kinematics: d(end point) / dq by
// finite differences equals axis x (p - o) summed over the chain.
TEST(Kinematics, PositionJacobianMatchesFiniteDifferences) {
  const RobotModel& m = RobotModel::nao();
  IkProblem p(m, IkOptions{});
  std::mt19937 rng(3);
  FkData<double> fk, fkp, fkm;
  double worst = 0;
  for (int trial = 0; trial < 50; ++trial) {
    Eigen::VectorXd q = random_q(m, rng);
    forward_kinematics(m, q.data(), fk);
    for (int k = 0; k < 4; ++k) {
      const auto& ch = p.chains()[static_cast<std::size_t>(k)];
      Eigen::MatrixXd J = Eigen::MatrixXd::Zero(3, static_cast<Eigen::Index>(m.dof()));
      const auto& L = fk.X_BL[static_cast<std::size_t>(ch.link)];
      const Eigen::Vector3d pe = L.p + L.R * ch.offset;
      for (const auto& cj : ch.joints) {
        const Joint& j = m.joints()[static_cast<std::size_t>(cj.joint)];
        const auto& C = fk.X_BL[static_cast<std::size_t>(j.child)];
        J.col(cj.dof) += cj.coeff * (C.R * j.axis).cross(pe - C.p);
      }
      for (Eigen::Index d = 0; d < q.size(); ++d) {
        Eigen::VectorXd qp = q, qm = q;
        qp[d] += 1e-6;
        qm[d] -= 1e-6;
        forward_kinematics(m, qp.data(), fkp);
        forward_kinematics(m, qm.data(), fkm);
        const auto& Lp = fkp.X_BL[static_cast<std::size_t>(ch.link)];
        const auto& Lm = fkm.X_BL[static_cast<std::size_t>(ch.link)];
        const Eigen::Vector3d fd = ((Lp.p + Lp.R * ch.offset) - (Lm.p + Lm.R * ch.offset)) / 2e-6;
        worst = std::max(worst, (fd - J.col(d)).cwiseAbs().maxCoeff());
      }
    }
  }
  EXPECT_LT(worst, 1e-9);  // m per rad; the end points move up to ~0.25 m per rad
}

// The restricted forward kinematics (the IK's per-group chains) gives the full pass's frames for
// the links it covers.
TEST(IkKinematics, RestrictedChainMatchesFullForwardKinematics) {
  const RobotModel& m = RobotModel::nao();
  std::mt19937 rng(17);
  FkData<double> full, part;
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::VectorXd q = random_q(m, rng);
    forward_kinematics(m, q.data(), full);
    for (const std::vector<int>& limbs :
         {std::vector<int>{0}, std::vector<int>{2, 3}, std::vector<int>{0, 1, 2, 3}}) {
      std::vector<int> links;
      for (int k : limbs) links.push_back(m.limb_links()[static_cast<std::size_t>(k)]);
      const std::vector<int> chain = chain_joints(m, links);
      part = FkData<double>{};
      forward_kinematics(m, q.data(), part, chain);
      for (int l : links) {
        const auto& a = full.X_BL[static_cast<std::size_t>(l)];
        const auto& b = part.X_BL[static_cast<std::size_t>(l)];
        EXPECT_LT((a.R - b.R).cwiseAbs().maxCoeff(), 1e-15);
        EXPECT_LT((a.p - b.p).cwiseAbs().maxCoeff(), 1e-15);
      }
      double sf[28], sp[28];
      robot_spec(m, full, sf);
      robot_spec(m, part, sp);
      for (int k : limbs)
        for (int i = 0; i < 7; ++i) EXPECT_NEAR(sf[7 * k + i], sp[7 * k + i], 1e-15);
    }
  }
  // the arm's chain is the arm's 5 joints and its fixed hand frame, nothing of the legs
  const std::vector<int> arm = chain_joints(m, {m.limb_links()[0]});
  EXPECT_LE(arm.size(), 7u);
  for (int j : arm)
    EXPECT_EQ(m.joints()[static_cast<std::size_t>(j)].name.find("Hip"), std::string::npos);
}

}  // namespace
