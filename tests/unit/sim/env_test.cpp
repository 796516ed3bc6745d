// The whole-body tracking environment (pipeline.md section 4): observation layout, reward terms,
// terminations, targets, randomisation and determinism across thread counts.

#include <cmath>
#include <cstring>
#include <filesystem>
#include <random>
#include <set>
#include <vector>

#include <gtest/gtest.h>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/robot_model.hpp"
#include "formats/files.hpp"
#include "sim/env.hpp"
#include "sim/mujoco.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::sim;

namespace {

const mapper::RobotModel& nao() { return mapper::RobotModel::nao(); }

std::vector<double> default_pose() {
  const auto& q = nao().default_pose();
  return std::vector<double>(q.data(), q.data() + q.size());
}

// A few poses near the crouch (arms moved), as clips.
TargetSet some_clips() {
  TargetSet t;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-0.3f, 0.3f);
  for (int c = 0; c < 3; ++c) {
    const std::size_t frames = 5 + static_cast<std::size_t>(c);
    std::vector<float> a(frames * kActionSize);
    for (std::size_t f = 0; f < frames; ++f)
      for (int k = 0; k < kActionSize; ++k)
        a[f * kActionSize + k] = static_cast<float>(nao().default_pose()[k]) + (k < 10 ? u(rng) : 0);
    t.add("clip" + std::to_string(c), frames, a.data(), 20);
  }
  return t;
}

struct Outputs {
  std::vector<float> obs, rew;
  std::vector<std::uint8_t> done, timeout;
  explicit Outputs(std::size_t n) : obs(n * kObsSize), rew(n), done(n), timeout(n) {}
};

}  // namespace

TEST(SimEnv, ObservationHas66ValuesInFourParts) {
  VecEnv env(nao(), TargetSet::single(default_pose()), 2, 1);
  EXPECT_EQ(kObsSize, 66);
  EXPECT_NEAR(env.dt(), 0.012, 1e-12);
  EXPECT_EQ(env.episode_steps(), 1250);
  Outputs o(2);
  env.reset(1, o.obs.data());
  const float* ob = o.obs.data();
  EXPECT_NEAR(ob[0], 0, 1e-6);
  EXPECT_NEAR(ob[1], 0, 1e-6);
  EXPECT_NEAR(ob[2], -1, 1e-6);
  const auto& robot = nao();
  double noise = 0;
  for (int k = 0; k < kActionSize; ++k) {
    // The target is the default pose clipped to the soft limits (the elbows' -0.035 is outside).
    EXPECT_FLOAT_EQ(ob[ObsLayout::kTargets + k], env.target(0)[k]);
    EXPECT_NEAR(ob[ObsLayout::kTargets + k], robot.default_pose()[k], 0.04);
    EXPECT_LE(std::abs(ob[ObsLayout::kJointPos + k]), 0.05 + 1e-6);  // q = default + noise
    noise += std::abs(ob[ObsLayout::kJointPos + k]);
    EXPECT_EQ(ob[ObsLayout::kLastAction + k], 0);
  }
  EXPECT_GT(noise, 0.1);  // there is noise
  std::vector<float> a(2 * kActionSize, 0.0f);
  for (int k = 0; k < kActionSize; ++k) a[k] = 0.01f * static_cast<float>(k);
  env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
  for (int k = 0; k < kActionSize; ++k)
    EXPECT_FLOAT_EQ(o.obs[ObsLayout::kLastAction + k], a[k]);
  EXPECT_NEAR(o.obs[2], -1, 0.01);
}

TEST(SimEnv, RewardTermsAreFiniteWithTheirSigns) {
  VecEnv env(nao(), some_clips(), 3, 1);
  Outputs o(3);
  env.reset(3, o.obs.data());
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(-0.5f, 0.5f);
  std::vector<float> a(3 * kActionSize);
  for (int s = 0; s < 100; ++s) {
    for (float& v : a) v = u(rng);
    env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
    for (std::size_t i = 0; i < 3; ++i) {
      const StepInfo& in = env.info(i);
      double sum = 0;
      for (int k = 0; k < kRewardTerms; ++k) {
        ASSERT_TRUE(std::isfinite(in.terms[k])) << reward_term_name(k);
        sum += in.terms[k];
        if (k == kFeetFlat || k == kDofTarget) {
          EXPECT_GE(in.terms[k], 0) << reward_term_name(k);
        } else {
          EXPECT_LE(in.terms[k], 0) << reward_term_name(k);
        }
      }
      EXPECT_NEAR(o.rew[i], sum, 1e-4);
      for (int k = 0; k < kObsSize; ++k) ASSERT_TRUE(std::isfinite(o.obs[i * kObsSize + k]));
    }
  }
  // Magnitudes at one step, dt-scaled: the target term at most 10 x 0.012, the feet at most
  // 0.3 x 2 x 0.012; the action terms non-zero with random actions.
  const StepInfo& in = env.info(0);
  EXPECT_LE(in.terms[kDofTarget], 10 * 0.012 + 1e-6);
  EXPECT_GT(in.terms[kDofTarget], 0);
  EXPECT_LE(in.terms[kFeetFlat], 0.3 * 2 * 0.012 + 1e-6);
  EXPECT_LT(in.terms[kActionRate], 0);
  EXPECT_LT(in.terms[kAction], 0);
  EXPECT_LT(in.terms[kDofTorque], 0);
  EXPECT_STREQ(reward_term_name(kUndesiredContacts), "undesired_contacts");
}

TEST(SimEnv, ZeroActionsFromCrouchLastTheWholeEpisode) {
  VecEnv env(nao(), TargetSet::single(default_pose()), 1, 1);
  Outputs o(1);
  env.reset(5, o.obs.data());
  std::vector<float> a(kActionSize, 0.0f);
  float max_tilt = 0;
  double total = 0;
  for (int s = 1; s <= env.episode_steps(); ++s) {
    env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
    total += o.rew[0];
    max_tilt = std::max(max_tilt, env.info(0).tilt);
    EXPECT_EQ(env.info(0).undesired_contacts, 0);
    if (s < env.episode_steps()) {
      ASSERT_EQ(o.done[0], 0) << "terminated at step " << s;
    }
  }
  EXPECT_EQ(o.done[0], 1);
  EXPECT_EQ(o.timeout[0], 1);
  EXPECT_FALSE(env.info(0).fallen);
  EXPECT_LT(max_tilt, 5 * M_PI / 180);
  EXPECT_LT(env.info(0).joint_error, 0.02);
  EXPECT_GT(env.info(0).feet_flat, 1.5);
  const auto eps = env.take_episodes();
  ASSERT_EQ(eps.size(), 1u);
  EXPECT_EQ(eps[0].steps, 1250);
  EXPECT_TRUE(eps[0].timeout);
  EXPECT_NEAR(eps[0].total, total, 1e-3 * std::abs(total) + 1e-3);
  EXPECT_EQ(eps[0].sums[kTermination], 0);
  std::printf("15 s of zero actions: return %.3f, max tilt %.2f deg, per term:", total,
              max_tilt * 180 / M_PI);
  for (int k = 0; k < kRewardTerms; ++k) std::printf(" %s %.4g", reward_term_name(k), eps[0].sums[k]);
  std::printf("\n");
  // After the automatic reset the observation is the crouch's again.
  EXPECT_EQ(o.obs[ObsLayout::kLastAction], 0);
  EXPECT_EQ(env.info(0).episode_step, 1250);
}

TEST(SimEnv, HipsPitchedFarForwardFallAndTerminate) {
  std::vector<double> q = default_pose();
  for (int k : {12, 17}) q[k] = -1.45;  // HipPitch
  for (int k : {13, 18}) q[k] = 0;      // KneePitch
  for (int k : {14, 19}) q[k] = -0.6;   // AnklePitch, shins forward
  VecEnv env(nao(), TargetSet::single(q), 1, 1);
  Outputs o(1);
  env.reset(9);
  int steps = 0;
  for (; steps < 500; ++steps) {
    env.step_open_loop(nullptr, o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
    if (o.done[0]) break;
  }
  ASSERT_EQ(o.done[0], 1) << "did not fall: tilt " << env.info(0).tilt << " pitch "
                          << env.info(0).pitch << " z " << env.info(0).base_height;
  EXPECT_EQ(o.timeout[0], 0);
  EXPECT_TRUE(env.info(0).fallen);
  EXPECT_GT(std::max(std::abs(env.info(0).roll), std::abs(env.info(0).pitch)), 60 * M_PI / 180);
  EXPECT_NEAR(env.info(0).terms[kTermination], -200 * 0.012, 1e-5);
  const auto eps = env.take_episodes();
  ASSERT_EQ(eps.size(), 1u);
  EXPECT_FALSE(eps[0].timeout);
  EXPECT_NEAR(eps[0].sums[kTermination], -2.4, 1e-5);
  std::printf("hips pitched forward: fell after %d steps (%.2f s)\n", steps + 1,
              (steps + 1) * 0.012);
}

TEST(SimEnv, AStrongPushTopplesTheRobot) {
  VecEnv env(nao(), TargetSet::single(default_pose()), 1, 1);
  Outputs o(1);
  env.reset(2);
  std::vector<float> a(kActionSize, 0.0f);
  env.push(0, 0, 1.5);  // sideways
  int steps = 0;
  for (; steps < 300 && !o.done[0]; ++steps)
    env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
  EXPECT_EQ(o.done[0], 1);
  EXPECT_TRUE(env.info(0).fallen);
  EXPECT_GT(std::abs(env.info(0).roll), 60 * M_PI / 180);
}

TEST(SimEnv, LyingOnTheFloorCountsUndesiredContacts) {
  EnvOptions opt;
  opt.max_tilt = 10;  // no tilt termination: let it land
  VecEnv env(nao(), TargetSet::single(default_pose()), 1, 1, opt);
  Outputs o(1);
  env.reset(2);
  std::vector<float> a(kActionSize, 0.0f);
  env.push(0, 0, 1.5);
  int most = 0;
  float penalty = 0;
  for (int s = 0; s < 200; ++s) {
    env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
    ASSERT_EQ(o.done[0], 0);
    most = std::max(most, env.info(0).undesired_contacts);
    penalty = std::min(penalty, env.info(0).terms[kUndesiredContacts]);
  }
  EXPECT_GE(most, 1);
  EXPECT_NEAR(penalty, -1.0f * static_cast<float>(most) * 0.012f, 1e-6);
  EXPECT_GT(env.info(0).tilt, 60 * M_PI / 180);
  std::printf("lying after a 1.5 m/s push: up to %d bodies in contact above 10 N\n", most);
}

TEST(SimEnv, OpenLoopPlaybackTracksTheTarget) {
  std::vector<double> q = default_pose();
  q[0] = 0.5;  // LShoulderPitch
  q[5] = 0.8;  // RShoulderPitch
  VecEnv env(nao(), TargetSet::single(q), 1, 1);
  env.reset(4);
  Outputs o(1);
  for (int s = 0; s < 100; ++s)
    env.step_open_loop(nullptr, o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
  EXPECT_EQ(o.done[0], 0);
  float qn[kActionSize];
  env.joint_positions(0, qn);
  EXPECT_NEAR(qn[0], 0.5, 0.03);
  EXPECT_NEAR(qn[5], 0.8, 0.03);
  EXPECT_LT(env.info(0).joint_error, 0.03);
  // The action terms see a = (q_cmd - default) / 0.2.
  EXPECT_NEAR(o.obs[ObsLayout::kLastAction + 0], (0.5 - default_pose()[0]) / 0.2, 1e-4);
  // Explicit commands: the soft limits clip them.
  std::vector<float> cmd(kActionSize);
  for (int k = 0; k < kActionSize; ++k) cmd[k] = static_cast<float>(q[k]);
  cmd[0] = 5;  // beyond the limit
  for (int s = 0; s < 100; ++s)
    env.step_open_loop(cmd.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
  env.joint_positions(0, qn);
  const auto& jt = nao().joints()[nao().dof_joint(0)];
  const double soft_hi = (jt.lower + jt.upper) / 2 + (jt.upper - jt.lower) / 2 * 0.95;
  EXPECT_NEAR(qn[0], soft_hi, 0.05);
}

TEST(SimEnv, SymmetricLegsAverageThePitchJointsAndMirrorTheRollJoints) {
  std::vector<float> q(kActionSize);
  for (int k = 0; k < kActionSize; ++k) q[k] = 0.01f * static_cast<float>(k + 1);
  q[10] = 0.3f;                 // LHipYawPitch: no partner, kept
  q[11] = 0.2f, q[16] = 0.0f;   // LHipRoll, RHipRoll
  q[13] = 1.0f, q[18] = 0.2f;   // LKneePitch, RKneePitch
  q[15] = 0.05f, q[20] = 0.05f; // LAnkleRoll, RAnkleRoll: both tilted the same way
  std::vector<float> s = q;
  symmetric_legs(nao(), s.data());
  for (int k = 0; k < 10; ++k) EXPECT_EQ(s[k], q[k]) << "arm joint " << k;
  EXPECT_EQ(s[10], 0.3f);
  EXPECT_FLOAT_EQ(s[11], 0.1f);
  EXPECT_FLOAT_EQ(s[16], -0.1f);
  EXPECT_FLOAT_EQ(s[13], 0.6f);
  EXPECT_FLOAT_EQ(s[18], 0.6f);
  EXPECT_FLOAT_EQ(s[12], 0.5f * (q[12] + q[17]));
  EXPECT_FLOAT_EQ(s[14], 0.5f * (q[14] + q[19]));
  EXPECT_FLOAT_EQ(s[15], 0.0f);
  EXPECT_FLOAT_EQ(s[20], 0.0f);
  // A symmetric pose is a fixed point: applying it again changes nothing.
  std::vector<float> t = s;
  symmetric_legs(nao(), t.data());
  EXPECT_EQ(t, s);
}

// The centre of mass of `q` (torso fixed, nominal masses) ahead of the foot boxes' middle, along
// the feet (m), computed here from the MJCF the environment runs.
double com_ahead_of_feet(const std::string& mjcf, const float* q) {
  const MjModel model = MjModel::from_xml_string(mjcf, "nao.xml");
  const mjModel* m = model.get();
  MjData data(model);
  mjData* d = data.get();
  d->qpos[3] = 1;
  for (int k = 0; k < kActionSize; ++k) {
    const std::string& name = nao().joints()[nao().dof_joint(static_cast<std::size_t>(k))].name;
    d->qpos[m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, name.c_str())]] = q[k];
  }
  d->qpos[m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, "RHipYawPitch")]] = q[10];
  mj_kinematics(m, d);
  double c[3] = {0, 0, 0}, mass = 0;
  for (int b = 1; b < m->nbody; ++b) {
    mass += m->body_mass[b];
    for (int x = 0; x < 3; ++x) c[x] += m->body_mass[b] * d->xipos[3 * b + x];
  }
  double ahead = 0;
  for (const char* site : {"l_sole", "r_sole"}) {
    const int st = mj_name2id(m, mjOBJ_SITE, site);
    int box = -1;
    for (int g = 0; g < m->ngeom; ++g)
      if (m->geom_bodyid[g] == m->site_bodyid[st] && m->geom_type[g] == mjGEOM_BOX) box = g;
    EXPECT_GE(box, 0) << site;
    for (int x = 0; x < 3; ++x)
      ahead += 0.5 * (c[x] / mass - d->geom_xpos[3 * box + x]) * d->site_xmat[9 * st + 3 * x];
  }
  return ahead;
}

TEST(SimEnv, BalancedActionBaseIsSymmetricWithTheCentreOfMassOverTheFeet) {
  std::vector<double> q = default_pose();
  q[0] = 0.5;                  // LShoulderPitch
  q[10] = -0.6;                // LHipYawPitch, beyond the balanced base's +-0.1
  q[12] = -0.433096 - 0.6;     // LHipPitch: the left leg lifted forward (a kick)
  q[13] = 0.853201 + 0.5;      // LKneePitch
  q[11] = 0.15;                // LHipRoll
  EnvOptions opt;
  opt.action_base = ActionBase::kTargetBalanced;
  VecEnv env(nao(), TargetSet::single(q), 1, 1, opt);
  env.reset(4);
  float o[kActionSize];
  env.action_origin(0, o);
  for (int k = 0; k < 10; ++k) EXPECT_EQ(o[k], env.target(0)[k]) << "arm " << k;
  EXPECT_FLOAT_EQ(o[10], -0.1f);
  EXPECT_FLOAT_EQ(o[12], o[17]);
  EXPECT_FLOAT_EQ(o[13], o[18]);
  EXPECT_FLOAT_EQ(o[12], static_cast<float>(q[12] + q[17]) / 2);
  EXPECT_FLOAT_EQ(o[11], -o[16]);
  EXPECT_FLOAT_EQ(o[11], 0.075f);
  EXPECT_FLOAT_EQ(o[14], o[19]);  // both ankles turned by the same angle
  EXPECT_GT(std::abs(o[14] - static_cast<float>(q[14])), 0.01f);
  // The pose before the ankle turn has its centre of mass off the feet; after it, over them.
  std::vector<float> before(o, o + kActionSize);
  before[14] = before[19] = static_cast<float>(q[14]);
  EXPECT_GT(std::abs(com_ahead_of_feet(env.mjcf(), before.data())), 0.005);
  EXPECT_LT(std::abs(com_ahead_of_feet(env.mjcf(), o)), 1e-5);
  // Legs rolled inward after the mirroring: the hips at 0, the ankles take the roll (feet's tilt kept).
  std::vector<double> in = q;
  in[11] = -0.3;  // LHipRoll: -0.15 once symmetric
  VecEnv inward(nao(), TargetSet::single(in), 1, 1, opt);
  inward.reset(4);
  float w[kActionSize];
  inward.action_origin(0, w);
  EXPECT_EQ(w[11], 0.0f);
  EXPECT_EQ(w[16], 0.0f);
  const float ankle_roll = 0.5f * (inward.target(0)[15] - inward.target(0)[20]);
  EXPECT_FLOAT_EQ(w[15], ankle_roll - 0.15f);
  EXPECT_FLOAT_EQ(w[20], -ankle_roll + 0.15f);
  // The crouch itself moves by less than a few hundredths of a radian.
  VecEnv crouch(nao(), TargetSet::single(default_pose()), 1, 1, opt);
  crouch.reset(4);
  crouch.action_origin(0, o);
  EXPECT_LT(std::abs(o[14] - static_cast<float>(default_pose()[14])), 0.1f);
  EXPECT_LT(std::abs(com_ahead_of_feet(env.mjcf(), o)), 1e-5);
  ActionBase b{};
  ASSERT_TRUE(parse_action_base("balanced", &b));
  EXPECT_EQ(b, ActionBase::kTargetBalanced);
  EXPECT_STREQ(action_base_name(b), "balanced");
}

TEST(SimEnv, BalancedActionBaseLowPassesTheLegsAndNotTheArms) {
  EnvOptions opt;
  opt.action_base = ActionBase::kTargetBalanced;
  VecEnv env(nao(), TargetSet::single(default_pose()), 1, 1, opt);
  env.reset(4);
  Outputs o(1);
  std::vector<float> zero(kActionSize, 0.0f);
  env.step(zero.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
  float before[kActionSize], after[kActionSize];
  env.action_origin(0, before);
  // The target jumps: both knees 0.3 rad further bent, the left shoulder raised.
  std::vector<float> q(env.target(0), env.target(0) + kActionSize);
  q[13] += 0.3f, q[18] += 0.3f, q[0] = 0.5f;
  env.set_target(0, q.data());
  env.action_origin(0, after);  // looking does not advance the filter
  float again[kActionSize];
  env.action_origin(0, again);
  for (int k = 0; k < kActionSize; ++k) EXPECT_EQ(after[k], again[k]) << k;
  EXPECT_EQ(after[0], 0.5f) << "the arms follow at once";
  const double alpha = env.dt() / (0.1 + env.dt());
  // Without the filter the knee would move 0.3 (the ankles turn too, by the balance).
  EXPECT_NEAR(after[13] - before[13], alpha * 0.3, 1e-4);
  EXPECT_EQ(after[13], after[18]);
  // After 0.36 s (30 steps, three time constants and more) within 5% of the step.
  for (int s = 0; s < 30; ++s)
    env.step(zero.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
  env.action_origin(0, after);
  EXPECT_NEAR(after[13] - before[13], 0.3, 0.015);
}

TEST(SimEnv, ABundledKickFallsPlayedOpenLoopAndStandsOnTheBalancedBase) {
  const std::string clip = files::data_dir() + "/sim/clips/h3d_kick_left.npy";
  if (!fs::exists(clip)) GTEST_SKIP() << "no bundled clip " << clip;
  const auto falls = [&](ActionBase base) {
    EnvOptions opt;
    opt.target_mode = TargetMode::kSequence;
    opt.target_blend_s = 1;
    opt.action_base = base;
    VecEnv env(nao(), TargetSet::from_npy_files(nao(), {clip}), 1, 1, opt);
    env.reset(3);
    Outputs o(1);
    std::vector<float> zero(kActionSize, 0.0f);
    for (int s = 0; s < 600; ++s) {  // 7.2 s: the blend in and the 5 s clip
      env.step(zero.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
      if (env.info(0).fallen) return true;
    }
    return false;
  };
  EXPECT_TRUE(falls(ActionBase::kTarget));
  EXPECT_FALSE(falls(ActionBase::kTargetBalanced));
}

TEST(SimVecEnv, StaggeredFirstEpisodesTimeOutApartThenLastTheFullLength) {
  const auto timeouts = [&](bool stagger) {
    EnvOptions opt;
    opt.episode_seconds = 0.6;  // 50 policy steps
    opt.stagger_first_episodes = stagger;
    const std::size_t n = 8;
    VecEnv env(nao(), TargetSet::single(default_pose()), n, 1, opt);
    env.reset(5);
    Outputs o(n);
    std::vector<float> zero(n * kActionSize, 0.0f);
    std::vector<std::vector<int>> at(n);
    for (int s = 1; s <= 120; ++s) {
      env.step(zero.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
      for (std::size_t i = 0; i < n; ++i)
        if (o.timeout[i]) at[i].push_back(s);
    }
    return at;
  };
  const auto together = timeouts(false), apart = timeouts(true);
  std::set<int> first;
  for (std::size_t i = 0; i < apart.size(); ++i) {
    ASSERT_GE(together[i].size(), 2u);
    EXPECT_EQ(together[i][0], 50);
    EXPECT_EQ(together[i][1], 100);
    ASSERT_GE(apart[i].size(), 2u);
    EXPECT_GE(apart[i][0], 1);
    EXPECT_LE(apart[i][0], 50);
    EXPECT_EQ(apart[i][1] - apart[i][0], 50) << "the second episode lasts the full length";
    first.insert(apart[i][0]);
  }
  EXPECT_GE(first.size(), 5u) << "the first time-outs are spread out";
}

TEST(SimEnv, SequenceModePlaysTheClipAtItsFrameRate) {
  std::vector<float> frames(3 * kActionSize);
  for (int f = 0; f < 3; ++f)
    for (int k = 0; k < kActionSize; ++k)
      frames[f * kActionSize + k] = static_cast<float>(nao().default_pose()[k]) + (k == 2 ? 0.1f * static_cast<float>(f) : 0.0f);
  TargetSet t;
  t.add("seq", 3, frames.data(), 2.0);  // 0.5 s a frame
  EnvOptions opt;
  opt.target_mode = TargetMode::kSequence;
  VecEnv env(nao(), std::move(t), 1, 1, opt);
  Outputs o(1);
  env.reset(1, o.obs.data());
  EXPECT_FLOAT_EQ(o.obs[ObsLayout::kTargets + 2], frames[2]);
  std::vector<float> a(kActionSize, 0.0f);
  std::vector<float> seen;
  for (int s = 1; s <= 200; ++s) {
    env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
    seen.push_back(o.obs[ObsLayout::kTargets + 2]);
  }
  // Step s observes the target at t = s x 12 ms: frame 1 from 0.5 s (step 42), frame 2 from 1 s.
  EXPECT_FLOAT_EQ(seen[40], frames[2]);
  EXPECT_FLOAT_EQ(seen[41], frames[kActionSize + 2]);
  EXPECT_FLOAT_EQ(seen[83], frames[2 * kActionSize + 2]);
  EXPECT_FLOAT_EQ(seen[199], frames[2 * kActionSize + 2]);  // the last frame held
}

TEST(SimEnv, FrameModeSamplesOneFramePerEpisode) {
  VecEnv env(nao(), some_clips(), 16, 1);
  env.reset(123);
  std::set<std::pair<std::size_t, std::size_t>> drawn;
  for (std::size_t i = 0; i < env.size(); ++i) {
    const EnvParams& p = env.params(i);
    ASSERT_LT(p.clip, 3u);
    ASSERT_LT(p.frame, 5 + p.clip);
    drawn.insert({p.clip, p.frame});
  }
  EXPECT_GT(drawn.size(), 5u);
}

TEST(SimEnv, RandomizationDrawsWithinItsRanges) {
  EnvOptions opt;
  opt.randomization.enabled = true;
  VecEnv env(nao(), some_clips(), 8, 1, opt);
  env.reset(77);
  std::set<double> frictions;
  for (std::size_t i = 0; i < env.size(); ++i) {
    const EnvParams& p = env.params(i);
    EXPECT_GE(p.static_friction, 0.3);
    EXPECT_LE(p.static_friction, 1.1);
    EXPECT_GE(p.dynamic_friction, 0.2);
    EXPECT_LE(p.dynamic_friction, 0.7);
    EXPECT_GE(p.base_mass_added, 0);
    EXPECT_LE(p.base_mass_added, 0.2);
    EXPECT_LE(p.left_hand_mass_added, 0.1);
    EXPECT_LE(p.right_hand_mass_added, 0.1);
    frictions.insert(p.static_friction);
  }
  EXPECT_EQ(frictions.size(), env.size());
  // Pushes (every 4-6 s) leave the robot standing with zero actions over 7 s.
  Outputs o(env.size());
  std::vector<float> a(env.size() * kActionSize, 0.0f);
  int falls = 0;
  for (int s = 0; s < 600; ++s) {
    env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
    for (auto d : o.done) falls += d;
  }
  EXPECT_EQ(falls, 0);
}

TEST(SimVecEnv, SameSeedSameResultsOnOneAndTwoThreads) {
  EnvOptions opt;
  opt.randomization.enabled = true;
  opt.episode_seconds = 1.2;  // 100 steps: resets happen inside the run
  const std::size_t n = 5;
  auto run = [&](int threads) {
    VecEnv env(nao(), some_clips(), n, threads, opt);
    EXPECT_EQ(env.threads(), threads);
    Outputs o(n);
    std::vector<float> all;
    env.reset(2024, o.obs.data());
    all.insert(all.end(), o.obs.begin(), o.obs.end());
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(-1, 1);
    std::vector<float> a(n * kActionSize);
    for (int s = 0; s < 250; ++s) {
      for (float& v : a) v = u(rng);
      env.step(a.data(), o.obs.data(), o.rew.data(), o.done.data(), o.timeout.data());
      all.insert(all.end(), o.obs.begin(), o.obs.end());
      all.insert(all.end(), o.rew.begin(), o.rew.end());
      for (std::size_t i = 0; i < n; ++i) all.push_back(o.done[i] + 2.0f * o.timeout[i]);
    }
    EXPECT_FALSE(env.take_episodes().empty());
    return all;
  };
  const auto one = run(1), two = run(2);
  ASSERT_EQ(one.size(), two.size());
  EXPECT_EQ(std::memcmp(one.data(), two.data(), one.size() * sizeof(float)), 0);
  // Another seed differs.
  VecEnv env(nao(), some_clips(), n, 1, opt);
  std::vector<float> obs(n * kObsSize);
  env.reset(2025, obs.data());
  EXPECT_NE(std::memcmp(obs.data(), one.data(), obs.size() * sizeof(float)), 0);
}

TEST(SimVecEnv, FirstEnvIndexSelectsTheGlobalStreams) {
  // Environments 2..4 of a 5-environment run = a 3-environment run starting at index 2 (ranks).
  EnvOptions opt;
  opt.randomization.enabled = true;
  VecEnv all(nao(), some_clips(), 5, 1, opt);
  opt.first_env_index = 2;
  VecEnv part(nao(), some_clips(), 3, 1, opt);
  std::vector<float> oa(5 * kObsSize), op(3 * kObsSize);
  all.reset(99, oa.data());
  part.reset(99, op.data());
  EXPECT_EQ(std::memcmp(oa.data() + 2 * kObsSize, op.data(), op.size() * sizeof(float)), 0);
  EXPECT_EQ(all.params(3).static_friction, part.params(1).static_friction);
}

TEST(SimEnv, TargetsLoadFromNpyFiles) {
  const fs::path dir = fs::path(test::scratch_dir()) / "sim_targets";
  fs::create_directories(dir);
  std::vector<float> a(4 * kActionSize, 0.1f);
  npy::save((dir / "a.npy").string(), {4, static_cast<std::size_t>(kActionSize)}, a.data());
  npy::save((dir / "bad.npy").string(), {4, 20}, a.data());
  const TargetSet t = TargetSet::from_npy_files(nao(), {(dir / "a.npy").string()}, 30);
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t.clip(0).frames, 4u);
  EXPECT_EQ(t.clip(0).fps, 30);
  try {
    TargetSet::from_npy_files(nao(), {(dir / "bad.npy").string()});
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.npy"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("(4, 20)"), std::string::npos) << e.what();
  }
  EXPECT_THROW(VecEnv(nao(), TargetSet(), 1, 1), Error);
  EXPECT_THROW(VecEnv(nao(), TargetSet::single(default_pose()), 0, 1), Error);
}
