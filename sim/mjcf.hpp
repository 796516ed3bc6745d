#pragma once
/// @file
/// @brief The MuJoCo model (MJCF) of a robot, generated from the project's RobotModel (the URDF and
/// its joint map), never written by hand. For NAO it follows docs: mujoco.md (facts measured in
/// MuJoCo 2.2.2) and nao.md (actuators of the seed's simulator).
///
/// What the generated model holds:
/// - a floor plane and the root link (NAO's torso) on a free joint named "root";
/// - every link with a moving joint as a body with its inertial (mass, centre of mass, full inertia
///   about the centre of mass, as in the URDF); links on fixed joints without mass or shapes (NAO's
///   soles and grippers) become sites of their parent ("l_sole", "r_gripper", ...), others become
///   welded bodies;
/// - the collision primitives as geoms (sphere, cylinder, box; meshes are left out). The ankle-pitch
///   spheres (r 50 mm, centre 45.11 mm above the sole) get a radius of at most
///   MjcfOptions::ankle_sphere_radius (45 mm) so that the robot stands on its foot boxes, not on
///   the spheres (mujoco.md);
/// - self-collision on, with `<contact><exclude>` for: the 8 pairs of mujoco.md that overlap at the
///   crouch pose (torso-Head, torso-LThigh, torso-RThigh, LPelvis-LThigh, RPelvis-RThigh,
///   LTibia-l_ankle, RTibia-r_ankle, LThigh-RThigh) and every pair of bodies two apart through a
///   body without shapes (for NAO: torso-Head through Neck, LPelvis-LThigh / RPelvis-RThigh through
///   LHip / RHip, all already among the 8). MuJoCo itself skips parent-child pairs;
/// - joint ranges = the URDF limits; joint damping = Kd (5) and armature 0.005 on every joint (the
///   armature is a choice, nao.md gives none: mujoco.md measured that without it the flat feet buzz
///   and the robot yaws);
/// - `<position>` actuators, ctrl = joint target (rad), kp and forcerange of nao.md's table
///   (nao_pd_gains()), ctrlrange = the middle 95% of the joint range (the seed's soft limits 0.95).
///   MuJoCo 2.2.2's `<position>` has no kv: the derivative part is the joint damping, which the
///   default Euler integrator treats implicitly (stable at 4 ms). Caveat: forcerange clips the kp
///   part only. Actuators 0..20 drive the controlled joints in the joint map's order
///   (model.dof_joint(i)); then the moving joints that are neither controlled nor mimic joints are
///   held by actuators too (NAO: HeadYaw 21, HeadPitch 22, kept at 0 by the environment). NAO's
///   URDF has no hand joints (the hands are part of l_wrist / r_wrist), so there is nothing to fix;
/// - mimic joints (RHipYawPitch = LHipYawPitch) as `<equality><joint>` with only the master driven;
/// - touch sensors "touch_BODY" on box sites covering the shapes of torso, LThigh, RThigh and the
///   forearms LForeArm / RForeArm (NAO's l_wrist / r_wrist have no shapes: the forearm cylinder and
///   sphere cover wrist and hand); an IMU site "imu" at the torso origin with sensors "imu_acc"
///   (accelerometer), "imu_gyro" (gyro) and "imu_quat" (framequat);
/// - a keyframe "crouch": the default pose (model.default_pose(), mimic joints following their
///   masters, other joints 0, ctrl = the pose clipped to ctrlrange), the torso level and at the
///   height where the lowest point of the shapes touches the floor (forward kinematics);
/// - timestep 0.004 s, Euler, `<compiler angle="radian" autolimits="true"/>`, njmax 1000 and
///   nconmax 200 (mujoco.md).

#include <string>
#include <vector>

#include "mapper/robot_model.hpp"

namespace h3d::sim {

/// @brief Options of nao_mjcf(). The defaults are the project's NAO simulation.
struct MjcfOptions {
  double timestep = 0.004;        ///< s
  double armature = 0.005;        ///< kg m^2 on every joint (a choice, see the file's doc)
  double damping = 5;             ///< N m s/rad on every joint: the Kd of nao.md
  double soft_limit = 0.95;       ///< ctrlrange = this middle fraction of each joint's range
  double ankle_sphere_radius = 0.045;  ///< m, upper bound of the ankle-pitch spheres' radius
  double friction = 1.0;          ///< sliding friction of every geom (floor included)
  double base_clearance = 0;      ///< m between the floor and the lowest shape at the keyframe
  int njmax = 1000, nconmax = 200;
  bool floor = true;               ///< a floor plane at z = 0
  bool self_collision = true;      ///< false: robot geoms collide with the floor only
  bool hold_uncontrolled = true;   ///< actuators on the joints that are not controlled (head)
  bool exclude_overlaps = true;    ///< the 8 pairs of mujoco.md and the two-apart pairs
};

/// @brief Proportional gain and torque limit of a joint's actuator (nao.md's table).
struct PdGains {
  double kp = 150;        ///< N m/rad
  double max_torque = 10;  ///< N m
};

/// @brief nao.md's actuator table by joint name: head and arms 150 / 10, leg pitch (HipPitch,
/// KneePitch, AnklePitch) 200 / 20, leg roll (HipRoll, AnkleRoll) 150 / 20, HipYawPitch 200 / 30.
/// Kd is 5 for every group (MjcfOptions::damping).
PdGains nao_pd_gains(const std::string& joint);

/// @brief The pairs of bodies whose contacts the model excludes, in the order written.
std::vector<std::pair<std::string, std::string>> contact_exclusions(
    const mapper::RobotModel& model, const MjcfOptions& opt = {});

/// @brief The torso height (m) of the keyframe: the root link level, the controlled joints at
/// `q` (model.dof() values; mimic joints follow), the others at 0, and the lowest point of the
/// collision shapes (ankle spheres as capped) at z = opt.base_clearance. Forward kinematics.
double base_height(const mapper::RobotModel& model, const double* q, const MjcfOptions& opt = {});

/// @brief The MJCF text of `model` (see the file's doc for what it holds).
/// @throws h3d::Error when a moving link has no mass or a joint type is not supported.
std::string nao_mjcf(const mapper::RobotModel& model, const MjcfOptions& opt = {});

/// @brief nao_mjcf() written to `path` atomically (formats/files.hpp). @throws h3d::Error.
void write_nao_mjcf(const std::string& path, const mapper::RobotModel& model,
                    const MjcfOptions& opt = {});

}  // namespace h3d::sim
