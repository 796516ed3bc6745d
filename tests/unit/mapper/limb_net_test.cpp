// The limbs architecture of the angle network: its layout agrees with the robot's mirror symmetry,
// its outputs are mirror-equivariant, its gradients are right, its files round trip and the fast
// predictor agrees with the double-precision forward pass.

#include <gtest/gtest.h>
#include <algorithm>
#include <cmath>

#include "formats/error.hpp"
#include "formats/npz.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"
#include "tests/unit/mapper/random_specs.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;
using namespace h3d::mapper;

namespace {

AngleNet fresh_limbs(const std::vector<int>& hidden, std::uint64_t seed, bool batch_norm = true,
                     int features = 2, bool arm_sees_legs = false) {
  const RobotModel& m = RobotModel::nao();
  nn::MlpSpec spec;
  spec.batch_norm = batch_norm;
  LimbNetSpec limbs;
  limbs.arm_hidden = hidden;
  limbs.leg_hidden = {hidden.back() + 3};  // a different shape for the legs
  limbs.features = features;
  limbs.arm_sees_legs = arm_sees_legs;
  AngleNet net(spec, limbs, LimbLayout::from_model(m), m.lower(), m.upper());
  nn::Rng rng(seed);
  net.init(rng);
  return net;
}

using testing_poses::random_specs;

// The mirror of a whole spec: left and right limbs swapped, each mirrored.
nn::Mat<double> mirror_specs(const nn::Mat<double>& X) {
  nn::Mat<double> Y(X.rows(), X.cols());
  for (Eigen::Index c = 0; c < X.cols(); ++c)
    for (int limb = 0; limb < 4; ++limb)
      for (int k = 0; k < 7; ++k)
        Y((limb ^ 1) * 7 + k, c) = kSpecMirror[static_cast<std::size_t>(k)] * X(limb * 7 + k, c);
  return Y;
}

}  // namespace

TEST(LimbLayout, NaoArmsAndLegsWithTheirMirrorSigns) {
  const LimbLayout L = LimbLayout::from_model(RobotModel::nao());
  EXPECT_EQ(L.arm[0], (std::vector<int>{0, 1, 2, 3, 4}));
  EXPECT_EQ(L.arm[1], (std::vector<int>{5, 6, 7, 8, 9}));
  EXPECT_EQ(L.leg[0], (std::vector<int>{10, 11, 12, 13, 14, 15}));
  EXPECT_EQ(L.leg[1], (std::vector<int>{10, 16, 17, 18, 19, 20}));  // HipYawPitch shared
  // Pitch joints (about y) keep their angle in the mirror, roll and yaw joints flip.
  EXPECT_EQ(L.arm_sign, (std::vector<double>{1, -1, -1, -1, -1}));
  EXPECT_EQ(L.leg_sign, (std::vector<double>{1, -1, 1, 1, 1, -1}));
  EXPECT_DOUBLE_EQ(L.leg_share(0), 0.5);
  EXPECT_DOUBLE_EQ(L.leg_share(1), 1.0);
  std::string why;
  EXPECT_TRUE(L.IsValid(21, &why)) << why;
  LimbLayout bad = L;
  bad.arm[1][0] = 0;  // joint 0 on two limbs, joint 5 on none
  EXPECT_FALSE(bad.IsValid(21, &why));
}

// The premise of sharing one MLP between the sides: the robot's spec of the mirrored pose (right
// angles = sign x left angles) is the mirror of the left limbs' spec.
TEST(LimbLayout, MirroredAnglesGiveTheMirroredSpec) {
  const RobotModel& m = RobotModel::nao();
  const LimbLayout L = LimbLayout::from_model(m);
  nn::Rng rng(3);
  FkData<double> fk;
  double worst = 0;
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<double> q(m.dof(), 0.0);
    auto draw = [&](int j, double sign) {
      // Within both sides' limits so that the mirrored angle is valid too.
      const auto a = static_cast<Eigen::Index>(j);
      const double u = rng.uniform();
      return sign * (m.lower()[a] + (m.upper()[a] - m.lower()[a]) * u);
    };
    for (std::size_t k = 0; k < L.arm[0].size(); ++k) {
      q[static_cast<std::size_t>(L.arm[0][k])] = draw(L.arm[0][k], 1);
      q[static_cast<std::size_t>(L.arm[1][k])] = L.arm_sign[k] * q[static_cast<std::size_t>(L.arm[0][k])];
    }
    for (std::size_t k = 0; k < L.leg[0].size(); ++k) {
      q[static_cast<std::size_t>(L.leg[0][k])] = draw(L.leg[0][k], 1);
      q[static_cast<std::size_t>(L.leg[1][k])] = L.leg_sign[k] * q[static_cast<std::size_t>(L.leg[0][k])];
    }
    double s[28];
    robot_spec(m, q.data(), fk, s);
    for (int limb : {0, 2}) {
      // Quaternions: q and -q are the same rotation.
      double d_pos = 0, d_q = 0, d_qn = 0;
      for (int k = 0; k < 7; ++k) {
        const double mirrored = kSpecMirror[static_cast<std::size_t>(k)] * s[limb * 7 + k];
        const double right = s[(limb + 1) * 7 + k];
        if (k < 3) d_pos = std::max(d_pos, std::fabs(mirrored - right));
        else d_q = std::max(d_q, std::fabs(mirrored - right)), d_qn = std::max(d_qn, std::fabs(mirrored + right));
      }
      worst = std::max(worst, std::max(d_pos, std::min(d_q, d_qn)));
    }
  }
  EXPECT_LT(worst, 1e-9);
}

TEST(LimbNet, RawOutputsAreMirrorEquivariant) {
  for (bool legs : {false, true}) {
  SCOPED_TRACE(legs ? "the arm sees the legs" : "the arm alone");
  AngleNet net = fresh_limbs({16, 16}, 5, true, 2, legs);
  const nn::Mat<double> X = random_specs(40, 11);
  nn::Mat<double> warm = X;
  net.forward(warm, true);  // running statistics away from their initial values
  const nn::Mat<double> a = net.forward(X, false);
  const nn::Mat<double> b = net.forward(mirror_specs(X), false);
  const LimbLayout& L = net.layout();
  double worst = 0;
  for (Eigen::Index c = 0; c < X.cols(); ++c) {
    for (std::size_t k = 0; k < L.arm[0].size(); ++k)
      worst = std::max(worst, std::fabs(b(L.arm[1][k], c) - L.arm_sign[k] * a(L.arm[0][k], c)));
    for (std::size_t k = 0; k < L.leg[0].size(); ++k)
      worst = std::max(worst, std::fabs(b(L.leg[1][k], c) - L.leg_sign[k] * a(L.leg[0][k], c)));
  }
  EXPECT_LT(worst, 1e-12);
  }
}

TEST(LimbNet, GradientsMatchFiniteDifferences) {
  for (bool bn : {true, false}) {
    AngleNet net = fresh_limbs({6, 5}, 7, bn, bn ? 2 : 0, !bn);
    const nn::Mat<double> X = random_specs(9, 13);
    nn::Mat<double> C(21, 9);
    for (Eigen::Index k = 0; k < C.size(); ++k) C.data()[k] = std::sin(1.7 * static_cast<double>(k));
    auto loss = [&]() { return (net.forward(X, true).array() * C.array()).sum(); };
    net.zero_grad();
    loss();
    net.backward(C);
    double worst = 0;
    int checked = 0;
    for (nn::Param<double>* p : net.params()) {
      for (Eigen::Index k = 0; k < p->value.size(); k += 3) {
        const double keep = p->value.data()[k], h = 1e-6;
        p->value.data()[k] = keep + h;
        const double up = loss();
        p->value.data()[k] = keep - h;
        const double down = loss();
        p->value.data()[k] = keep;
        const double fd = (up - down) / (2 * h), an = p->grad.data()[k];
        worst = std::max(worst, std::fabs(fd - an) / std::max(1.0, std::fabs(fd)));
        ++checked;
      }
    }
    EXPECT_GT(checked, 50);
    EXPECT_LT(worst, 1e-6) << "batch_norm " << bn;
  }
}

TEST(LimbNet, SaveLoadAndTheFastPredictorAgreeWithTheForwardPass) {
  for (int variant : {0, 1, 2, 3, 4}) {
  const int features = variant % 3;
  const bool legs = variant >= 3;  // the arm sees the legs (raw and frame features)
  SCOPED_TRACE("features " + std::to_string(features) + (legs ? ", arm sees legs" : ""));
  AngleNet net = fresh_limbs({24, 24}, 17, true, features, legs);
  if (features == 1) net.set_output(NetOutput::kClamp);
  const int T = 37;  // not a multiple of the predictor's block
  nn::Mat<double> X = random_specs(T, 19);
  net.forward(X, true);
  const std::string path = test::scratch_dir() + "/limbs.npz";
  net.save(path);
  const AngleNet back = AngleNet::load(path);
  ASSERT_EQ(back.arch(), NetArch::kLimbs);
  EXPECT_EQ(back.hidden(), (std::vector<int>{24, 24}));
  EXPECT_EQ(back.leg_mlp().spec().hidden, (std::vector<int>{27}));
  EXPECT_EQ(back.limb_spec().features, features);
  EXPECT_EQ(back.limb_spec().arm_sees_legs, legs);
  EXPECT_EQ(back.output(), features == 1 ? NetOutput::kClamp : NetOutput::kSigmoid);
  EXPECT_EQ(back.layout().leg[1], net.layout().leg[1]);
  const std::size_t n = static_cast<std::size_t>(limb_feature_count(features));
  const std::size_t na = legs ? 3 * n : n;
  EXPECT_EQ(back.macs_per_frame(), 2u * (na * 24 + 24 * 24 + 24 * 5 + 2 * n * 27 + 27 * 6));
  nn::Mat<double> Q = net.forward(X, false);
  net.scale_outputs(Q);
  std::vector<float> spec(static_cast<std::size_t>(T) * 28), q(static_cast<std::size_t>(T) * 21),
      one(21);
  for (int t = 0; t < T; ++t)
    for (int k = 0; k < 28; ++k) spec[static_cast<std::size_t>(t * 28 + k)] = static_cast<float>(X(k, t));
  AnglePredictor pred(back);
  pred.predict(spec.data(), static_cast<std::size_t>(T), q.data());
  const RobotModel& m = RobotModel::nao();
  double worst = 0, worst_single = 0;
  for (int t = 0; t < T; ++t) {
    pred.predict(spec.data() + t * 28, 1, one.data());
    for (int j = 0; j < 21; ++j) {
      const float v = q[static_cast<std::size_t>(t * 21 + j)];
      worst = std::max(worst, std::fabs(v - Q(j, t)));
      worst_single = std::max(worst_single, static_cast<double>(std::fabs(v - one[static_cast<std::size_t>(j)])));
      EXPECT_GE(v, static_cast<float>(m.lower()[j]));
      EXPECT_LE(v, static_cast<float>(m.upper()[j]));
    }
  }
  EXPECT_LT(worst, 2e-5);
  EXPECT_EQ(worst_single, 0.0);  // a frame's angles do not depend on its block
  }
}

TEST(LimbNet, DamagedLayoutIsAnError) {
  AngleNet net = fresh_limbs({8}, 23);
  const std::string path = test::scratch_dir() + "/limbs_bad.npz";
  net.save(path);
  // Drop the layout: rewrite the archive without limb_leg_sign.
  const npz::Archive a = npz::Archive::load(path);
  npz::Writer w;
  for (const auto& n : a.names())
    if (n != "limb_leg_sign") w.add_raw(n, a.raw(n));
  w.save(path);
  try {
    AngleNet::load(path);
    FAIL() << "loaded a limbs model without its layout";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("limb_leg_sign"), std::string::npos) << e.what();
  }
}

TEST(LimbNet, ClampOutputReachesTheLimitsAndOnlyComesBack) {
  AngleNet net = fresh_limbs({8}, 29);
  net.set_output(NetOutput::kClamp);
  const RobotModel& m = RobotModel::nao();
  nn::Mat<double> z(21, 3);
  z.col(0).setConstant(1.5);   // beyond the upper limit
  z.col(1).setConstant(-1.5);  // beyond the lower limit
  z.col(2).setConstant(0.3);   // inside
  net.scale_outputs(z);
  for (int j = 0; j < 21; ++j) {
    const double range = m.upper()[j] - m.lower()[j];
    EXPECT_EQ(z(j, 0), m.upper()[j]);
    EXPECT_EQ(z(j, 1), m.lower()[j]);
    EXPECT_NEAR(z(j, 2), m.lower()[j] + range * 0.65, 1e-12);
    EXPECT_NEAR(net.output_gradient(j, 0.3, 1.0), range / 2, 1e-12);
    // Inside: the chain rule. Above the limit: a loss that wants q lower (dL/dq > 0) passes, one
    // that wants it higher does not; the pull back is there either way.
    EXPECT_NEAR(net.output_gradient(j, 0.3, 2.0), range, 1e-12);
    EXPECT_NEAR(net.output_gradient(j, 1.5, 2.0), range + 2 * kClampPull * 0.5, 1e-12);
    EXPECT_NEAR(net.output_gradient(j, 1.5, -2.0), 2 * kClampPull * 0.5, 1e-12);
    EXPECT_NEAR(net.output_gradient(j, -1.5, 2.0), -2 * kClampPull * 0.5, 1e-12);
  }
}
