// The NPR objective: the seed's loss on hand-computed cases, its symmetries, the residual form the
// IK minimises against its definition (pseudo-Huber of the exact angle, both residual forms), the
// per-limb report, float and double agreeing, and option checks.

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Geometry>

#include "mapper/npr.hpp"

using namespace h3d::mapper;

namespace {

constexpr double kDeg = 180 / kNprPi;

// A spec with every limb at position p and quaternion q.
std::vector<double> spec(const Eigen::Vector3d& p, const Eigen::Quaterniond& q) {
  std::vector<double> s(28);
  for (int k = 0; k < 4; ++k) {
    double* o = s.data() + 7 * k;
    o[0] = p.x(), o[1] = p.y(), o[2] = p.z();
    o[3] = q.w(), o[4] = q.x(), o[5] = q.y(), o[6] = q.z();
  }
  return s;
}

Eigen::Quaterniond random_quaternion(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
  return q.normalized();
}

// The clamp's floor: 2 acos(1 - 1e-6) = 0.16206 degrees.
const double kFloorDeg = 2 * std::acos(kNprQuatClamp) * kDeg;

TEST(Npr, IdenticalSpecsCostTheClampFloorOnly) {
  std::mt19937 rng(1);
  const auto s = spec({0.1, -0.2, -0.9}, random_quaternion(rng));
  double lt = -1, lq = -1;
  const double L = npr_loss(s.data(), s.data(), NprWeights{}, &lt, &lq);
  EXPECT_EQ(lt, 0);
  EXPECT_NEAR(lq, kFloorDeg, 1e-9);
  EXPECT_NEAR(kFloorDeg, 0.162, 1e-3);
  EXPECT_NEAR(L, kFloorDeg, 1e-9);
}

TEST(Npr, HandComputedValues) {
  const Eigen::Quaterniond id = Eigen::Quaterniond::Identity();
  auto target = spec({0, 0, 0}, id);
  auto pred = target;
  pred[0] += 0.1;          // left arm x
  pred[7 * 2 + 2] -= 0.2;  // left leg z
  // right arm turned by 90 degrees about z
  const Eigen::Quaterniond r(Eigen::AngleAxisd(kNprPi / 2, Eigen::Vector3d::UnitZ()));
  pred[7 + 3] = r.w(), pred[7 + 4] = r.x(), pred[7 + 5] = r.y(), pred[7 + 6] = r.z();
  double lt, lq;
  const double L = npr_loss(pred.data(), target.data(), NprWeights{}, &lt, &lq);
  EXPECT_NEAR(lt, 219.6 * 0.01 / 6 + 248.09 * 0.04 / 6, 1e-12);
  EXPECT_NEAR(lq, (90 + 3 * kFloorDeg) / 4, 1e-9);
  EXPECT_NEAR(L, lt + lq, 1e-12);
  NprWeights w;
  w.trans = 2;
  w.quat = 0.5;
  EXPECT_NEAR(npr_loss(pred.data(), target.data(), w), 2 * lt + 0.5 * lq, 1e-12);
  w = NprWeights{};
  w.limb_rotation = {1, 3, 1, 1};
  w.limb_position = {2, 1, 1, 1};
  double lt2, lq2;
  npr_loss(pred.data(), target.data(), w, &lt2, &lq2);
  EXPECT_NEAR(lt2, 2 * 219.6 * 0.01 / 6 + 248.09 * 0.04 / 6, 1e-12);
  EXPECT_NEAR(lq2, (3 * 90 + 3 * kFloorDeg) / 4, 1e-9);
}

TEST(Npr, QuaternionSignDoesNotMatter) {
  std::mt19937 rng(2);
  for (int i = 0; i < 20; ++i) {
    const auto t = spec({0.3, 0.1, -0.5}, random_quaternion(rng));
    auto p = spec({0.2, 0.1, -0.4}, random_quaternion(rng));
    const double L = npr_loss(p.data(), t.data());
    for (int k = 0; k < 4; ++k)
      for (int c = 3; c < 7; ++c) p[static_cast<std::size_t>(7 * k + c)] *= -1;
    EXPECT_NEAR(npr_loss(p.data(), t.data()), L, 1e-12);
    const NprResidualWeights rw = NprResidualWeights::from(NprWeights{}, 1);
    double r1[24], r2[24];
    npr_residuals(p.data(), t.data(), rw, r1);
    for (int k = 0; k < 4; ++k)
      for (int c = 3; c < 7; ++c) p[static_cast<std::size_t>(7 * k + c)] *= -1;
    npr_residuals(p.data(), t.data(), rw, r2);
    for (int j = 0; j < 24; ++j) EXPECT_NEAR(r1[j], r2[j], 1e-12);
  }
}

// The sum of squared residuals is w_trans L_trans + w_quat * mean_k limb_rotation_k rho(theta_k),
// theta exact (no clamp), rho the pseudo-Huber of delta; in the linear form, the same after
// SoftLOne(a): 2 a^2 (sqrt(1 + s / a^2) - 1).
TEST(Npr, ResidualsSumToTheSmoothedObjective) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  NprWeights w;
  w.trans = 1.5;
  w.quat = 0.7;
  w.limb_rotation = {1, 2, 0.5, 1};
  w.limb_position = {1, 1, 3, 0.5};
  for (double delta : {0.1, 1.0, 10.0}) {
    const NprResidualWeights smooth = NprResidualWeights::from(w, delta);
    const NprResidualWeights linear = NprResidualWeights::from(w, delta, true);
    // angles from 0 through tiny (the series branch) to near 180 degrees
    for (double angle_deg : {0.0, 1e-9, 1e-5, 0.01, 0.5, 3.0, 30.0, 120.0, 179.0}) {
      std::vector<double> t(28), p(28);
      double expect = 0, lt = 0;
      for (int k = 0; k < 4; ++k) {
        const Eigen::Quaterniond qt = random_quaternion(rng);
        const Eigen::Vector3d axis = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
        const Eigen::Quaterniond qp =
            Eigen::Quaterniond(Eigen::AngleAxisd(angle_deg / kDeg, axis)) * qt;
        double* a = t.data() + 7 * k;
        double* b = p.data() + 7 * k;
        for (int i = 0; i < 3; ++i) a[i] = u(rng), b[i] = a[i] + 0.1 * u(rng);
        a[3] = qt.w(), a[4] = qt.x(), a[5] = qt.y(), a[6] = qt.z();
        b[3] = qp.w(), b[4] = qp.x(), b[5] = qp.y(), b[6] = qp.z();
        const double th = quaternion_angle(a + 3, b + 3) * kDeg;
        EXPECT_NEAR(th, angle_deg, 1e-6);
        const std::size_t ku = static_cast<std::size_t>(k);
        const double rho = delta * (std::sqrt(1 + (th / delta) * (th / delta)) - 1);
        EXPECT_LE(rho, th + 1e-12);
        EXPECT_GE(rho, th - delta - 1e-12);
        expect += w.quat * w.limb_rotation[ku] / 4 * rho;
        double d2 = 0;
        for (int i = 0; i < 3; ++i) d2 += (a[i] - b[i]) * (a[i] - b[i]);
        lt += w.limb_position[ku] * w.position_scale[ku] / 6 * d2;
      }
      expect += w.trans * lt;
      double r[24], rl[24];
      npr_residuals(p.data(), t.data(), smooth, r);
      npr_residuals(p.data(), t.data(), linear, rl);
      double sum = 0, sum_lin = 0;
      for (int k = 0; k < 4; ++k) {
        for (int i = 0; i < 6; ++i) sum += r[6 * k + i] * r[6 * k + i];
        for (int i = 0; i < 3; ++i) sum_lin += rl[6 * k + i] * rl[6 * k + i];
        double s = 0;
        for (int i = 3; i < 6; ++i) s += rl[6 * k + i] * rl[6 * k + i];
        const double a2 = linear.loss_scale[static_cast<std::size_t>(k)] *
                          linear.loss_scale[static_cast<std::size_t>(k)];
        sum_lin += 2 * a2 * (std::sqrt(1 + s / a2) - 1);
      }
      EXPECT_NEAR(sum, expect, 1e-9 * (1 + expect)) << "delta " << delta << " angle " << angle_deg;
      EXPECT_NEAR(sum_lin, expect, 1e-9 * (1 + expect))
          << "delta " << delta << " angle " << angle_deg;
    }
  }
}

TEST(Npr, ReportGivesPerLimbErrorsInSpecUnitsMetresAndDegrees) {
  const Eigen::Quaterniond id = Eigen::Quaterniond::Identity();
  auto target = spec({0, 0, -1}, id);
  auto pred = target;
  pred[7 * 3 + 0] += 0.03;
  pred[7 * 3 + 1] += 0.04;  // right leg: 0.05 normalised
  const Eigen::Quaterniond r(Eigen::AngleAxisd(10 / kDeg, Eigen::Vector3d(1, 1, 0).normalized()));
  pred[3] = -r.w(), pred[4] = -r.x(), pred[5] = -r.y(), pred[6] = -r.z();  // left arm 10 deg
  // an unnormalised target quaternion is normalised first
  for (int c = 3; c < 7; ++c) target[static_cast<std::size_t>(7 + c)] *= 3;
  const NprReport rep = npr_report(pred.data(), target.data(), {0.2196, 0.2196, 0.24809, 0.24809});
  EXPECT_NEAR(rep.limbs[3].position, 0.05, 1e-12);
  EXPECT_NEAR(rep.limbs[3].position_m, 0.05 * 0.24809, 1e-12);
  EXPECT_NEAR(rep.limbs[0].rotation_deg, 10, 1e-9);
  EXPECT_NEAR(rep.limbs[1].rotation_deg, 0, 1e-6);
  EXPECT_NEAR(rep.trans, 248.09 * 0.0025 / 6, 1e-12);
  EXPECT_NEAR(rep.quat, (10 + 3 * kFloorDeg) / 4, 1e-6);
  NprMean mean;
  mean.add(rep);
  mean.add(NprReport{});
  EXPECT_EQ(mean.count(), 2u);
  EXPECT_NEAR(mean.mean().limbs[0].rotation_deg, 5, 1e-9);
  EXPECT_NEAR(mean.mean().total, rep.total / 2, 1e-12);
}

TEST(Npr, FloatAgreesWithDouble) {
  std::mt19937 rng(4);
  for (int i = 0; i < 20; ++i) {
    const auto t = spec({0.3, -0.1, -0.7}, random_quaternion(rng));
    const auto p = spec({0.25, -0.05, -0.75}, random_quaternion(rng));
    const std::vector<float> tf(t.begin(), t.end()), pf(p.begin(), p.end());
    const double L = npr_loss(p.data(), t.data());
    EXPECT_NEAR(npr_loss(pf.data(), tf.data()), L, 1e-4 * (1 + L));
  }
}

TEST(Npr, WeightsAreChecked) {
  std::string why;
  EXPECT_TRUE(NprWeights{}.IsValid(&why));
  NprWeights w;
  w.trans = -1;
  EXPECT_FALSE(w.IsValid(&why));
  EXPECT_NE(why.find("position weight"), std::string::npos);
  w = NprWeights{};
  w.limb_rotation[2] = std::nan("");
  EXPECT_FALSE(w.IsValid(&why));
  EXPECT_NE(why.find("limb_rotation[2]"), std::string::npos);
  EXPECT_FALSE(w.IsValid(nullptr));
}

}  // namespace
