#pragma once
/// @file
/// @brief An immutable robot model loaded from URDF (urdfdom), with the small named description of
/// which joints are controlled (the JointMap), and collision shapes (primitives, and meshes via
/// assimp where a mesh file resolves). Kinematics (kinematics.hpp) runs on it through separate
/// workspaces.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <memory>
#include <string>
#include <vector>

namespace h3d::mapper {

/// @brief One limb of the limb specification (pipeline.md section 2), robot side.
struct LimbFrame {
  std::string name;                 ///< left_arm, right_arm, left_leg, right_leg
  std::string link;                 ///< the link whose frame gives the limb's orientation
  Eigen::Vector3d offset{0, 0, 0};  ///< m, the end point in that link's frame
  std::string urdf_link;  ///< for arms: the URDF's own hand frame (--hand-offset urdf), or ""
  Eigen::Vector3d base{0, 0, 0};  ///< m, the limb's base point in the spec frame
  double length = 1;              ///< m, normalisation length
};

/// @brief What h3dkit needs to know of a robot besides its URDF.
struct JointMap {
  std::string robot;
  std::string base_link;                 ///< the frame everything is expressed in
  Eigen::Vector3d spec_origin{0, 0, 0};  ///< m, origin of the spec frame in base_link (axes equal)
  std::vector<std::string> joints;       ///< the controlled joints, in the order of angle vectors
  std::vector<LimbFrame> limbs;          ///< left arm, right arm, left leg, right leg
  std::vector<double> default_pose;      ///< rad, one per controlled joint
  /// The joints of controller clips, in the controller's order (NAOqi's 26 for NAO); those that are
  /// not controlled take a mimicked joint's value or their controller default.
  std::vector<std::string> controller_joints;
  std::vector<double> controller_defaults;  ///< one per controller joint (0 where not given)

  /// @brief Parses a joint-map JSON file. @throws h3d::Error naming the file.
  static JointMap load(const std::string& path);
  /// @brief The bundled NAO map (data/nao/joint_map.json, or $H3D_DATA/nao/joint_map.json).
  static const JointMap& nao();
  /// @brief Arms use their URDF hand frames (urdf_link, no offset) instead of the seed's hand
  /// offset.
  JointMap with_urdf_hands() const;
};

/// @brief A collision shape in its link's frame.
struct Shape {
  enum class Kind { kSphere, kCylinder, kBox, kMesh };
  Kind kind = Kind::kSphere;
  Eigen::Vector3d size{0, 0, 0};  ///< sphere (r); cylinder (r, length), axis z; box (x, y, z); m
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  ///< X_LS: shape frame in the link frame
  std::string mesh;                                        ///< resolved mesh path (kMesh)
  std::vector<Eigen::Vector3d> vertices;  ///< mesh vertices, m, scaled, shape frame
  std::vector<Eigen::Vector3i> triangles;
};

struct Link {
  std::string name;
  int parent_joint = -1;                              ///< -1 for the root
  double mass = 0;                                    ///< kg
  Eigen::Vector3d com{0, 0, 0};                       ///< m, link frame
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();  ///< kg m^2, about the centre of mass
  std::vector<Shape> collision;
};

struct Joint {
  enum class Type { kFixed, kRevolute, kContinuous, kPrismatic };
  std::string name;
  Type type = Type::kFixed;
  int parent = -1, child = -1;                            ///< link indices
  Eigen::Matrix3d R_PJ = Eigen::Matrix3d::Identity();     ///< origin rotation, parent link frame
  Eigen::Vector3d p_PJ{0, 0, 0};                          ///< m, origin translation
  Eigen::Vector3d axis{0, 0, 1};                          ///< unit, joint frame
  double lower = 0, upper = 0, velocity = 0, effort = 0;  ///< rad (m), rad/s, N m
  int mimic = -1;                                         ///< joint index this one copies, or -1
  double multiplier = 1, offset = 0;
  int dof = -1;  ///< index in the controlled vector, or -1
  /// The joint's value as a function of the controlled vector: scale * q[value_dof] + shift
  /// (value_dof = -1: the constant shift). Mimic chains are resolved here, once, at loading.
  int value_dof = -1;
  double scale = 0, shift = 0;
  bool moves() const { return type != Type::kFixed; }
};

/// @brief Options of the loader.
struct LoadOptions {
  bool load_meshes = true;  ///< read collision meshes through assimp when their files resolve
  std::vector<std::string> package_paths;  ///< folders searched for package://NAME/... meshes
};

/// @brief Immutable after loading; share it between threads, give each its own workspace.
class RobotModel {
 public:
  /// @brief Loads a URDF file. Every controlled joint of `map` must exist and move; the coupling of
  /// mimic joints is kept (RHipYawPitch copies LHipYawPitch) and enforced only here.
  /// @throws h3d::Error naming the file: unreadable, not URDF, a joint of the map missing, ...
  static RobotModel from_urdf_file(const std::string& path, const JointMap& map,
                                   const LoadOptions& opt = {});
  static RobotModel from_urdf_string(const std::string& xml, const std::string& name,
                                     const JointMap& map, const LoadOptions& opt = {});
  /// @brief data/nao/nao.urdf with JointMap::nao().
  static const RobotModel& nao();

  std::size_t dof() const { return dof_joint_.size(); }
  const std::vector<Link>& links() const { return links_; }
  const std::vector<Joint>& joints() const { return joints_; }
  /// @brief Joints in an order where every joint comes after the joint of its parent link.
  const std::vector<int>& order() const { return order_; }
  /// @brief Joint index of controlled joint i.
  int dof_joint(std::size_t i) const { return dof_joint_[i]; }
  const JointMap& map() const { return map_; }
  int root_link() const { return root_; }
  int find_link(const std::string& name) const;
  int find_joint(const std::string& name) const;
  const Eigen::VectorXd& lower() const { return lower_; }
  const Eigen::VectorXd& upper() const { return upper_; }
  const Eigen::VectorXd& velocity_limits() const { return velocity_; }
  const Eigen::VectorXd& default_pose() const { return default_; }
  /// @brief Link index of each limb's frame (map().limbs order).
  const std::vector<int>& limb_links() const { return limb_links_; }
  /// @brief Base link index (map().base_link).
  int base_link() const { return base_; }
  const std::string& source() const { return source_; }
  /// @brief What the loader skipped (e.g. mesh files that do not resolve).
  const std::vector<std::string>& warnings() const { return warnings_; }
  /// @brief Clamps q to the limits (in place).
  void clamp(double* q) const;
  /// @brief Number of controller joints (map().controller_joints).
  std::size_t controller_size() const { return controller_.size(); }
  /// @brief The controller's joint vector for angles q: controlled joints copied, mimic joints
  /// (RHipYawPitch) from their masters, the rest at their controller defaults.
  void to_controller(const double* q, double* out) const;
  /// @brief Limits of controller joint i (the URDF's; [default, default] when the URDF lacks the
  /// joint).
  std::pair<double, double> controller_limits(std::size_t i) const;
  /// @brief Velocity limit (rad/s) of controller joint i (0 when unknown).
  double controller_velocity(std::size_t i) const;

 private:
  std::string source_;
  JointMap map_;
  std::vector<Link> links_;
  std::vector<Joint> joints_;
  std::vector<int> order_, dof_joint_, limb_links_;
  int root_ = -1, base_ = -1;
  Eigen::VectorXd lower_, upper_, velocity_, default_;
  std::vector<std::string> warnings_;
  struct ControllerJoint {
    int dof = -1;  // value = scale * q[dof] + shift, or shift when dof < 0
    double scale = 0, shift = 0, lower = 0, upper = 0, velocity = 0;
  };
  std::vector<ControllerJoint> controller_;
};

/// @brief The robot a mapper stage works with (the commands' --urdf and --hand-offset, the Python
/// module's urdf= and hand=): the bundled NAO when `urdf` is empty and `hand` is "seed" (the shared
/// instance); else the model loaded from `urdf` (default: the bundled URDF) with the seed's hand
/// point or, for hand == "urdf", the URDF's gripper frames. `owned` keeps a loaded model alive.
/// @throws h3d::Error when the file cannot be loaded or `hand` is neither "seed" nor "urdf".
const RobotModel* robot_for(const std::string& urdf, const std::string& hand,
                            std::unique_ptr<RobotModel>& owned, bool load_meshes = false);

}  // namespace h3d::mapper
