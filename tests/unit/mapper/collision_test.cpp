// The self-collision model and its penalty (mapper/collision.hpp): closest points, the penalty's
// shape, its analytic gradient against central finite differences (whole body, and per IK group
// through IkProblem in both residual forms), and the IK's avoidance of contact.

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "mapper/collision.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"
#include "mapper/src/ik_problem.hpp"

using namespace h3d::mapper;
using Eigen::Vector3d;

namespace {

Eigen::VectorXd random_q(const RobotModel& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  Eigen::VectorXd q(static_cast<Eigen::Index>(m.dof()));
  for (Eigen::Index i = 0; i < q.size(); ++i)
    q[i] = m.lower()[i] + u(rng) * (m.upper()[i] - m.lower()[i]);
  return q;
}

// Random configurations with at least one capsule pair within the margin and one in contact,
// inside the limits by a step of the finite differences.
std::vector<Eigen::VectorXd> colliding_poses(const RobotModel& m, const SelfCollision& sc,
                                             std::size_t want, std::mt19937& rng) {
  std::vector<Eigen::VectorXd> out;
  FkData<double> fk;
  std::vector<double> d(sc.pairs().size());
  for (int tries = 0; tries < 200000 && out.size() < want; ++tries) {
    Eigen::VectorXd q = random_q(m, rng);
    for (Eigen::Index i = 0; i < q.size(); ++i)
      q[i] = std::clamp(q[i], m.lower()[i] + 1e-4, m.upper()[i] - 1e-4);
    forward_kinematics(m, q.data(), fk);
    sc.distances(fk, d.data());
    if (*std::min_element(d.begin(), d.end()) < -0.005) out.push_back(q);
  }
  return out;
}

}  // namespace

TEST(Collision, ClosestPointsGiveTheDistance) {
  Vector3d pa, pb;
  // Crossing segments 0.1 apart in z: closest points at the crossing.
  const double d = capsule_closest(Vector3d(-1, 0, 0), Vector3d(1, 0, 0), 0.02,
                                   Vector3d(0.3, -1, 0.1), Vector3d(0.3, 1, 0.1), 0.03, pa, pb);
  EXPECT_NEAR(d, 0.05, 1e-12);
  EXPECT_LT((pa - Vector3d(0.3, 0, 0)).norm(), 1e-12);
  EXPECT_LT((pb - Vector3d(0.3, 0, 0.1)).norm(), 1e-12);
  // Random segments: the closest points lie on them and no other pair of points is closer.
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> u(0, 1);
  for (int k = 0; k < 200; ++k) {
    const Vector3d a0(n(rng), n(rng), n(rng)), a1(n(rng), n(rng), n(rng));
    const Vector3d b0(n(rng), n(rng), n(rng)),
        b1 = k % 10 == 0 ? b0 : Vector3d(n(rng), n(rng), n(rng));
    const double dd = capsule_closest(a0, a1, 0.1, b0, b1, 0.2, pa, pb);
    EXPECT_NEAR(dd, capsule_distance(a0, a1, 0.1, b0, b1, 0.2), 1e-15);
    EXPECT_NEAR((pa - pb).norm() - 0.3, dd, 1e-12);
    for (int s = 0; s < 50; ++s) {
      const Vector3d x = a0 + u(rng) * (a1 - a0), y = b0 + u(rng) * (b1 - b0);
      EXPECT_GE((x - y).norm() - 0.3, dd - 1e-12);
    }
  }
}

TEST(Collision, PenaltyIsZeroBeyondTheMarginAndSmoothAtIt) {
  CollisionPenalty p;
  p.weight = 10;
  p.margin_m = 0.005;
  double slope = 1;
  EXPECT_EQ(SelfCollision::pair_penalty(0.006, p, &slope), 0);
  EXPECT_EQ(slope, 0);
  EXPECT_NEAR(SelfCollision::pair_penalty(0.0, p, &slope), 10, 1e-12);  // the weight at contact
  EXPECT_NEAR(slope, -3 * 10 / 0.005, 1e-9);
  // C1 at the margin: value and slope go to 0.
  EXPECT_LT(SelfCollision::pair_penalty(0.005 - 1e-9, p, &slope), 1e-9);
  EXPECT_LT(std::abs(slope), 1e-3);
  // Slope against a central difference, within the margin and in contact, and C1 at contact.
  const double h = 1e-8;
  for (const double d : {0.003, -0.003, -0.05}) {
    SelfCollision::pair_penalty(d, p, &slope);
    const double fd = (SelfCollision::pair_penalty(d + h, p, nullptr) -
                       SelfCollision::pair_penalty(d - h, p, nullptr)) /
                      (2 * h);
    EXPECT_NEAR(slope, fd, 1e-5 * std::abs(fd)) << d;
  }
  double s_in = 0, s_out = 0;
  SelfCollision::pair_penalty(-1e-9, p, &s_in);
  SelfCollision::pair_penalty(1e-9, p, &s_out);
  EXPECT_NEAR(s_in, s_out, 1e-6 * std::abs(s_in));
  // Linear in contact: the same push 5 cm deep as at 1 cm.
  double s_deep = 0;
  SelfCollision::pair_penalty(-0.05, p, &s_deep);
  SelfCollision::pair_penalty(-0.01, p, &slope);
  EXPECT_EQ(s_deep, slope);
  std::string why;
  EXPECT_TRUE(p.IsValid(&why));
  p.margin_m = 0;
  EXPECT_FALSE(p.IsValid(&why));
  p.margin_m = 0.005;
  p.weight = -1;
  EXPECT_FALSE(p.IsValid(&why));
}

TEST(Collision, NaoPairsAreTheReportsAndTheDefaultPoseIsFree) {
  const RobotModel& m = RobotModel::nao();
  const SelfCollision sc(m);
  auto checked = [&](const std::string& name) {
    for (const auto& p : sc.pairs())
      if (p.name == name) return true;
    return false;
  };
  // The contacts a controller must avoid: forearm into thigh or torso, forearms crossing, shins.
  for (const char* name : {"LForeArm-LThigh", "RForeArm-RThigh", "LForeArm-torso",
                           "LForeArm-RForeArm", "LTibia-RTibia", "LForeArm-LTibia"})
    EXPECT_TRUE(checked(name)) << name;
  // Touching by design (adjacent or in contact at the default pose): not checked.
  for (const char* name : {"LThigh-torso", "LThigh-RThigh", "LPelvis-torso"})
    EXPECT_FALSE(checked(name)) << name;
  // The default pose is outside the penalty's margin.
  FkData<double> fk;
  forward_kinematics(m, m.default_pose().data(), fk);
  std::vector<double> g(m.dof());
  EXPECT_EQ(sc.penalty(fk, CollisionPenalty{}, g.data()), 0);
}

TEST(Collision, GradientMatchesFiniteDifferences) {
  const RobotModel& m = RobotModel::nao();
  const SelfCollision sc(m);
  std::mt19937 rng(7);
  const auto poses = colliding_poses(m, sc, 60, rng);
  ASSERT_GE(poses.size(), 40u);
  CollisionPenalty p;
  FkData<double> fk;
  std::vector<double> g(m.dof());
  double worst = 0;
  for (const Eigen::VectorXd& q0 : poses) {
    forward_kinematics(m, q0.data(), fk);
    const double e = sc.penalty(fk, p, g.data());
    ASSERT_GT(e, 0);
    double scale = 0;
    for (double v : g) scale = std::max(scale, std::abs(v));
    for (std::size_t i = 0; i < m.dof(); ++i) {
      const double h = 1e-7;
      Eigen::VectorXd q = q0;
      q[static_cast<Eigen::Index>(i)] += h;
      forward_kinematics(m, q.data(), fk);
      const double ep = sc.penalty(fk, p, nullptr);
      q[static_cast<Eigen::Index>(i)] -= 2 * h;
      forward_kinematics(m, q.data(), fk);
      const double em = sc.penalty(fk, p, nullptr);
      const double fd = (ep - em) / (2 * h);
      worst = std::max(worst, std::abs(fd - g[i]) / std::max(1.0, scale));
    }
  }
  std::cout << "collision gradient vs central differences, " << poses.size()
            << " colliding poses: worst relative error " << worst << "\n";
  EXPECT_LT(worst, 1e-5);
}

TEST(Collision, IkGroupTermsMatchFiniteDifferences) {
  // Through IkProblem, both residual forms: cost_gradient (NLopt) and residuals_jacobian (Ceres),
  // per group with the other groups' joints fixed.
  const RobotModel& m = RobotModel::nao();
  IkOptions o;
  detail::IkProblem P(m, o);
  ASSERT_NE(P.collision(), nullptr);
  std::mt19937 rng(11);
  const auto poses = colliding_poses(m, *P.collision(), 30, rng);
  FkData<double> fk;
  std::vector<double> target(28);
  int checked_rows = 0;
  for (const Eigen::VectorXd& q0 : poses) {
    robot_spec(m, random_q(m, rng).data(), fk, target.data());
    P.set_target(target.data());
    for (int g = 0; g < static_cast<int>(P.groups().size()); ++g) {
      const auto& grp = P.groups()[static_cast<std::size_t>(g)];
      const std::size_t n = grp.dofs.size(), rows = static_cast<std::size_t>(grp.residuals);
      P.q() = q0;
      P.begin_group(g);
      std::vector<double> x(n), grad(n), r(rows), J(rows * n), rp(rows), rm(rows);
      for (std::size_t k = 0; k < n; ++k) x[k] = q0[grp.dofs[k]];
      const double c = P.cost_gradient(g, x.data(), grad.data());
      EXPECT_NEAR(P.cost(g, x.data()), c, 1e-12 * std::max(1.0, c));
      P.residuals_jacobian(g, x.data(), r.data(), J.data());
      for (std::size_t k = 0; k < n; ++k) {
        const double h = 1e-7;
        std::vector<double> xp = x, xm = x;
        xp[k] += h;
        xm[k] -= h;
        const double fd = (P.cost(g, xp.data()) - P.cost(g, xm.data())) / (2 * h);
        EXPECT_NEAR(grad[k], fd, 1e-5 * std::max(1.0, std::abs(fd)))
            << "group " << g << " dof " << k;
        P.residuals(g, xp.data(), rp.data());
        P.residuals(g, xm.data(), rm.data());
        for (std::size_t i = static_cast<std::size_t>(grp.collision_row); i < rows; ++i) {
          const double fdr = (rp[i] - rm[i]) / (2 * h);
          EXPECT_NEAR(J[i * n + k], fdr, 1e-5 * std::max(1.0, std::abs(fdr))) << "row " << i;
          if (r[i] != 0) ++checked_rows;
        }
      }
    }
  }
  EXPECT_GT(checked_rows, 50);
}

TEST(Collision, IkAvoidsContactTheTargetAsksFor) {
  // Targets that put a forearm into a thigh (the arms hanging close to the body, as people stand):
  // the robot spec of colliding configurations. Without the term the IK reproduces the contact;
  // with it (the default) the result is free of contact, for NLopt and Ceres; both report the
  // closest distance of their result.
  const RobotModel& m = RobotModel::nao();
  std::mt19937 rng(5);
  const SelfCollision sc(m);
  const auto poses = colliding_poses(m, sc, 25, rng);
  ASSERT_GE(poses.size(), 20u);
  FkData<double> fk;
  for (IkMethod method : {IkMethod::kNlopt, IkMethod::kCeres}) {
    IkOptions on, off;
    on.method = off.method = method;
    off.collision.weight = 0;
    IkSolver with(m, on), without(m, off);
    int contacts_without = 0, contacts_with = 0;
    std::vector<double> d(sc.pairs().size());
    for (const Eigen::VectorXd& q0 : poses) {
      std::vector<double> target(28);
      robot_spec(m, q0.data(), fk, target.data());
      std::vector<double> qa(m.dof()), qb(m.dof());
      const IkFrameSummary sa = with.solve(target.data(), qa.data());
      const IkFrameSummary sb = without.solve(target.data(), qb.data());
      forward_kinematics(m, qa.data(), fk);
      sc.distances(fk, d.data());
      const double da = *std::min_element(d.begin(), d.end());
      EXPECT_NEAR(sa.min_distance, da, 1e-12);
      contacts_with += da < 0;
      forward_kinematics(m, qb.data(), fk);
      sc.distances(fk, d.data());
      const double db = *std::min_element(d.begin(), d.end());
      // Without the term the contact left is still measured and reported.
      EXPECT_NEAR(sb.min_distance, db, 1e-12);
      contacts_without += db < 0;
    }
    EXPECT_GE(contacts_without, static_cast<int>(poses.size()) * 3 / 4) << ik_method_name(method);
    EXPECT_EQ(contacts_with, 0) << ik_method_name(method);
  }
}

void check_min_distance();

TEST(Collision, MinDistanceIsTheMinimumOfTheDistances) {
  // The pruned searches give exactly the smallest of distances() and its contacts, in contact and
  // far from it, and with a bound exactly what is below it: on the vector path (AVX-512, where
  // the processor has it) and on the scalar search, to the bit.
  for (const int level : {2, 0}) {
    SCOPED_TRACE("vector level " + std::to_string(level));
    const int before = detail::limit_collision_vectors(level);
    check_min_distance();
    detail::limit_collision_vectors(before);
  }
}

void check_min_distance() {
  const RobotModel& m = RobotModel::nao();
  const SelfCollision sc(m);
  std::mt19937 rng(13);
  FkData<double> fk;
  std::vector<double> d(sc.pairs().size());
  int in_contact = 0;
  for (int k = 0; k < 2000; ++k) {
    const Eigen::VectorXd q = k == 0 ? m.default_pose() : random_q(m, rng);
    forward_kinematics(m, q.data(), fk);
    sc.distances(fk, d.data());
    const double want = *std::min_element(d.begin(), d.end());
    EXPECT_EQ(sc.min_distance(fk), want) << k;
    // Bounded: exact below the bound, the bound itself otherwise.
    for (const double below : {0.0, 0.004, 0.03, want, want + 1e-4}) {
      const double got = sc.min_distance(fk, below);
      if (want < below)
        EXPECT_EQ(got, want) << k << " " << below;
      else
        EXPECT_EQ(got, below) << k << " " << below;
    }
    // Only the contacts asked for: the same values below 0, +inf or >= 0 elsewhere.
    std::vector<double> c(d.size());
    sc.distances(fk, c.data(), 0.0);
    for (std::size_t i = 0; i < d.size(); ++i) {
      if (d[i] < 0)
        EXPECT_EQ(c[i], d[i]);
      else
        EXPECT_GE(c[i], 0);
    }
    in_contact += want < 0;
  }
  EXPECT_GT(in_contact, 100);
  EXPECT_LT(in_contact, 1990);
}
