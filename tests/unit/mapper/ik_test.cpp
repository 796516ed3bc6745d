// The IK mappers: round trips from a cold start (random angles within the limits -> robot spec ->
// IK -> spec within 1e-4 and 0.05 degree), outputs always within the limits with the hip coupled,
// warm starts, the smoothness term, options and bad input, the seed's own clip against the seed's
// network, and `h3d map`.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <ostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::mapper;

namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::VectorXd random_q(const RobotModel& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  Eigen::VectorXd q(static_cast<Eigen::Index>(m.dof()));
  for (Eigen::Index i = 0; i < q.size(); ++i)
    q[i] = m.lower()[i] + u(rng) * (m.upper()[i] - m.lower()[i]);
  return q;
}

std::vector<double> spec_of(const RobotModel& m, const double* q) {
  FkData<double> fk;
  std::vector<double> s(28);
  robot_spec(m, q, fk, s.data());
  return s;
}

double max_position_error(const NprReport& r) {
  double e = 0;
  for (const auto& l : r.limbs) e = std::max(e, l.position);
  return e;
}
double max_rotation_error(const NprReport& r) {
  double e = 0;
  for (const auto& l : r.limbs) e = std::max(e, l.rotation_deg);
  return e;
}

// Within the limits, exactly, and RHipYawPitch follows LHipYawPitch in the model's kinematics: the
// right pelvis frame is the rotation by q[LHipYawPitch] about RHipYawPitch's axis.
void expect_valid(const RobotModel& m, const double* q) {
  for (std::size_t i = 0; i < m.dof(); ++i) {
    const Eigen::Index k = static_cast<Eigen::Index>(i);
    ASSERT_TRUE(std::isfinite(q[i]));
    EXPECT_GE(q[i], m.lower()[k]) << m.map().joints[i];
    EXPECT_LE(q[i], m.upper()[k]) << m.map().joints[i];
  }
  const int l = m.find_joint("LHipYawPitch"), r = m.find_joint("RHipYawPitch");
  ASSERT_GE(l, 0);
  ASSERT_GE(r, 0);
  const Joint& jl = m.joints()[static_cast<std::size_t>(l)];
  const Joint& jr = m.joints()[static_cast<std::size_t>(r)];
  FkData<double> fk;
  forward_kinematics(m, q, fk);
  const Eigen::Matrix3d R_rel = fk.X_RL[static_cast<std::size_t>(jr.parent)].R.transpose() *
                                fk.X_RL[static_cast<std::size_t>(jr.child)].R;
  const Eigen::Matrix3d expect =
      jr.R_PJ * Eigen::AngleAxisd(q[jl.dof], jr.axis.normalized()).toRotationMatrix();
  EXPECT_LT((R_rel - expect).cwiseAbs().maxCoeff(), 1e-12) << "RHipYawPitch != LHipYawPitch";
}

struct Method {
  const char* name;
  IkMethod method;
  const char* algorithm;
  IkDerivatives derivatives;
  int frames;  // round-trip configurations (Jets are slower)
};

void PrintTo(const Method& c, std::ostream* os) {
  *os << c.name;
}

class IkRoundTrip : public ::testing::TestWithParam<Method> {};

// 200 random configurations within the limits -> robot spec -> IK from a cold start -> spec. The
// default cold start (default pose, zero, mid-range, then up to 4 random starts) reaches all of
// them; the three fixed seeds alone most of them.
TEST_P(IkRoundTrip, ColdStartRecoversTheSpec) {
  const Method mt = GetParam();
  const RobotModel& m = RobotModel::nao();
  for (const bool seeds_only : {false, true}) {
    IkOptions o;
    o.method = mt.method;
    o.algorithm = mt.algorithm;
    o.derivatives = mt.derivatives;
    o.collision.weight = 0;  // random configurations collide; the round trip is about reaching
    if (seeds_only) o.random_starts = 0;
    IkSolver ik(m, o);
    std::mt19937 rng(11);
    int ok = 0, converged = 0;
    double worst_p = 0, worst_r = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (int t = 0; t < mt.frames; ++t) {
      const Eigen::VectorXd q = random_q(m, rng);
      const std::vector<double> target = spec_of(m, q.data());
      std::vector<double> out(m.dof(), 0.0);
      const IkFrameSummary s = ik.solve(target.data(), out.data());
      expect_valid(m, out.data());
      // the summary's errors are those of the returned angles
      const std::vector<double> got = spec_of(m, out.data());
      const NprReport check = npr_report(got.data(), target.data(), limb_lengths(m));
      EXPECT_NEAR(check.total, s.npr.total, 1e-9);
      const double ep = max_position_error(s.npr), er = max_rotation_error(s.npr);
      if (ep <= 1e-4 && er <= 0.05) {
        ++ok;
        worst_p = std::max(worst_p, ep);
        worst_r = std::max(worst_r, er);
      }
      converged += s.converged ? 1 : 0;
      EXPECT_FALSE(s.warm_started);
      EXPECT_GE(s.starts, 3);
    }
    const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double rate = static_cast<double>(ok) / mt.frames;
    std::printf(
        "[%s, %s] %d/%d round trips within 1e-4 and 0.05 deg (%.1f%%), %d converged; worst "
        "of those: position %.2e, rotation %.2e deg; %.0f frames/s\n",
        mt.name, seeds_only ? "3 seeds" : "default cold start", ok, mt.frames, 100 * rate,
        converged, worst_p, worst_r, mt.frames / sec);
    EXPECT_GE(rate, seeds_only ? 0.85 : 0.97) << mt.name;
  }
}

INSTANTIATE_TEST_SUITE_P(
    Methods, IkRoundTrip,
    ::testing::Values(
        Method{"nlopt_lbfgs", IkMethod::kNlopt, "", IkDerivatives::kAnalytic, 200},
        Method{"nlopt_slsqp", IkMethod::kNlopt, "LD_SLSQP", IkDerivatives::kAnalytic, 200},
        Method{"ceres_lm", IkMethod::kCeres, "", IkDerivatives::kAnalytic, 200},
        Method{"ceres_lm_jets", IkMethod::kCeres, "", IkDerivatives::kAutoDiff, 40},
        Method{"nlopt_lbfgs_jets", IkMethod::kNlopt, "", IkDerivatives::kAutoDiff, 40}),
    [](const auto& param_info) { return std::string(param_info.param.name); });

// A derivative-free NLopt algorithm reaches the targets too, given more evaluations.
TEST(Ik, DerivativeFreeRoundTrip) {
  const RobotModel& m = RobotModel::nao();
  IkOptions o;
  o.collision.weight = 0;  // random configurations collide
  o.algorithm = "LN_BOBYQA";
  o.max_iterations = 3000;
  o.random_starts = 0;
  IkSolver ik(m, o);
  std::mt19937 rng(5);
  int ok = 0;
  for (int t = 0; t < 20; ++t) {
    const Eigen::VectorXd q = random_q(m, rng);
    const auto target = spec_of(m, q.data());
    std::vector<double> out(m.dof());
    const IkFrameSummary s = ik.solve(target.data(), out.data());
    expect_valid(m, out.data());
    ok += max_position_error(s.npr) <= 1e-3 && max_rotation_error(s.npr) <= 0.5;
  }
  EXPECT_GE(ok, 15);
}

// Unreachable targets (random positions and orientations, human clips): the angles stay within the
// limits and the hip coupled, for both methods and both forms of the limits.
TEST(Ik, OutputsAlwaysWithinLimitsAndCoupled) {
  const RobotModel& m = RobotModel::nao();
  std::mt19937 rng(9);
  std::normal_distribution<double> n(0, 1);
  for (const IkMethod method : {IkMethod::kNlopt, IkMethod::kCeres}) {
    for (const bool box : {false, true}) {
      IkOptions o;
      o.method = method;
      o.ceres_box_bounds = box;
      o.random_starts = 1;
      IkSolver ik(m, o);
      std::vector<double> q(m.dof(), 0.0);
      for (int t = 0; t < 30; ++t) {
        std::vector<double> target(28);
        for (double& v : target) v = 0.7 * n(rng);
        const IkFrameSummary s = ik.solve(target.data(), q.data(), t % 2 == 1);
        expect_valid(m, q.data());
        EXPECT_TRUE(std::isfinite(s.cost));
        EXPECT_GT(s.npr.total, 0);
      }
    }
  }
}

// A smooth trajectory of the robot itself: warm starts from the previous frame need fewer
// iterations than cold starts, and reach the targets as well.
TEST(Ik, WarmStartReducesIterations) {
  const RobotModel& m = RobotModel::nao();
  const std::size_t T = 60, dof = m.dof();
  std::mt19937 rng(21);
  const Eigen::VectorXd a = random_q(m, rng), b = random_q(m, rng);
  std::vector<double> targets(T * 28);
  for (std::size_t t = 0; t < T; ++t) {
    const double s = 0.5 - 0.5 * std::cos(kPi * static_cast<double>(t) / (T - 1));
    const Eigen::VectorXd q = (1 - s) * a + s * b;
    const auto sp = spec_of(m, q.data());
    std::copy(sp.begin(), sp.end(), targets.begin() + static_cast<long>(28 * t));
  }
  for (const IkMethod method : {IkMethod::kNlopt, IkMethod::kCeres}) {
    long iterations[2];
    for (const bool warm : {true, false}) {
      IkOptions o;
      o.method = method;
      o.warm_start = warm;
      o.collision.weight = 0;  // the random end poses may collide
      o.smooth_weight = 0;     // reaching each frame exactly: no pull towards the previous one
      IkSolver ik(m, o);
      std::vector<double> q(T * dof);
      IkClipSummary cs;
      ik.solve_clip(targets.data(), T, q.data(), cs);
      iterations[warm ? 0 : 1] = cs.iterations;
      ASSERT_EQ(cs.frames.size(), T);
      int reached = 0;
      for (std::size_t t = 0; t < T; ++t) {
        expect_valid(m, q.data() + t * dof);
        EXPECT_EQ(cs.frames[t].warm_started, warm && t > 0);
        reached += max_position_error(cs.frames[t].npr) <= 1e-4 &&
                   max_rotation_error(cs.frames[t].npr) <= 0.05;
      }
      EXPECT_GE(reached, static_cast<int>(T) - 2) << ik_method_name(method) << " warm " << warm;
    }
    std::printf("[%s] iterations over %zu frames: warm %ld, cold %ld\n", ik_method_name(method), T,
                iterations[0], iterations[1]);
    // Ceres: about 9x fewer; NLopt's L-BFGS rebuilds its curvature at every start: about 1.7x.
    EXPECT_LT(iterations[0] * 3, iterations[1] * 2) << ik_method_name(method);
  }
}

// Noisy targets (positions +-0.02, orientations +-3 degrees) of a smooth motion: the smoothness
// term makes the angles jump less from frame to frame.
TEST(Ik, SmoothnessTermReducesJumpsOnNoisyTargets) {
  const RobotModel& m = RobotModel::nao();
  const std::size_t T = 80, dof = m.dof();
  std::mt19937 rng(33);
  std::normal_distribution<double> noise(0, 1);
  const Eigen::VectorXd base = m.default_pose();
  std::vector<double> targets(T * 28);
  for (std::size_t t = 0; t < T; ++t) {
    Eigen::VectorXd q = base;
    const double ph = 2 * kPi * static_cast<double>(t) / T;
    q[0] += 0.6 * std::sin(ph);   // LShoulderPitch
    q[5] += 0.6 * std::cos(ph);   // RShoulderPitch
    q[13] += 0.3 * std::sin(ph);  // LKneePitch
    m.clamp(q.data());
    auto sp = spec_of(m, q.data());
    for (int k = 0; k < 4; ++k) {
      double* s = sp.data() + 7 * k;
      for (int i = 0; i < 3; ++i) s[i] += 0.02 * noise(rng);
      const Eigen::Vector3d axis(noise(rng), noise(rng), noise(rng));
      const Eigen::Quaterniond dq(Eigen::AngleAxisd(3 * kPi / 180 * noise(rng), axis.normalized()));
      const Eigen::Quaterniond r = dq * Eigen::Quaterniond(s[3], s[4], s[5], s[6]);
      s[3] = r.w(), s[4] = r.x(), s[5] = r.y(), s[6] = r.z();
    }
    std::copy(sp.begin(), sp.end(), targets.begin() + static_cast<long>(28 * t));
  }
  for (const IkMethod method : {IkMethod::kNlopt, IkMethod::kCeres}) {
    double jump[2], npr[2];
    for (const double w : {0.0, 2.0}) {
      IkOptions o;
      o.method = method;
      o.smooth_weight = w;
      IkSolver ik(m, o);
      std::vector<double> q(T * dof);
      IkClipSummary cs;
      ik.solve_clip(targets.data(), T, q.data(), cs);
      double j = 0;
      for (std::size_t t = 1; t < T; ++t)
        for (std::size_t i = 0; i < dof; ++i) j += std::abs(q[t * dof + i] - q[(t - 1) * dof + i]);
      jump[w > 0] = j / static_cast<double>((T - 1) * dof);
      npr[w > 0] = cs.mean.total;
      for (std::size_t t = 0; t < T; ++t) expect_valid(m, q.data() + t * dof);
    }
    std::printf(
        "[%s] mean |q_t - q_t-1| per joint: %.4f rad without, %.4f rad with smooth_weight 2; "
        "mean NPR %.3f -> %.3f\n",
        ik_method_name(method), jump[0], jump[1], npr[0], npr[1]);
    EXPECT_LT(jump[1], 0.7 * jump[0]) << ik_method_name(method);
    EXPECT_LT(npr[1], 1.5 * npr[0]) << ik_method_name(method);
  }
}

// Jets and the analytic Jacobians give the same solutions.
TEST(Ik, AutoDiffAndAnalyticAgree) {
  const RobotModel& m = RobotModel::nao();
  std::mt19937 rng(41);
  for (const IkMethod method : {IkMethod::kNlopt, IkMethod::kCeres}) {
    IkOptions a, j;
    a.method = j.method = method;
    j.derivatives = IkDerivatives::kAutoDiff;
    IkSolver ia(m, a), ij(m, j);
    for (int t = 0; t < 5; ++t) {
      const Eigen::VectorXd q = random_q(m, rng);
      const auto target = spec_of(m, q.data());
      std::vector<double> qa(m.dof()), qj(m.dof());
      const IkFrameSummary sa = ia.solve(target.data(), qa.data());
      const IkFrameSummary sj = ij.solve(target.data(), qj.data());
      EXPECT_NEAR(sa.npr.total, sj.npr.total, 1e-6);
    }
  }
}

TEST(Ik, OptionsAndBadTargetsAreRejected) {
  const RobotModel& m = RobotModel::nao();
  std::string why;
  EXPECT_TRUE(IkOptions{}.IsValid(&why)) << why;
  IkOptions o;
  o.algorithm = "LD_NOPE";
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_NE(why.find("LD_LBFGS"), std::string::npos) << why;  // lists the known ones
  EXPECT_THROW(IkSolver(m, o), Error);
  o = IkOptions{};
  o.method = IkMethod::kCeres;
  o.algorithm = "LD_LBFGS";
  EXPECT_FALSE(o.IsValid(&why));
  o = IkOptions{};
  o.weights.quat = -1;
  EXPECT_FALSE(o.IsValid(&why));
  o = IkOptions{};
  o.rotation_smoothing_deg = 0;
  EXPECT_FALSE(o.IsValid(&why));
  o = IkOptions{};
  o.smooth_weight = std::nan("");
  EXPECT_FALSE(o.IsValid(&why));
  o = IkOptions{};
  o.max_iterations = 0;
  EXPECT_FALSE(o.IsValid(&why));
  o = IkOptions{};
  o.cold_seeds.clear();
  o.random_starts = 0;
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_EQ(parse_ik_method("ceres"), IkMethod::kCeres);
  EXPECT_THROW(parse_ik_method("matlab"), Error);

  IkSolver ik(m);
  std::vector<double> q(m.dof());
  std::vector<double> target = spec_of(m, m.default_pose().data());
  target[5] = std::nan("");
  EXPECT_THROW(ik.solve(target.data(), q.data()), Error);
  target = spec_of(m, m.default_pose().data());
  for (int c = 3; c < 7; ++c) target[static_cast<std::size_t>(7 + c)] = 0;
  EXPECT_THROW(ik.solve(target.data(), q.data()), Error);
  std::vector<double> clip(3 * 28);
  for (int t = 0; t < 3; ++t) {
    const auto s = spec_of(m, m.default_pose().data());
    std::copy(s.begin(), s.end(), clip.begin() + 28 * t);
  }
  clip[2 * 28 + 1] = INFINITY;
  std::vector<double> qc(3 * m.dof());
  IkClipSummary cs;
  try {
    ik.solve_clip(clip.data(), 3, qc.data(), cs);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("frame 2"), std::string::npos) << e.what();
  }
}

TEST(Ik, ClipSummaryJson) {
  const RobotModel& m = RobotModel::nao();
  IkSolver ik(m);
  std::vector<double> targets;
  for (int t = 0; t < 4; ++t) {
    Eigen::VectorXd q = m.default_pose();
    q[0] += 0.1 * t;
    const auto s = spec_of(m, q.data());
    targets.insert(targets.end(), s.begin(), s.end());
  }
  std::vector<double> q(4 * m.dof());
  IkClipSummary cs;
  ik.solve_clip(targets.data(), 4, q.data(), cs);
  EXPECT_EQ(cs.converged, 4u);
  const std::string j = cs.to_json(ik.options());
  for (const char* key : {"\"method\": \"nlopt\"", "\"algorithm\": \"LD_LBFGS\"", "\"frames\": 4",
                          "\"mean\"", "\"per_frame\"", "\"right_leg\"", "\"rotation_deg\"",
                          "\"position_m\"", "\"converged\": true", "\"message\""})
    EXPECT_NE(j.find(key), std::string::npos) << key << "\n" << j;
}

// The seed's own clip and spec (../shared/reference/text2motion-nao): the IK's NPR is below that of
// the seed's trained network on its training clip, with the network's angles evaluated by the same
// kinematics (h3dkit's NAO model, the seed's hand offset).
TEST(Ik, SeedClipBelowTheSeedNetwork) {
  H3D_REQUIRE_REFERENCE();
  const RobotModel& m = RobotModel::nao();
  const std::string dir = test::reference_dir() + "/text2motion-nao/";
  const auto spec = npy::load<double>(dir + "001_limb_spec.npy");
  const auto angles = npy::load<double>(dir + "001_joint_angles_26.npy");
  const std::size_t T = spec.shape[0];
  ASSERT_EQ(angles.shape[0], T);
  static const char* const kNaoqi[26] = {
      "HeadYaw",     "LHipYawPitch", "LShoulderPitch", "RHipYawPitch", "RShoulderPitch",
      "HeadPitch",   "LHipRoll",     "LShoulderRoll",  "RHipRoll",     "RShoulderRoll",
      "LHipPitch",   "LElbowYaw",    "RHipPitch",      "RElbowYaw",    "LKneePitch",
      "LElbowRoll",  "RKneePitch",   "RElbowRoll",     "LAnklePitch",  "LWristYaw",
      "RAnklePitch", "RWristYaw",    "LAnkleRoll",     "LHand",        "RAnkleRoll",
      "RHand"};
  NprMean seed;
  FkData<double> fk;
  for (std::size_t t = 0; t < T; ++t) {
    std::vector<double> q(m.dof());
    for (std::size_t i = 0; i < m.dof(); ++i)
      for (int c = 0; c < 26; ++c)
        if (m.map().joints[i] == kNaoqi[c])
          q[i] = angles.data[t * 26 + static_cast<std::size_t>(c)];
    double pred[28];
    robot_spec(m, q.data(), fk, pred);
    seed.add(npr_report(pred, spec.data.data() + 28 * t, limb_lengths(m)));
  }
  const NprReport s = seed.mean();
  for (const IkMethod method : {IkMethod::kNlopt, IkMethod::kCeres}) {
    // With the self-collision term (the default) the result is free of contact and still below
    // the seed network's NPR, which drives the forearms into the thighs; the comparison limb by
    // limb is the seed's problem, without it.
    IkOptions with;
    with.method = method;
    IkSolver ik_with(m, with);
    std::vector<double> qc(T * m.dof());
    IkClipSummary cc;
    ik_with.solve_clip(spec.data.data(), T, qc.data(), cc);
    double closest = 1;
    for (const auto& f : cc.frames) closest = std::min(closest, f.min_distance);
    std::printf("[%s] seed clip with the collision term: NPR %.3f, closest pair %.1f mm\n",
                ik_method_name(method), cc.mean.total, 1e3 * closest);
    EXPECT_LT(cc.mean.total, s.total);
    EXPECT_GE(closest, 0);
    IkOptions o;
    o.method = method;
    o.collision.weight = 0;
    IkSolver ik(m, o);
    std::vector<double> q(T * m.dof());
    IkClipSummary cs;
    ik.solve_clip(spec.data.data(), T, q.data(), cs);
    const NprReport r = cs.mean;
    std::printf("[%s] seed clip, mean NPR %.3f (seed network %.3f); position / rotation (deg):\n",
                ik_method_name(method), r.total, s.total);
    for (std::size_t k = 0; k < 4; ++k)
      std::printf("  limb %zu: IK %.4f / %.2f, network %.4f / %.2f\n", k, r.limbs[k].position,
                  r.limbs[k].rotation_deg, s.limbs[k].position, s.limbs[k].rotation_deg);
    EXPECT_LT(r.total, s.total);
    EXPECT_LT(r.limbs[0].position, 0.7 * s.limbs[0].position);  // the arms, well below
    EXPECT_LT(r.limbs[1].position, 0.7 * s.limbs[1].position);
    EXPECT_LT(r.limbs[0].rotation_deg, 0.5 * s.limbs[0].rotation_deg);
    EXPECT_LT(r.limbs[1].rotation_deg, 0.5 * s.limbs[1].rotation_deg);
    EXPECT_LT(r.limbs[2].rotation_deg + r.limbs[3].rotation_deg,
              s.limbs[2].rotation_deg + s.limbs[3].rotation_deg + 0.5);
    EXPECT_GE(cs.converged, T - 2);
  }
}

// ---- h3d map ---------------------------------------------------------------------------------

std::string h3d_program() {
  if (std::getenv("H3D_BIN")) return test::h3d_bin();
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  const fs::path guess = self.parent_path().parent_path() / "cli" / "h3d";
  return !ec && fs::exists(guess) ? guess.string() : test::h3d_bin();
}

TEST(IkMapCommand, SpecsJointsAndBadFiles) {
  const RobotModel& m = RobotModel::nao();
  const fs::path dir = test::scratch_dir();
  // a spec clip of the robot itself, and a (T,22,3) joint clip of the synthetic rest pose
  std::vector<double> spec;
  std::mt19937 rng(2);
  for (int t = 0; t < 5; ++t) {
    Eigen::VectorXd q = m.default_pose();
    q[0] -= 0.2 * t;
    const auto s = spec_of(m, q.data());
    spec.insert(spec.end(), s.begin(), s.end());
  }
  fs::create_directories(dir / "in");
  npy::save((dir / "in" / "robot.npy").string(), {5, 4, 7}, spec.data());
  std::vector<float> bad(10 * 5, 0.f);
  npy::save((dir / "in" / "bad.npy").string(), {10, 5}, bad.data());
  std::string out;
  const std::string cmd = h3d_program() + " map -q -j 2 --method nlopt --smooth-weight 0 " +
                          (dir / "in").string() + " -o " + (dir / "out").string() + " 2>&1";
  EXPECT_EQ(test::run(cmd, &out), 1) << out;  // bad.npy fails, the other is mapped
  EXPECT_NE(out.find("bad.npy"), std::string::npos) << out;
  EXPECT_NE(out.find("expected (T, 4, 7)"), std::string::npos) << out;
  EXPECT_NE(out.find("mean over 5 frames"), std::string::npos) << out;
  const auto q = npy::load<float>((dir / "out" / "robot.npy").string());
  ASSERT_EQ(q.shape, (std::vector<std::size_t>{5, 21}));
  for (std::size_t t = 0; t < 5; ++t) {
    std::vector<double> qd(q.data.begin() + static_cast<long>(t * 21),
                           q.data.begin() + static_cast<long>(t * 21 + 21));
    expect_valid(m, qd.data());
    const auto got = spec_of(m, qd.data());
    const NprReport r = npr_report(got.data(), spec.data() + 28 * t, limb_lengths(m));
    EXPECT_LT(max_position_error(r), 1e-4);  // float32 angles
    EXPECT_LT(max_rotation_error(r), 0.05);
  }
  std::ifstream js(dir / "out" / "robot.npy.ik.json");
  std::stringstream ss;
  ss << js.rdbuf();
  EXPECT_EQ(ss.str().find("\"per_frame\""), std::string::npos) << "per-frame records on request";
  EXPECT_NE(ss.str().find("\"self_collision\""), std::string::npos);
  EXPECT_EQ(test::run(h3d_program() + " map -q --per-frame " + (dir / "in" / "robot.npy").string() +
                          " -o " + (dir / "pf").string(),
                      &out),
            0)
      << out;
  std::ifstream js2(dir / "pf" / "robot.npy.ik.json");
  std::stringstream ss2;
  ss2 << js2.rdbuf();
  EXPECT_NE(ss2.str().find("\"per_frame\""), std::string::npos);
  EXPECT_FALSE(fs::exists(dir / "out" / "bad.npy"));

  // joints through the human spec, both methods and modes
  if (!test::reference_dir().empty()) {
    const std::string joints = test::reference_dir() + "/text2motion-nao/001.npy";
    for (const char* method : {"nlopt", "ceres"}) {
      const fs::path o = dir / (std::string("j_") + method);
      EXPECT_EQ(test::run(h3d_program() + " map -q --method " + method + " --mode robust " +
                              joints + " -o " + o.string() + " 2>&1",
                          &out),
                0)
          << out;
      const auto qj = npy::load<float>((o / "001.npy").string());
      EXPECT_EQ(qj.shape, (std::vector<std::size_t>{53, 21}));
    }
  }
  // usage errors
  EXPECT_EQ(test::run(h3d_program() + " map --algorithm NOPE " + (dir / "in").string() + " -o " +
                          (dir / "x").string() + " 2>&1",
                      &out),
            2)
      << out;
  EXPECT_NE(out.find("unknown nlopt algorithm"), std::string::npos) << out;
}

}  // namespace
