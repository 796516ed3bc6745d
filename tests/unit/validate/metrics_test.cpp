// Mapping-quality metrics: the NPR numbers equal mapper::npr_report's (as `h3d map` reports them),
// zero error for angles whose forward kinematics is the target, finite differences on ramps and
// parabolas, joint-limit margins, self-collision (a folded arm into the torso is found, the
// default and zero poses are clean), the hip coupling, human bone lengths and foot sliding, the
// JSON and the corpus totals.

#include <cmath>
#include <random>
#include <vector>

#include <limits>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "converters/skeleton.hpp"
#include "converters/synth.hpp"
#include "formats/error.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "validate/metrics.hpp"

using namespace h3d;
using namespace h3d::validate;

namespace {

const mapper::RobotModel& nao() {
  return mapper::RobotModel::nao();
}

std::vector<double> random_angles(std::size_t T, std::uint64_t seed) {
  const auto& m = nao();
  std::mt19937_64 rng(seed);
  std::vector<double> q(T * m.dof());
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t i = 0; i < m.dof(); ++i) {
      const Eigen::Index k = static_cast<Eigen::Index>(i);
      std::uniform_real_distribution<double> u(m.lower()[k], m.upper()[k]);
      q[t * m.dof() + i] = u(rng);
    }
  return q;
}

std::vector<double> fk_spec(const std::vector<double>& q, std::size_t T) {
  std::vector<double> s(T * 28);
  mapper::FkData<double> fk;
  for (std::size_t t = 0; t < T; ++t)
    mapper::robot_spec(nao(), q.data() + t * nao().dof(), fk, s.data() + t * 28);
  return s;
}

std::vector<double> repeat_pose(const double* q, std::size_t T) {
  std::vector<double> out;
  for (std::size_t t = 0; t < T; ++t) out.insert(out.end(), q, q + nao().dof());
  return out;
}

std::vector<double> default_pose_clip(std::size_t T) {
  return repeat_pose(nao().default_pose().data(), T);
}

ClipInput spec_clip(const std::vector<double>& q, const std::vector<double>& spec, std::size_t T) {
  ClipInput c;
  c.name = "clip";
  c.frames = T;
  c.angles = q;
  c.spec = spec;
  return c;
}

std::size_t dof_index(const std::string& name) {
  const auto& m = nao();
  for (std::size_t i = 0; i < m.dof(); ++i)
    if (m.joints()[static_cast<std::size_t>(m.dof_joint(i))].name == name) return i;
  ADD_FAILURE() << "no joint " << name;
  return 0;
}

// The synthetic body standing still for T frames.
std::vector<double> still_human(std::size_t T) {
  const std::vector<double> rest = converters::rest_pose();
  std::vector<double> j;
  for (std::size_t t = 0; t < T; ++t) j.insert(j.end(), rest.begin(), rest.end());
  return j;
}

const double kFloorDeg = 2 * std::acos(mapper::kNprQuatClamp) * 180 / mapper::kNprPi;

}  // namespace

TEST(Metrics, NprEqualsNprReportFrameByFrame) {
  const std::size_t T = 12;
  const auto q = random_angles(T, 1);
  const auto target = fk_spec(random_angles(T, 2), T);  // an unrelated target
  const ClipMetrics m = compute_clip_metrics(spec_clip(q, target, T));
  const auto lengths = mapper::limb_lengths(nao());
  mapper::FkData<double> fk;
  mapper::NprMean mean;
  ASSERT_EQ(m.npr.size(), T);
  for (std::size_t t = 0; t < T; ++t) {
    double pred[28];
    mapper::robot_spec(nao(), q.data() + t * nao().dof(), fk, pred);
    const mapper::NprReport r = mapper::npr_report(pred, target.data() + t * 28, lengths);
    mean.add(r);
    EXPECT_EQ(m.npr[t].total, r.total);
    EXPECT_EQ(m.npr[t].trans, r.trans);
    EXPECT_EQ(m.npr[t].quat, r.quat);
    for (std::size_t k = 0; k < 4; ++k) {
      EXPECT_EQ(m.npr[t].limbs[k].position, r.limbs[k].position);
      EXPECT_EQ(m.npr[t].limbs[k].position_m, r.limbs[k].position_m);
      EXPECT_EQ(m.npr[t].limbs[k].rotation_deg, r.limbs[k].rotation_deg);
    }
  }
  const mapper::NprReport mm = mean.mean();
  EXPECT_DOUBLE_EQ(m.summary.npr.total, mm.total);
  for (std::size_t k = 0; k < 4; ++k) {
    EXPECT_DOUBLE_EQ(m.summary.limbs[k].mean.position, mm.limbs[k].position);
    EXPECT_DOUBLE_EQ(m.summary.npr.limbs[k].rotation_deg, mm.limbs[k].rotation_deg);
  }
  EXPECT_GT(m.summary.npr.total, 1.0);
}

TEST(Metrics, NprOfJointsInputIsPaperSpecAsMapDoes) {
  // With joints and no spec, the target is the paper-mode spec (as `h3d map` computes it).
  std::size_t T = 0;
  const auto motions = converters::load_motions(converters::default_motion_dir());
  ASSERT_FALSE(motions.empty());
  const std::vector<double> joints = converters::synthesize(motions[0], T);
  const std::vector<double> spec = mapper::limb_spec(joints, T);
  const auto q = random_angles(T, 3);
  ClipInput a;
  a.name = "a";
  a.frames = T;
  a.angles = q;
  a.joints = joints;
  ClipInput b = spec_clip(q, spec, T);
  const ClipMetrics ma = compute_clip_metrics(a), mb = compute_clip_metrics(b);
  EXPECT_EQ(ma.summary.npr.total, mb.summary.npr.total);
  EXPECT_TRUE(ma.summary.human.available);
  EXPECT_FALSE(mb.summary.human.available);
}

TEST(Metrics, ZeroErrorWhenForwardKinematicsIsTheTarget) {
  const std::size_t T = 8;
  const auto q = random_angles(T, 4);
  const ClipMetrics m = compute_clip_metrics(spec_clip(q, fk_spec(q, T), T));
  for (std::size_t k = 0; k < 4; ++k) {
    EXPECT_LT(m.summary.limbs[k].max.position, 1e-12);
    EXPECT_LT(m.summary.limbs[k].max.position_m, 1e-12);
    EXPECT_LT(m.summary.limbs[k].max.rotation_deg, 1e-5);
    EXPECT_LT(m.summary.limbs[k].path_rms, 1e-12);
    EXPECT_LT(m.summary.limbs[k].velocity_error, 1e-9);
    EXPECT_NEAR(m.summary.limbs[k].path_length_human, m.summary.limbs[k].path_length_robot, 1e-9);
  }
  EXPECT_LT(m.summary.npr.trans, 1e-20);
  EXPECT_NEAR(m.summary.npr.quat, kFloorDeg, 1e-9);  // the seed's clamp floor only
  EXPECT_LT(m.summary.hip.common_error_mean_deg, 1e-6);
  EXPECT_LT(m.summary.hip.differential_error_mean_deg, 1e-6);
}

TEST(Metrics, RampHasKnownVelocityAndNoAcceleration) {
  const std::size_t T = 21, dof = nao().dof();
  const double fps = 20;
  std::vector<double> q(T * dof), rate(dof);
  for (std::size_t i = 0; i < dof; ++i) {
    const Eigen::Index k = static_cast<Eigen::Index>(i);
    const double mid = (nao().lower()[k] + nao().upper()[k]) / 2;
    rate[i] = (i % 2 ? -0.4 : 0.3) * (1 + 0.05 * static_cast<double>(i));  // rad/s
    for (std::size_t t = 0; t < T; ++t)
      q[t * dof + i] = mid + rate[i] * (static_cast<double>(t) - 10) / fps;
  }
  ClipInput c = spec_clip(q, fk_spec(q, T), T);
  c.fps = fps;
  const ClipMetrics m = compute_clip_metrics(c);
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t i = 0; i < dof; ++i) {
      EXPECT_NEAR(m.velocity[t * dof + i], rate[i], 1e-9);
      EXPECT_NEAR(m.acceleration[t * dof + i], 0, 1e-6);
      EXPECT_NEAR(m.jerk[t * dof + i], 0, 1e-3);
    }
  for (std::size_t i = 0; i < dof; ++i) {
    const JointSummary& j = m.summary.joints[i];
    EXPECT_NEAR(j.peak_velocity, std::fabs(rate[i]), 1e-9);
    EXPECT_NEAR(j.peak_velocity_ratio, std::fabs(rate[i]) / j.velocity_limit, 1e-9);
    EXPECT_EQ(j.over_velocity_frames, 0u);
    EXPECT_EQ(j.violation_frames, 0u);
    EXPECT_EQ(j.velocity_limit, nao().velocity_limits()[static_cast<Eigen::Index>(i)]);
  }
  EXPECT_EQ(m.summary.over_velocity_frames, 0u);
}

TEST(Metrics, ParabolaHasKnownAccelerationAndVelocityLimitExceeded) {
  // q = a t^2 / 2 on the knee: acceleration a inside the clip (central differences are exact on
  // parabolas away from the ends), velocity a t.
  const std::size_t T = 30, dof = nao().dof(), knee = dof_index("LKneePitch");
  const double fps = 20, a = 40;  // rad/s^2; velocity reaches 58 rad/s... over the 6.4 limit
  std::vector<double> q = default_pose_clip(T);
  for (std::size_t t = 0; t < T; ++t) {
    const double s = static_cast<double>(t) / fps;
    q[t * dof + knee] = 0.0 + a * s * s / 2 * 0.001;  // scaled to stay within the limits
  }
  ClipInput c = spec_clip(q, fk_spec(q, T), T);
  c.fps = fps;
  const ClipMetrics m = compute_clip_metrics(c);
  for (std::size_t t = 2; t + 2 < T; ++t) {
    const double s = static_cast<double>(t) / fps;
    EXPECT_NEAR(m.velocity[t * dof + knee], a * 0.001 * s, 1e-9);
    EXPECT_NEAR(m.acceleration[t * dof + knee], a * 0.001, 1e-6);
  }
  // A jump of 1 rad in one frame at 20 fps: 10 rad/s by central differences, over the limit.
  std::vector<double> q2 = default_pose_clip(T);
  for (std::size_t t = T / 2; t < T; ++t) q2[t * dof + knee] += 1.0;
  ClipInput c2 = spec_clip(q2, fk_spec(q2, T), T);
  const ClipMetrics m2 = compute_clip_metrics(c2);
  const JointSummary& j = m2.summary.joints[knee];
  EXPECT_NEAR(j.peak_velocity, 10.0, 1e-9);
  EXPECT_EQ(j.over_velocity_frames, 2u);  // the two frames around the jump
  EXPECT_EQ(m2.summary.over_velocity_frames, 2u);
  EXPECT_EQ(m2.summary.peak_velocity_joint, "LKneePitch");
  EXPECT_NEAR(m2.summary.peak_velocity_ratio, 10.0 / j.velocity_limit, 1e-12);
}

TEST(Metrics, JointLimitMarginsAndViolations) {
  const std::size_t T = 10, dof = nao().dof(), i = dof_index("LElbowRoll");
  std::vector<double> q = default_pose_clip(T);
  const double upper = nao().upper()[static_cast<Eigen::Index>(i)];
  q[3 * dof + i] = upper + 0.1;   // outside by 0.1
  q[4 * dof + i] = upper - 0.01;  // near
  const ClipMetrics m = compute_clip_metrics(spec_clip(q, fk_spec(q, T), T));
  const JointSummary& j = m.summary.joints[i];
  EXPECT_EQ(j.name, "LElbowRoll");
  EXPECT_NEAR(j.min_margin, -0.1, 1e-12);
  EXPECT_EQ(j.violation_frames, 1u);
  EXPECT_GE(j.near_limit_frames, 1u);
  EXPECT_EQ(m.summary.limit_violation_frames, 1u);
  EXPECT_NEAR(m.min_margin[3], -0.1, 1e-12);
  EXPECT_NEAR(j.max, upper + 0.1, 1e-12);
}

TEST(Metrics, CapsuleDistance) {
  using V = Eigen::Vector3d;
  // Parallel segments 1 m apart, radii 0.2 + 0.3.
  EXPECT_NEAR(capsule_distance(V(0, 0, 0), V(1, 0, 0), 0.2, V(0, 1, 0), V(1, 1, 0), 0.3), 0.5,
              1e-12);
  // Crossing segments: overlap of the radii.
  EXPECT_NEAR(capsule_distance(V(-1, 0, 0), V(1, 0, 0), 0.1, V(0, -1, 0.05), V(0, 1, 0.05), 0.1),
              -0.15, 1e-12);
  // Spheres (zero-length capsules).
  EXPECT_NEAR(capsule_distance(V(0, 0, 0), V(0, 0, 0), 1, V(3, 4, 0), V(3, 4, 0), 1), 3, 1e-12);
  // End to end along a line.
  EXPECT_NEAR(capsule_distance(V(0, 0, 0), V(1, 0, 0), 0, V(2, 0, 0), V(3, 0, 0), 0), 1, 1e-12);
  // Point against a segment's interior.
  EXPECT_NEAR(capsule_distance(V(0.5, 2, 0), V(0.5, 2, 0), 0, V(0, 0, 0), V(1, 0, 0), 0), 2, 1e-12);
}

TEST(Metrics, SelfCollisionModel) {
  const SelfCollision sc(nao());
  EXPECT_FALSE(sc.capsules().empty());
  // The foot box (160 x 90 x 35 mm) is 3 capsules of radius 17.5 mm.
  int foot = nao().find_link("l_ankle"), n = 0;
  for (const Capsule& c : sc.capsules())
    if (c.link == foot) {
      ++n;
      EXPECT_NEAR(c.radius, 0.0175, 1e-12);
      EXPECT_NEAR((c.b - c.a).norm(), 0.16 - 0.035, 1e-12);
    }
  EXPECT_EQ(n, 3);
  bool has_forearm_torso = false, torso_pelvis_excluded = false;
  for (const auto& p : sc.pairs()) has_forearm_torso |= p.name == "LForeArm-torso";
  for (const auto& p : sc.excluded())
    torso_pelvis_excluded |= p.name == "LPelvis-torso" && p.reason.find("adjacent") == 0;
  EXPECT_TRUE(has_forearm_torso);
  EXPECT_TRUE(torso_pelvis_excluded);
  // Nothing checked is in contact at the default or zero pose.
  mapper::FkData<double> fk;
  std::vector<double> d(sc.pairs().size());
  mapper::forward_kinematics(nao(), nao().default_pose().data(), fk);
  sc.distances(fk, d.data());
  for (std::size_t i = 0; i < d.size(); ++i) EXPECT_GE(d[i], 0.001) << sc.pairs()[i].name;
  std::vector<double> zero(nao().dof(), 0.0);
  nao().clamp(zero.data());
  mapper::forward_kinematics(nao(), zero.data(), fk);
  sc.distances(fk, d.data());
  for (std::size_t i = 0; i < d.size(); ++i) EXPECT_GE(d[i], 0.001) << sc.pairs()[i].name;
}

TEST(Metrics, ArmFoldedIntoTheTorsoCollidesDefaultPoseDoesNot) {
  const std::size_t T = 6, dof = nao().dof();
  std::vector<double> q = default_pose_clip(T);
  {
    const ClipMetrics m = compute_clip_metrics(spec_clip(q, fk_spec(q, T), T));
    EXPECT_TRUE(m.summary.collision.checked);
    EXPECT_GT(m.summary.collision.pairs_checked, 10u);
    EXPECT_EQ(m.summary.collision.frames_affected, 0u);
    EXPECT_TRUE(m.summary.collision.pairs.empty());
    EXPECT_FALSE(m.summary.collision.excluded.empty());
  }
  // Frames 2..3: the left arm forward and folded across the chest.
  for (std::size_t t = 2; t < 4; ++t) {
    q[t * dof + dof_index("LShoulderPitch")] = 0.3;
    q[t * dof + dof_index("LShoulderRoll")] = -0.3;
    q[t * dof + dof_index("LElbowYaw")] = 0;
    q[t * dof + dof_index("LElbowRoll")] = -1.54;
  }
  const ClipMetrics m = compute_clip_metrics(spec_clip(q, fk_spec(q, T), T));
  const CollisionSummary& c = m.summary.collision;
  EXPECT_EQ(c.frames_affected, 2u);
  ASSERT_FALSE(c.pairs.empty());
  bool found = false;
  for (const ContactPair& p : c.pairs)
    if (p.name == "LForeArm-torso") {
      found = true;
      EXPECT_EQ(p.frames, 2u);
      EXPECT_EQ(p.first_frame, 2u);
      EXPECT_GT(p.max_depth, 0.005);
    }
  EXPECT_TRUE(found);
  EXPECT_EQ(m.contacts[0], 0);
  EXPECT_GT(m.contacts[2], 0);
  EXPECT_GT(m.penetration[2], 0.005);
  EXPECT_DOUBLE_EQ(c.max_depth, c.pairs[0].max_depth);
  ASSERT_FALSE(m.contact_pairs[2].empty());
  // A tolerance deeper than the contact hides it.
  MetricsOptions o;
  o.collision_tolerance_m = 1.0;
  EXPECT_EQ(
      compute_clip_metrics(spec_clip(q, fk_spec(q, T), T), o).summary.collision.frames_affected,
      0u);
  o.collisions = false;
  EXPECT_FALSE(compute_clip_metrics(spec_clip(q, fk_spec(q, T), T), o).summary.collision.checked);
}

TEST(Metrics, HipCouplingCommonHeadingIsOutOfReach) {
  // A target whose both feet turn by +20 degrees (a common heading): the coupled HipYawPitch
  // cannot turn both feet the same way; the human's common heading is 20 degrees.
  const std::size_t T = 4;
  const auto q = default_pose_clip(T);
  std::vector<double> target = fk_spec(q, T);
  const Eigen::Quaterniond turn(
      Eigen::AngleAxisd(20 * mapper::kNprPi / 180, Eigen::Vector3d::UnitZ()));
  for (std::size_t t = 0; t < T; ++t)
    for (int k = 2; k < 4; ++k) {
      double* r = target.data() + t * 28 + 7 * k + 3;
      const Eigen::Quaterniond o(r[0], r[1], r[2], r[3]);
      const Eigen::Quaterniond n = turn * o;
      r[0] = n.w(), r[1] = n.x(), r[2] = n.y(), r[3] = n.z();
    }
  const ClipMetrics m = compute_clip_metrics(spec_clip(q, target, T));
  EXPECT_NEAR(m.summary.hip.human_common_mean_deg, 20, 1e-6);
  EXPECT_NEAR(m.summary.hip.human_common_max_deg, 20, 1e-6);
  EXPECT_NEAR(m.summary.hip.robot_common_mean_deg, 0, 1e-6);
  EXPECT_NEAR(m.summary.hip.common_error_mean_deg, 20, 1e-6);
  EXPECT_NEAR(m.summary.hip.differential_error_mean_deg, 0, 1e-6);
  EXPECT_NEAR(m.human_common_yaw_deg[1], 20, 1e-6);
  // The robot's own opposite turn (HipYawPitch) is a differential heading, not a common one.
  std::vector<double> q2 = q;
  for (std::size_t t = 0; t < T; ++t) q2[t * nao().dof() + dof_index("LHipYawPitch")] = -0.4;
  const ClipMetrics m2 = compute_clip_metrics(spec_clip(q2, fk_spec(q2, T), T));
  EXPECT_LT(m2.summary.hip.robot_common_mean_deg, 1e-6);
  EXPECT_NEAR(m2.summary.hip.hip_yaw_pitch_min, -0.4, 1e-12);
}

TEST(Metrics, StillHumanHasNoFootSlidingAndConstantBones) {
  const std::size_t T = 15;
  ClipInput c;
  c.name = "still";
  c.frames = T;
  c.angles = default_pose_clip(T);
  c.joints = still_human(T);
  const ClipMetrics m = compute_clip_metrics(c);
  const HumanSummary& h = m.summary.human;
  ASSERT_TRUE(h.available);
  ASSERT_EQ(h.bones.size(), 21u);
  for (std::size_t f = 0; f < 2; ++f) {
    EXPECT_EQ(h.feet[f].contact_frames, T);  // standing: both feet on the floor throughout
    EXPECT_EQ(h.feet[f].mean_speed, 0);
    EXPECT_EQ(h.feet[f].max_speed, 0);
    EXPECT_EQ(h.feet[f].distance, 0);
  }
  EXPECT_LT(h.max_cv, 1e-12);
  for (const BoneSummary& b : h.bones)
    EXPECT_NEAR(b.ratio, 1, 1e-5) << b.name;  // the target skeleton
  for (double d : m.bone_deviation) EXPECT_LT(d, 1e-12);
}

TEST(Metrics, GlidingHumanSlidesAtItsSpeed) {
  // The whole body moved along +x at 0.5 m/s: both feet slide at 0.5 m/s; lifted 0.2 m they
  // are off the floor and do not count.
  const std::size_t T = 20;
  const double fps = 20, v = 0.5;
  std::vector<double> j = still_human(T);
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t k = 0; k < 22; ++k) j[(t * 22 + k) * 3] += v * static_cast<double>(t) / fps;
  ClipInput c;
  c.name = "glide";
  c.frames = T;
  c.angles = default_pose_clip(T);
  c.joints = j;
  const ClipMetrics m = compute_clip_metrics(c);
  for (std::size_t f = 0; f < 2; ++f) {
    EXPECT_EQ(m.summary.human.feet[f].contact_frames, T);
    EXPECT_NEAR(m.summary.human.feet[f].mean_speed, v, 1e-9);
    EXPECT_NEAR(m.summary.human.feet[f].distance, v * static_cast<double>(T) / fps, 1e-9);
  }
  // Left foot (ankle 7, toe 10) lifted in the second half.
  for (std::size_t t = T / 2; t < T; ++t)
    for (std::size_t k : {7, 10}) j[(t * 22 + k) * 3 + 1] += 0.2;
  c.joints = j;
  const ClipMetrics m2 = compute_clip_metrics(c);
  EXPECT_EQ(m2.summary.human.feet[0].contact_frames, T / 2);
  EXPECT_EQ(m2.summary.human.feet[1].contact_frames, T);
  EXPECT_EQ(m2.foot_contact[2 * (T - 1)], 0);
  // Bones stretched: the left shin (ankle 7) changes length, so its CV is > 0.
  EXPECT_GT(m2.summary.human.max_cv, 0.01);
  EXPECT_EQ(m2.summary.human.max_cv_bone.find("left"), 0u);
}

TEST(Metrics, BadInputThrowsNamingTheClip) {
  const std::size_t T = 3;
  const auto q = default_pose_clip(T);
  ClipInput c = spec_clip(q, fk_spec(q, T), T);
  c.name = "broken";
  ClipInput bad = c;
  bad.angles.pop_back();
  EXPECT_THROW(compute_clip_metrics(bad), Error);
  bad = c;
  bad.angles[1] = NAN;
  try {
    compute_clip_metrics(bad);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("broken"), std::string::npos);
  }
  bad = c;
  bad.spec.clear();
  EXPECT_THROW(compute_clip_metrics(bad), Error);  // neither a spec nor joints
  bad = c;
  bad.joints.assign(10, 0.0);
  EXPECT_THROW(compute_clip_metrics(bad), Error);
  bad = c;
  bad.frames = 0;
  bad.angles.clear();
  bad.spec.clear();
  EXPECT_THROW(compute_clip_metrics(bad), Error);
  bad = c;
  bad.fps = 0;
  EXPECT_THROW(compute_clip_metrics(bad), Error);
}

TEST(Metrics, OneFrameClip) {
  const auto q = random_angles(1, 9);
  const ClipMetrics m = compute_clip_metrics(spec_clip(q, fk_spec(q, 1), 1));
  EXPECT_EQ(m.summary.frames, 1u);
  for (double v : m.velocity) EXPECT_EQ(v, 0);
}

TEST(Metrics, JsonHoldsSummaryAndSeries) {
  const std::size_t T = 7;
  ClipInput c;
  c.name = "j";
  c.frames = T;
  c.angles = default_pose_clip(T);
  c.joints = still_human(T);
  const ClipMetrics m = compute_clip_metrics(c);
  const auto j = nlohmann::json::parse(m.to_json());
  EXPECT_EQ(j["summary"]["name"], "j");
  EXPECT_EQ(j["summary"]["frames"], T);
  EXPECT_DOUBLE_EQ(j["summary"]["npr"]["total"].get<double>(), m.summary.npr.total);
  EXPECT_DOUBLE_EQ(j["summary"]["npr"]["limbs"]["right_leg"]["rotation_deg"].get<double>(),
                   m.summary.npr.limbs[3].rotation_deg);
  EXPECT_EQ(j["summary"]["joints"].size(), nao().dof());
  EXPECT_EQ(j["per_frame"]["angles"].size(), T);
  EXPECT_EQ(j["per_frame"]["angles"][0].size(), nao().dof());
  EXPECT_EQ(j["per_frame"]["position_error"].size(), T);
  EXPECT_EQ(j["per_frame"]["foot_sliding_speed"].size(), T);
  EXPECT_EQ(j["summary"]["human"]["bones"].size(), 21u);
  const auto k = nlohmann::json::parse(m.to_json(false));
  EXPECT_FALSE(k.contains("per_frame"));
  // The text is nlohmann's own of the same tree, compact, and the summary's text (for the corpus
  // file) the indented one, also with a name full of spaces, quotes, escapes and colons.
  for (const char* name : {"j", "a \"b\": c\\ d\n e, [f] {g}"}) {
    c.name = name;
    const ClipMetrics n = compute_clip_metrics(c);
    std::string text;
    const std::string compact = n.to_json(false, &text);
    const auto parsed = nlohmann::ordered_json::parse(compact);
    EXPECT_EQ(parsed["summary"]["name"], name);
    EXPECT_EQ(compact, parsed.dump() + "\n");
    EXPECT_EQ(text, parsed["summary"].dump(1));
  }
  // Every kind of entry: contact pairs, warnings (one needing escapes), an empty list, a value
  // that is not finite (null), integral doubles; no human joints.
  ClipMetrics n = m;
  n.summary.collision.pairs.resize(2);
  n.summary.collision.pairs[0].name = "LForeArm-LThigh";
  n.summary.collision.pairs[0].frames = 3;
  n.summary.collision.pairs[1].max_depth = 0.25;
  n.summary.collision.excluded.clear();
  n.summary.warnings = {"plain", "tab\there \"quoted\" \\ \u00e9"};
  n.summary.npr_max = std::numeric_limits<double>::quiet_NaN();
  n.summary.fps = 30;
  n.summary.human.available = false;
  std::string text;
  const std::string compact = n.to_json(false, &text);
  const auto parsed = nlohmann::ordered_json::parse(compact);
  EXPECT_EQ(compact, parsed.dump() + "\n");
  EXPECT_EQ(text, parsed["summary"].dump(1));
  EXPECT_TRUE(parsed["summary"]["npr_max"].is_null());
  EXPECT_EQ(parsed["summary"]["self_collision"]["pairs"][0]["pair"], "LForeArm-LThigh");
  EXPECT_EQ(parsed["summary"]["self_collision"]["excluded"].size(), 0u);
  EXPECT_EQ(parsed["summary"]["warnings"][1], "tab\there \"quoted\" \\ \u00e9");
  EXPECT_FALSE(parsed["summary"]["human"].contains("bones"));
  EXPECT_NE(text.find("\"fps\": 30.0"), std::string::npos);
}

TEST(Metrics, CorpusTotalsAreFrameWeightedAndWorstFirst) {
  std::vector<ClipEntry> entries;
  for (std::uint64_t seed : {11, 12}) {
    const std::size_t T = seed == 11 ? 4 : 12;
    const auto q = random_angles(T, seed);
    ClipInput c = spec_clip(q, fk_spec(random_angles(T, seed + 100), T), T);
    c.name = "clip" + std::to_string(seed);
    const ClipMetrics m = compute_clip_metrics(c);
    ClipEntry e;
    e.name = c.name;
    e.ok = true;
    e.summary = m.summary;
    entries.push_back(e);
  }
  entries.push_back(failed_entry("broken", "broken.npy: truncated data"));
  const CorpusMetrics c = CorpusMetrics::from(entries);
  EXPECT_EQ(c.clips, 3u);
  EXPECT_EQ(c.ok, 2u);
  EXPECT_EQ(c.failed, 1u);
  EXPECT_EQ(c.frames, 16u);
  const double expect = (4 * entries[0].summary.npr.total + 12 * entries[1].summary.npr.total) / 16;
  EXPECT_NEAR(c.npr.total, expect, 1e-12);
  const auto order = worst_first(entries);
  EXPECT_EQ(order[0], 2u);  // the failed clip first
  EXPECT_GE(entries[order[1]].summary.npr.total, entries[order[2]].summary.npr.total);
  const auto j = nlohmann::json::parse(corpus_json(entries, c));
  EXPECT_EQ(j["clips"].size(), 3u);
  EXPECT_EQ(j["clips"][0]["status"], "failed");
  EXPECT_EQ(j["clips"][0]["error"], "broken.npy: truncated data");
  EXPECT_EQ(j["corpus"]["failed"], 1);
  EXPECT_DOUBLE_EQ(j["corpus"]["npr"]["total"].get<double>(), c.npr.total);
}

// metrics.json is put together from each clip's summary text (made in the workers): it is the text
// nlohmann's dump(1) gives for its own content (parsed and dumped again: the same bytes), and that
// content is each clip's summary followed by status, page and report warnings, worst first; with
// and without the workers' texts, with odd characters, and for no clips at all.
TEST(Metrics, CorpusJsonIsNlohmannsTextOfTheClipsSummaries) {
  std::vector<ClipEntry> entries;
  for (std::uint64_t seed : {21, 22, 23}) {
    const std::size_t T = 3 + seed % 5;
    const auto q = random_angles(T, seed);
    ClipInput c = spec_clip(q, fk_spec(random_angles(T, seed + 7), T), T);
    c.name = "clip \"" + std::to_string(seed) + "\"\n\\x";
    const ClipMetrics m = compute_clip_metrics(c);
    ClipEntry e;
    e.name = c.name;
    e.ok = true;
    e.summary = m.summary;
    e.page = "clips/c" + std::to_string(seed) + "/index.html";
    if (seed != 22) e.summary_text = summary_json(m.summary);  // the worker's text, or none
    if (seed == 23) e.warnings = {"first \"warning\"", "second\twarning"};
    entries.push_back(e);
  }
  ClipEntry bad = failed_entry("broken\u00e9", "broken.npy: truncated \"data\"\n");
  bad.page = "clips/broken/index.html";
  bad.warnings = {"w"};
  entries.push_back(bad);
  const CorpusMetrics c = CorpusMetrics::from(entries);
  const std::string text = corpus_json(entries, c);
  const auto j = nlohmann::ordered_json::parse(text);
  EXPECT_EQ(j.dump(1) + "\n", text);
  const auto order = worst_first(entries);
  ASSERT_EQ(j["clips"].size(), entries.size());
  for (std::size_t n = 0; n < order.size(); ++n) {
    const ClipEntry& e = entries[order[n]];
    nlohmann::ordered_json want;
    if (e.ok) {
      want = nlohmann::ordered_json::parse(summary_json(e.summary));
      want["status"] = "ok";
    } else {
      want["name"] = e.name;
      want["status"] = "failed";
      want["error"] = e.error;
    }
    want["page"] = e.page;
    if (!e.warnings.empty()) want["report_warnings"] = e.warnings;
    EXPECT_EQ(j["clips"][n].dump(), want.dump()) << n;
  }
  EXPECT_EQ(j["corpus"].dump(), nlohmann::ordered_json::parse(c.to_json()).dump());
  const std::string none = corpus_json({}, CorpusMetrics::from({}));
  const auto k = nlohmann::ordered_json::parse(none);
  EXPECT_EQ(k.dump(1) + "\n", none);
  EXPECT_TRUE(k["clips"].is_array() && k["clips"].empty());
}

// The summary text made with a clip's metrics.json is summary_json()'s, and a self-collision
// checker shared by many clips (MetricsOptions::collision) measures what one built per clip does.
TEST(Metrics, SharedSummaryTextAndCollisionCheckerGiveTheSameResults) {
  const std::size_t T = 9;
  const auto q = random_angles(T, 31);
  ClipInput c = spec_clip(q, fk_spec(random_angles(T, 32), T), T);
  c.name = "shared";
  const ClipMetrics own = compute_clip_metrics(c);
  MetricsOptions mo;
  const SelfCollision shared(nao(), mo.collision_exclude_m);
  mo.model = &nao();
  mo.collision = &shared;
  const ClipMetrics with = compute_clip_metrics(c, mo);
  std::string text;
  EXPECT_EQ(with.to_json(true, &text), own.to_json(true));
  EXPECT_EQ(text, summary_json(own.summary));
  EXPECT_EQ(with.contacts, own.contacts);
  EXPECT_EQ(with.penetration, own.penetration);
}
