// The generated MJCF of NAO: it loads in MuJoCo 2.2.2, carries the URDF's masses, the actuators of
// nao.md, the hip coupling, the sensors and a crouch keyframe the robot holds.

#include <cmath>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "mapper/robot_model.hpp"
#include "sim/mjcf.hpp"
#include "sim/mujoco.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::sim;

namespace {

const mapper::RobotModel& nao() { return mapper::RobotModel::nao(); }

const MjModel& nao_model() {
  static const MjModel m = MjModel::from_xml_string(nao_mjcf(nao()), "nao.xml");
  return m;
}

double tilt_of(const mjData* d) {  // angle between the torso's z axis and the world's, rad
  return std::acos(std::clamp(d->xmat[9 * 1 + 8], -1.0, 1.0));
}

double yaw_of(const mjData* d) {
  const double* R = d->xmat + 9 * 1;
  return std::atan2(R[3], R[0]);
}

}  // namespace

TEST(SimMjcf, LoadsWithTheRobotsBodiesJointsAndActuators) {
  const MjModel& m = nao_model();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->nu, 23);  // 21 controlled + HeadYaw, HeadPitch
  EXPECT_EQ(m->njnt, 1 + 24);
  EXPECT_EQ(m->nq, 7 + 24);
  EXPECT_EQ(mj_name2id(m.get(), mjOBJ_BODY, "torso"), 1);
  EXPECT_EQ(m->jnt_type[0], mjJNT_FREE);
  EXPECT_DOUBLE_EQ(m->opt.timestep, 0.004);
  EXPECT_EQ(m->opt.integrator, mjINT_EULER);
  EXPECT_EQ(m->njmax, 1000);
  EXPECT_EQ(m->nconmax, 200);
  EXPECT_GE(m.id(mjOBJ_SITE, "l_sole"), 0);
  EXPECT_GE(m.id(mjOBJ_SITE, "r_gripper"), 0);
  EXPECT_GE(m.id(mjOBJ_KEY, "crouch"), 0);
  for (int j = 1; j < m->njnt; ++j) {
    EXPECT_DOUBLE_EQ(m->dof_armature[m->jnt_dofadr[j]], 0.005);
    EXPECT_DOUBLE_EQ(m->dof_damping[m->jnt_dofadr[j]], 5.0);
  }
}

TEST(SimMjcf, TotalMassIsTheUrdfs) {
  const MjModel& m = nao_model();
  double total = 0, urdf = 0;
  for (int b = 0; b < m->nbody; ++b) total += m->body_mass[b];
  for (const auto& l : nao().links()) urdf += l.mass;
  EXPECT_NEAR(total, urdf, 1e-9);
  EXPECT_NEAR(total, 5.3054, 0.03 * 5.3054);
  std::printf("total mass %.5f kg (URDF %.5f, nao.md 5.3054)\n", total, urdf);
  // Inertias about the centre of mass, as in the URDF: the torso's principal moments.
  const int torso = m.id(mjOBJ_BODY, "torso");
  EXPECT_NEAR(m->body_mass[torso], 1.04956, 1e-9);
  EXPECT_NEAR(m->body_ipos[3 * torso + 0], -0.00552327158, 1e-9);
}

TEST(SimMjcf, JointRangesAndActuatorsFollowTheModel) {
  const MjModel& m = nao_model();
  const auto& robot = nao();
  for (std::size_t i = 0; i < robot.dof(); ++i) {
    const auto& jt = robot.joints()[robot.dof_joint(i)];
    SCOPED_TRACE(jt.name);
    const int a = static_cast<int>(i);
    EXPECT_EQ(mj_id2name(m.get(), mjOBJ_ACTUATOR, a), jt.name);
    const int j = m->actuator_trnid[2 * a];
    EXPECT_EQ(mj_id2name(m.get(), mjOBJ_JOINT, j), jt.name);
    EXPECT_NEAR(m->jnt_range[2 * j], jt.lower, 1e-9);
    EXPECT_NEAR(m->jnt_range[2 * j + 1], jt.upper, 1e-9);
    const double mid = (jt.lower + jt.upper) / 2, half = (jt.upper - jt.lower) / 2 * 0.95;
    EXPECT_TRUE(m->actuator_ctrllimited[a]);
    EXPECT_NEAR(m->actuator_ctrlrange[2 * a], mid - half, 1e-9);
    EXPECT_NEAR(m->actuator_ctrlrange[2 * a + 1], mid + half, 1e-9);
    const PdGains g = nao_pd_gains(jt.name);
    EXPECT_DOUBLE_EQ(m->actuator_gainprm[mjNGAIN * a], g.kp);
    EXPECT_DOUBLE_EQ(m->actuator_biasprm[mjNBIAS * a + 1], -g.kp);
    EXPECT_TRUE(m->actuator_forcelimited[a]);
    EXPECT_DOUBLE_EQ(m->actuator_forcerange[2 * a + 1], g.max_torque);
  }
  EXPECT_EQ(nao_pd_gains("LShoulderPitch").kp, 150);
  EXPECT_EQ(nao_pd_gains("RKneePitch").max_torque, 20);
  EXPECT_EQ(nao_pd_gains("LAnkleRoll").kp, 150);
  EXPECT_EQ(nao_pd_gains("LAnkleRoll").max_torque, 20);
  EXPECT_EQ(nao_pd_gains("LHipYawPitch").max_torque, 30);
  EXPECT_STREQ(mj_id2name(m.get(), mjOBJ_ACTUATOR, 21), "HeadYaw");
  EXPECT_STREQ(mj_id2name(m.get(), mjOBJ_ACTUATOR, 22), "HeadPitch");
  EXPECT_EQ(m.id(mjOBJ_ACTUATOR, "RHipYawPitch"), -1);  // driven through the equality
}

TEST(SimMjcf, ContactsAnkleSpheresAndSensors) {
  const MjModel& m = nao_model();
  const auto ex = contact_exclusions(nao());
  EXPECT_EQ(ex.size(), 8u);
  EXPECT_EQ(m->nexclude, 8);
  // Ankle spheres capped at 45 mm; the foot box is the lowest shape.
  const int ank = m.id(mjOBJ_BODY, "LAnklePitch");
  for (int g = 0; g < m->ngeom; ++g)
    if (m->geom_bodyid[g] == ank) {
      EXPECT_LE(m->geom_size[3 * g], 0.045 + 1e-12);
    }
  for (const char* s : {"imu_acc", "imu_gyro", "imu_quat", "touch_torso", "touch_LThigh",
                        "touch_RThigh", "touch_LForeArm", "touch_RForeArm"})
    EXPECT_GE(m.id(mjOBJ_SENSOR, s), 0) << s;
  EXPECT_EQ(m->neq, 1);
}

TEST(SimMjcf, KeyframeTouchesTheFloorAndHoldsForFiveSeconds) {
  const MjModel& m = nao_model();
  MjData d(m);
  reset_to_key(m.get(), d.get(), "crouch");
  // The soles at z = 0 (the foot boxes' bottoms) at the keyframe.
  const int ls = m.id(mjOBJ_SITE, "l_sole"), rs = m.id(mjOBJ_SITE, "r_sole");
  EXPECT_NEAR(d->site_xpos[3 * ls + 2], 0, 1e-4);
  EXPECT_NEAR(d->site_xpos[3 * rs + 2], 0, 1e-4);
  const double z0 = d->qpos[2];
  EXPECT_GT(z0, 0.25);
  EXPECT_LT(z0, 0.35);
  // ctrl of the key = the default pose clipped to ctrlrange.
  const auto& robot = nao();
  for (std::size_t i = 0; i < robot.dof(); ++i) {
    const double lo = m->actuator_ctrlrange[2 * i], hi = m->actuator_ctrlrange[2 * i + 1];
    EXPECT_NEAR(d->ctrl[i], std::clamp(robot.default_pose()[i], lo, hi), 1e-9);
  }
  const int lh = m->jnt_qposadr[m.id(mjOBJ_JOINT, "LHipYawPitch")];
  const int rh = m->jnt_qposadr[m.id(mjOBJ_JOINT, "RHipYawPitch")];
  double max_tilt = 0, max_dz = 0, max_hip = 0;
  for (int s = 0; s < 1250; ++s) {  // 5 s
    mj_step(m.get(), d.get());
    max_tilt = std::max(max_tilt, tilt_of(d.get()));
    max_dz = std::max(max_dz, std::abs(d->qpos[2] - z0));
    max_hip = std::max(max_hip, std::abs(d->qpos[lh] - d->qpos[rh]));
  }
  const double drift = std::hypot(d->qpos[0], d->qpos[1]);
  std::printf("5 s crouch: max tilt %.3f deg, max |dz| %.2f mm, xy drift %.2f mm, yaw %.3f deg, "
              "hip |L-R| %.5f rad, z %.4f -> %.4f\n",
              max_tilt * 180 / M_PI, max_dz * 1000, drift * 1000, yaw_of(d.get()) * 180 / M_PI,
              max_hip, z0, d->qpos[2]);
  EXPECT_LT(max_tilt, 5 * M_PI / 180);
  EXPECT_LT(max_dz, 0.02);
  EXPECT_LT(drift, 0.01);
  EXPECT_LT(std::abs(yaw_of(d.get())), 1 * M_PI / 180);
  EXPECT_LT(max_hip, 0.01);
  EXPECT_EQ(d->warning[mjWARN_CONTACTFULL].number, 0);
  EXPECT_EQ(d->warning[mjWARN_CNSTRFULL].number, 0);
}

TEST(SimMjcf, HipEqualityHoldsWhenTheHipMoves) {
  const MjModel& m = nao_model();
  MjData d(m);
  reset_to_key(m.get(), d.get(), "crouch");
  const int lh = m->jnt_qposadr[m.id(mjOBJ_JOINT, "LHipYawPitch")];
  const int rh = m->jnt_qposadr[m.id(mjOBJ_JOINT, "RHipYawPitch")];
  d->ctrl[10] = -0.3;  // LHipYawPitch
  double max_diff = 0;
  for (int s = 0; s < 250; ++s) {
    mj_step(m.get(), d.get());
    max_diff = std::max(max_diff, std::abs(d->qpos[lh] - d->qpos[rh]));
  }
  EXPECT_NEAR(d->qpos[lh], -0.3, 0.05);
  EXPECT_LT(max_diff, 0.02);
  std::printf("hip yaw-pitch to -0.3: L %.4f R %.4f, max |L-R| %.5f\n", d->qpos[lh], d->qpos[rh],
              max_diff);
}

TEST(SimMjcf, ErrorsCarryMuJoCosText) {
  try {
    MjModel::from_xml_string("<mujoco><worldbody><geom type=\"nonsense\"/></worldbody></mujoco>",
                             "bad.xml");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), "bad.xml");
    EXPECT_NE(std::string(e.what()).find("MuJoCo"), std::string::npos) << e.what();
  }
  EXPECT_THROW(MjModel::from_xml_file("/nonexistent/x.xml"), Error);
}

TEST(SimMjcf, WritesAtomicallyAndTheFileLoads) {
  const fs::path dir = fs::path(test::scratch_dir()) / "sim_mjcf";
  fs::create_directories(dir);
  const std::string path = (dir / "nao.xml").string();
  write_nao_mjcf(path, nao());
  EXPECT_EQ(files::read_text(path), nao_mjcf(nao()));
  const MjModel m = MjModel::from_xml_file(path);
  EXPECT_EQ(m->nu, 23);
  MjModel c = m.copy();
  EXPECT_EQ(c->nbody, m->nbody);
  MjModel moved = std::move(c);
  EXPECT_FALSE(c);
  EXPECT_TRUE(moved);
}
