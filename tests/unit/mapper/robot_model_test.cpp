// The robot model: h3dkit's own NAO URDF against nao.md's facts and the reference URDF, the loader's
// errors, mimic coupling, collision primitives and meshes (assimp).

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "formats/error.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"
#include "tests/support/test_support.hpp"
#include "tests/unit/mapper/joint_maps.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::mapper;

namespace {

std::string reference_urdf() {
  return (fs::path(test::reference_dir()) / "nao" / "naoV50_generated_urdf" / "nao.urdf").string();
}

// nao.md's table: joint, parent link, child link, origin (m), axis, lower, upper, velocity, effort.
struct Fact {
  const char* joint;
  double x, y, z, ax, ay, az, lower, upper, velocity;
};
const Fact kFacts[] = {
    {"LShoulderPitch", 0, 0.098, 0.100, 0, 1, 0, -2.08567, 2.08567, 8.26797},
    {"LShoulderRoll", 0, 0, 0, 0, 0, 1, -0.314159, 1.32645, 7.19407},
    {"LElbowYaw", 0.105, 0.015, 0, 1, 0, 0, -2.08567, 2.08567, 8.26797},
    {"LElbowRoll", 0, 0, 0, 0, 0, 1, -1.54462, -0.0349066, 7.19407},
    {"LWristYaw", 0.05595, 0, 0, 1, 0, 0, -1.82387, 1.82387, 24.6229},
    {"RShoulderPitch", 0, -0.098, 0.100, 0, 1, 0, -2.08567, 2.08567, 8.26797},
    {"RShoulderRoll", 0, 0, 0, 0, 0, 1, -1.32645, 0.314159, 7.19407},
    {"RElbowYaw", 0.105, -0.015, 0, 1, 0, 0, -2.08567, 2.08567, 8.26797},
    {"RElbowRoll", 0, 0, 0, 0, 0, 1, 0.0349066, 1.54462, 7.19407},
    {"RWristYaw", 0.05595, 0, 0, 1, 0, 0, -1.82387, 1.82387, 24.6229},
    {"LHipYawPitch", 0, 0.050, -0.085, 0, M_SQRT1_2, -M_SQRT1_2, -1.14529, 0.740718, 4.16174},
    {"LHipRoll", 0, 0, 0, 1, 0, 0, -0.379435, 0.79046, 4.16174},
    {"LHipPitch", 0, 0, 0, 0, 1, 0, -1.53589, 0.48398, 6.40239},
    {"LKneePitch", 0, 0, -0.100, 0, 1, 0, -0.0923279, 2.11255, 6.40239},
    {"LAnklePitch", 0, 0, -0.1029, 0, 1, 0, -1.18944, 0.922581, 6.40239},
    {"LAnkleRoll", 0, 0, 0, 1, 0, 0, -0.397761, 0.768992, 4.16174},
    {"RHipRoll", 0, 0, 0, 1, 0, 0, -0.79046, 0.379435, 4.16174},
    {"RHipPitch", 0, 0, 0, 0, 1, 0, -1.53589, 0.48398, 6.40239},
    {"RKneePitch", 0, 0, -0.100, 0, 1, 0, -0.0923279, 2.11255, 6.40239},
    {"RAnklePitch", 0, 0, -0.1029, 0, 1, 0, -1.1863, 0.932006, 6.40239},
    {"RAnkleRoll", 0, 0, 0, 1, 0, 0, -0.768992, 0.397761, 4.16174},
};

void expect_facts(const RobotModel& m, double tol) {
  ASSERT_EQ(m.dof(), 21u);
  for (std::size_t i = 0; i < 21; ++i) {
    const Fact& f = kFacts[i];
    SCOPED_TRACE(f.joint);
    const Joint& j = m.joints()[static_cast<std::size_t>(m.dof_joint(i))];
    EXPECT_EQ(j.name, f.joint);
    EXPECT_NEAR((j.p_PJ - Eigen::Vector3d(f.x, f.y, f.z)).norm(), 0.0, tol);
    EXPECT_NEAR((j.axis - Eigen::Vector3d(f.ax, f.ay, f.az)).norm(), 0.0, 1e-6);
    EXPECT_TRUE(j.R_PJ.isIdentity(1e-12));
    EXPECT_NEAR(m.lower()[static_cast<long>(i)], f.lower, 1e-9);
    EXPECT_NEAR(m.upper()[static_cast<long>(i)], f.upper, 1e-9);
    EXPECT_NEAR(m.velocity_limits()[static_cast<long>(i)], f.velocity, 1e-9);
  }
}

std::string write(const std::string& dir, const std::string& name, const std::string& text) {
  const std::string p = (fs::path(dir) / name).string();
  std::ofstream(p) << text;
  return p;
}

// A two-joint arm; the joint map names its joints and frames.
JointMap tiny_map() {
  return testing_maps::tip_limbs_map("tiny", {"j1", "j2"});
}

const char* kTiny = R"(<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"/>
  <link name="l1"><collision><geometry>MESH</geometry></collision></link>
  <link name="tip"/>
  <link name="twin"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="2" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="tip"/>
    <origin xyz="1 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="2" effort="1"/></joint>
  <joint name="j3" type="revolute"><parent link="base"/><child link="twin"/>
    <origin xyz="0 1 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="2" effort="1"/>
    <mimic joint="j1" multiplier="-2" offset="0.1"/></joint>
</robot>)";

std::string tiny(const std::string& mesh) {
  std::string s = kTiny;
  s.replace(s.find("MESH"), 4, mesh);
  return s;
}

}  // namespace

TEST(RobotModel, OwnNaoModelHasNaoMdFacts) {
  const RobotModel& m = RobotModel::nao();
  expect_facts(m, 1e-12);
  double mass = 0;
  for (const Link& l : m.links()) {
    mass += l.mass;
    if (l.mass > 0) {
      // Inertia about the centre of mass: symmetric positive definite, triangle inequality holds.
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(l.inertia);
      EXPECT_GT(es.eigenvalues().minCoeff(), 0) << l.name;
      const auto e = es.eigenvalues();
      EXPECT_LE(e[2], e[0] + e[1] + 1e-12) << l.name;
    }
  }
  EXPECT_NEAR(mass, 5.3054, 1e-3);  // nao.md: total 5.3054 kg (V5)
  EXPECT_NEAR(m.links()[static_cast<std::size_t>(m.find_link("LThigh"))].mass, 0.38968, 1e-9);
  EXPECT_FALSE(m.links()[static_cast<std::size_t>(m.find_link("torso"))].collision.empty());
  EXPECT_TRUE(m.warnings().empty());
}

TEST(RobotModel, ReferenceUrdfLoadsWithTheSameJoints) {
  H3D_REQUIRE_REFERENCE();
  const RobotModel ref = RobotModel::from_urdf_file(reference_urdf(), JointMap::nao());
  expect_facts(ref, 1e-12);
  EXPECT_FALSE(ref.warnings().empty()) << "its meshes are absent and must be reported as skipped";
  // Masses of nao.md's arm links (V5 URDF values).
  EXPECT_NEAR(ref.links()[static_cast<std::size_t>(ref.find_link("LBicep"))].mass, 0.15777, 1e-6);
  EXPECT_NEAR(ref.links()[static_cast<std::size_t>(ref.find_link("LTibia"))].mass, 0.30142, 1e-6);
}

TEST(RobotModel, HipYawPitchIsCoupledByTheMimic) {
  const RobotModel& m = RobotModel::nao();
  const int r = m.find_joint("RHipYawPitch");
  ASSERT_GE(r, 0);
  const Joint& j = m.joints()[static_cast<std::size_t>(r)];
  EXPECT_EQ(j.dof, -1);
  EXPECT_EQ(m.joints()[static_cast<std::size_t>(m.dof_joint(static_cast<std::size_t>(j.value_dof)))].name,
            "LHipYawPitch");
  // Moving LHipYawPitch turns the right pelvis by the same angle about its own axis.
  std::vector<double> q(21, 0.0);
  q[10] = 0.4;
  FkData<double> d;
  forward_kinematics(m, q.data(), d);
  const Mat3<double> R = d.X_BL[static_cast<std::size_t>(m.find_link("RPelvis"))].R;
  EXPECT_NEAR(Eigen::AngleAxisd(R).angle(), 0.4, 1e-12);
  EXPECT_NEAR(std::fabs(Eigen::AngleAxisd(R).axis().dot(Eigen::Vector3d(0, M_SQRT1_2, M_SQRT1_2))), 1.0, 1e-12);
}

TEST(RobotModel, OwnAndReferenceFkAgreeOnTheGivenGeometry) {
  H3D_REQUIRE_REFERENCE();
  // Both models share nao.md's joints; their ankles and wrists must coincide at any angles (the sole and
  // hand frames differ: the reference's foot height is 45.11 mm, nao.md's 45.19 mm).
  const RobotModel& own = RobotModel::nao();
  const RobotModel ref = RobotModel::from_urdf_file(reference_urdf(), JointMap::nao());
  std::mt19937 rng(3);
  FkData<double> a, b;
  for (int k = 0; k < 50; ++k) {
    std::vector<double> q(21);
    for (std::size_t i = 0; i < 21; ++i)
      q[i] = std::uniform_real_distribution<double>(own.lower()[static_cast<long>(i)],
                                                    own.upper()[static_cast<long>(i)])(rng);
    forward_kinematics(own, q.data(), a);
    forward_kinematics(ref, q.data(), b);
    for (const char* link : {"l_wrist", "r_wrist", "l_ankle", "r_ankle", "LTibia", "RForeArm"}) {
      const auto& x = a.X_BL[static_cast<std::size_t>(own.find_link(link))];
      const auto& y = b.X_BL[static_cast<std::size_t>(ref.find_link(link))];
      EXPECT_LT((x.p - y.p).norm(), 1e-12) << link;
      EXPECT_LT((x.R - y.R).norm(), 1e-12) << link;
    }
  }
}

TEST(RobotModel, LoaderErrorsNameTheFile) {
  const std::string dir = test::scratch_dir();
  const JointMap& nao = JointMap::nao();
  const auto expect_error = [](const auto& fn, const std::string& part) {
    try {
      fn();
      ADD_FAILURE() << "no error, expected: " << part;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    }
  };
  expect_error([&] { RobotModel::from_urdf_file(dir + "/missing.urdf", nao); }, "missing.urdf");
  const std::string broken = write(dir, "broken.urdf", "<robot name='x'><link name='a'>");
  expect_error([&] { RobotModel::from_urdf_file(broken, nao); }, "broken.urdf: is not a URDF");
  const std::string t = write(dir, "tiny.urdf", tiny("<box size='1 1 1'/>"));
  expect_error([&] { RobotModel::from_urdf_file(t, nao); }, "has no joint LShoulderPitch");
  JointMap fixed = tiny_map();
  fixed.joints = {"j1", "j3"};
  expect_error([&] { RobotModel::from_urdf_file(t, fixed); }, "j3 of the joint map is a mimic");
  JointMap nobase = tiny_map();
  nobase.base_link = "nowhere";
  expect_error([&] { RobotModel::from_urdf_file(t, nobase); }, "no link nowhere");
  const std::string badmap = write(dir, "map.json", R"({"base_link": "base", "joints": [], "limbs": []})");
  expect_error([&] { JointMap::load(badmap); }, "map.json");
}

TEST(RobotModel, MimicChainsAndPrimitives) {
  const std::string dir = test::scratch_dir();
  const RobotModel m = RobotModel::from_urdf_file(write(dir, "tiny.urdf", tiny("<cylinder radius='0.1' length='2'/>")),
                                                  tiny_map());
  const Joint& j3 = m.joints()[static_cast<std::size_t>(m.find_joint("j3"))];
  EXPECT_EQ(j3.value_dof, 0);
  EXPECT_DOUBLE_EQ(j3.scale, -2);
  EXPECT_DOUBLE_EQ(j3.shift, 0.1);
  const Link& l1 = m.links()[static_cast<std::size_t>(m.find_link("l1"))];
  ASSERT_EQ(l1.collision.size(), 1u);
  EXPECT_EQ(l1.collision[0].kind, Shape::Kind::kCylinder);
  EXPECT_DOUBLE_EQ(l1.collision[0].size.y(), 2.0);
  const double q[2] = {0.3, -0.5};
  FkData<double> d;
  forward_kinematics(m, q, d);
  const auto& tip = d.X_BL[static_cast<std::size_t>(m.find_link("tip"))];
  EXPECT_NEAR((tip.p - Eigen::Vector3d(std::cos(0.3), std::sin(0.3), 1)).norm(), 0, 1e-15);
  const auto& twin = d.X_BL[static_cast<std::size_t>(m.find_link("twin"))];
  EXPECT_NEAR(Eigen::AngleAxisd(twin.R).angle(), std::fabs(-2 * 0.3 + 0.1), 1e-12);
}

TEST(RobotModel, CollisionMeshesLoadThroughAssimp) {
  const std::string dir = test::scratch_dir();
  fs::create_directories(fs::path(dir) / "meshes");
  write(dir, "meshes/tet.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n");
  const std::string urdf = write(dir, "m.urdf", tiny("<mesh filename='meshes/tet.obj' scale='0.5 0.5 0.5'/>"));
  const RobotModel m = RobotModel::from_urdf_file(urdf, tiny_map());
  const Link& l1 = m.links()[static_cast<std::size_t>(m.find_link("l1"))];
  ASSERT_EQ(l1.collision.size(), 1u);
  const Shape& s = l1.collision[0];
  EXPECT_EQ(s.kind, Shape::Kind::kMesh);
  EXPECT_EQ(s.triangles.size(), 4u);
  double max_coord = 0;
  for (const auto& v : s.vertices) max_coord = std::max(max_coord, v.maxCoeff());
  EXPECT_DOUBLE_EQ(max_coord, 0.5);
  // An unresolvable mesh is skipped with a warning, not an error.
  const RobotModel n =
      RobotModel::from_urdf_file(write(dir, "n.urdf", tiny("<mesh filename='package://nowhere/x.stl'/>")), tiny_map());
  EXPECT_EQ(n.warnings().size(), 1u);
}
