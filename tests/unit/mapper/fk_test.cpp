// The robot side of the limb specification: forward kinematics of h3dkit's NAO URDF and of the
// reference URDF against an independent composition of nao.md's joint table (written here with
// Eigen's AngleAxis, not the library's code), robot_spec at the zero pose against nao.md's
// hand-computed values, and `h3d fk`.

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "formats/npy.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::mapper;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

// The h3d program: $H3D_BIN, else the build tree's cli/h3d beside this test binary's folder (the
// ENVIRONMENT of gtest_discover_tests does not reach these tests; see the report).
std::string h3d_program() {
  if (std::getenv("H3D_BIN")) return test::h3d_bin();
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  const fs::path guess = self.parent_path().parent_path() / "cli" / "h3d";
  return !ec && fs::exists(guess) ? guess.string() : test::h3d_bin();
}

// nao.md: child link, parent link, origin (m), axis, controlled index (-1: fixed at 0).
struct Row {
  const char* child;
  const char* parent;
  Vector3d origin;
  Vector3d axis;
  int dof;
};

const double kS = std::sqrt(0.5);
const std::vector<Row>& chain() {
  static const std::vector<Row> rows = {
      {"LShoulder", "torso", {0, 0.098, 0.100}, {0, 1, 0}, 0},
      {"LBicep", "LShoulder", {0, 0, 0}, {0, 0, 1}, 1},
      {"LElbow", "LBicep", {0.105, 0.015, 0}, {1, 0, 0}, 2},
      {"LForeArm", "LElbow", {0, 0, 0}, {0, 0, 1}, 3},
      {"l_wrist", "LForeArm", {0.05595, 0, 0}, {1, 0, 0}, 4},
      {"RShoulder", "torso", {0, -0.098, 0.100}, {0, 1, 0}, 5},
      {"RBicep", "RShoulder", {0, 0, 0}, {0, 0, 1}, 6},
      {"RElbow", "RBicep", {0.105, -0.015, 0}, {1, 0, 0}, 7},
      {"RForeArm", "RElbow", {0, 0, 0}, {0, 0, 1}, 8},
      {"r_wrist", "RForeArm", {0.05595, 0, 0}, {1, 0, 0}, 9},
      {"LPelvis", "torso", {0, 0.050, -0.085}, {0, kS, -kS}, 10},
      {"LHip", "LPelvis", {0, 0, 0}, {1, 0, 0}, 11},
      {"LThigh", "LHip", {0, 0, 0}, {0, 1, 0}, 12},
      {"LTibia", "LThigh", {0, 0, -0.100}, {0, 1, 0}, 13},
      {"LAnklePitch", "LTibia", {0, 0, -0.1029}, {0, 1, 0}, 14},
      {"l_ankle", "LAnklePitch", {0, 0, 0}, {1, 0, 0}, 15},
      {"RPelvis", "torso", {0, -0.050, -0.085}, {0, kS, kS}, 10},  // mimics LHipYawPitch
      {"RHip", "RPelvis", {0, 0, 0}, {1, 0, 0}, 16},
      {"RThigh", "RHip", {0, 0, 0}, {0, 1, 0}, 17},
      {"RTibia", "RThigh", {0, 0, -0.100}, {0, 1, 0}, 18},
      {"RAnklePitch", "RTibia", {0, 0, -0.1029}, {0, 1, 0}, 19},
      {"r_ankle", "RAnklePitch", {0, 0, 0}, {1, 0, 0}, 20},
      {"Neck", "torso", {0, 0, 0.1265}, {0, 0, 1}, -1},
      {"l_gripper", "l_wrist", {0.05775, 0, -0.01231}, {1, 0, 0}, -1},
      {"r_gripper", "r_wrist", {0.05775, 0, -0.01213}, {1, 0, 0}, -1},
      // The sole frames follow the V5 URDF (45.11 mm), not nao.md's table (45.19 mm): see
      // scripts/nao_urdf.py. The normalisation length stays the seed's 248.09 mm.
      {"l_sole", "l_ankle", {0, 0, -0.04511}, {1, 0, 0}, -1},
      {"r_sole", "r_ankle", {0, 0, -0.04511}, {1, 0, 0}, -1},
  };
  return rows;
}

const double kLower[21] = {-2.08567,   -0.314159,  -2.08567,  -1.54462,  -1.82387, -2.08567,
                           -1.32645,   -2.08567,   0.0349066, -1.82387,  -1.14529, -0.379435,
                           -1.53589,   -0.0923279, -1.18944,  -0.397761, -0.79046, -1.53589,
                           -0.0923279, -1.1863,    -0.768992};
const double kUpper[21] = {2.08567,  1.32645,  2.08567,  -0.0349066, 1.82387, 2.08567,  0.314159,
                           2.08567,  1.54462,  1.82387,  0.740718,   0.79046, 0.48398,  2.11255,
                           0.922581, 0.768992, 0.379435, 0.48398,    2.11255, 0.932006, 0.397761};

struct Pose {
  Matrix3d R = Matrix3d::Identity();
  Vector3d p = Vector3d::Zero();
};

// Every link's frame in the torso frame, composing nao.md's rows in order.
std::map<std::string, Pose> independent_fk(const std::vector<double>& q) {
  std::map<std::string, Pose> X{{"torso", Pose{}}};
  for (const Row& r : chain()) {
    const Pose& P = X.at(r.parent);
    Pose C;
    C.p = P.p + P.R * r.origin;
    const double angle = r.dof >= 0 ? q[static_cast<std::size_t>(r.dof)] : 0.0;
    C.R = P.R * Eigen::AngleAxisd(angle, r.axis.normalized()).toRotationMatrix();
    X[r.child] = C;
  }
  return X;
}

std::vector<double> random_angles(std::mt19937& rng) {
  std::vector<double> q(21);
  for (std::size_t i = 0; i < 21; ++i)
    q[i] = std::uniform_real_distribution<double>(kLower[i], kUpper[i])(rng);
  return q;
}

// Compares a model's FK with the independent one on `links` at random configurations.
void expect_fk_matches(const RobotModel& m, const std::vector<std::string>& links, int trials) {
  std::mt19937 rng(11);
  FkData<double> d;
  double worst_p = 0, worst_R = 0;
  for (int k = 0; k < trials; ++k) {
    const auto q = k == 0 ? std::vector<double>(21, 0.0) : random_angles(rng);
    forward_kinematics(m, q.data(), d);
    const auto X = independent_fk(q);
    for (const std::string& name : links) {
      const int li = m.find_link(name);
      ASSERT_GE(li, 0) << name;
      const Frame<double>& F = d.X_BL[static_cast<std::size_t>(li)];
      worst_p = std::max(worst_p, (F.p - X.at(name).p).norm());
      worst_R = std::max(worst_R, (F.R - X.at(name).R).norm());
    }
  }
  EXPECT_LT(worst_p, 1e-9) << "m";
  EXPECT_LT(worst_R, 1e-9);
}

std::vector<std::string> joint_origin_links() {
  std::vector<std::string> v;
  for (const Row& r : chain())
    if (std::string(r.child).find("sole") == std::string::npos) v.push_back(r.child);
  return v;
}

std::string reference_urdf() {
  return (fs::path(test::reference_dir()) / "nao" / "naoV50_generated_urdf" / "nao.urdf").string();
}

RobotModel load_reference(const JointMap& map) {
  LoadOptions lo;
  lo.load_meshes = false;
  return RobotModel::from_urdf_file(reference_urdf(), map, lo);
}

std::vector<double> spec_at(const RobotModel& m, const std::vector<double>& q) {
  std::vector<double> s(kSpecSize);
  FkData<double> d;
  robot_spec<double>(m, q.data(), d, s.data());
  return s;
}

void expect_row(const std::vector<double>& s, int limb, const Vector3d& p, double tol = 1e-12) {
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR(s[static_cast<std::size_t>(7 * limb + i)], p[i], tol) << limb;
  const double want_q[4] = {1, 0, 0, 0};  // every limb frame is the torso's at the zero pose
  for (int i = 0; i < 4; ++i)
    EXPECT_NEAR(s[static_cast<std::size_t>(7 * limb + 3 + i)], want_q[i], 1e-12) << limb;
}

}  // namespace

// --- FK
// ---------------------------------------------------------------------------------------------

TEST(FkOwnUrdf, MatchesNaoMdAtRandomConfigurations) {
  std::vector<std::string> links = joint_origin_links();
  links.push_back("l_sole");
  links.push_back("r_sole");
  expect_fk_matches(RobotModel::nao(), links, 300);
}

TEST(FkReferenceUrdf, MatchesNaoMdAtRandomConfigurations) {
  H3D_REQUIRE_REFERENCE();
  // The reference's sole frames are 45.11 mm below the ankles (as ours), where nao.md's table says
  // 45.19 mm.
  std::vector<std::string> links = joint_origin_links();
  links.push_back("l_sole");
  links.push_back("r_sole");
  expect_fk_matches(load_reference(JointMap::nao()), links, 300);
}

TEST(FkReferenceUrdf, AgreesWithOwnUrdfOnEveryJointOrigin) {
  H3D_REQUIRE_REFERENCE();
  const RobotModel& own = RobotModel::nao();
  const RobotModel ref = load_reference(JointMap::nao());
  std::mt19937 rng(5);
  FkData<double> a, b;
  double worst = 0;
  for (int k = 0; k < 200; ++k) {
    const auto q = random_angles(rng);
    forward_kinematics(own, q.data(), a);
    forward_kinematics(ref, q.data(), b);
    for (const std::string& name : joint_origin_links()) {
      const auto& x = a.X_BL[static_cast<std::size_t>(own.find_link(name))];
      const auto& y = b.X_BL[static_cast<std::size_t>(ref.find_link(name))];
      worst = std::max(worst, (x.p - y.p).norm());
    }
  }
  EXPECT_LT(worst, 1e-9);
}

// --- robot_spec
// -----------------------------------------------------------------------------------

TEST(FkSpec, ZeroPoseIsNaoMdsHandComputedValues) {
  // nao.md: arm position (hand - shoulder base) / 219.6 = (218.7, +-15, 12.31) / 219.6 with the
  // seed's hand offset (12.31 mm above the wrist axis); legs (sole - hip base) / 248.09, the sole
  // 45.11 mm below the ankle as in the V5 URDF: (0, 0, -248.01 / 248.09).
  const auto s = spec_at(RobotModel::nao(), std::vector<double>(21, 0.0));
  expect_row(s, 0, Vector3d(218.7, 15, 12.31) / 219.6);
  expect_row(s, 1, Vector3d(218.7, -15, 12.31) / 219.6);
  expect_row(s, 2, Vector3d(0, 0, -248.01 / 248.09));
  expect_row(s, 3, Vector3d(0, 0, -248.01 / 248.09));
  // The URDF's gripper frames: 12.31 (left) and 12.13 (right) mm below the wrist axis.
  const RobotModel urdf_hands = RobotModel::from_urdf_file(
      RobotModel::nao().source(), JointMap::nao().with_urdf_hands(), LoadOptions{false, {}});
  const auto u = spec_at(urdf_hands, std::vector<double>(21, 0.0));
  expect_row(u, 0, Vector3d(218.7, 15, -12.31) / 219.6);
  expect_row(u, 1, Vector3d(218.7, -15, -12.13) / 219.6);
}

TEST(FkSpec, ReferenceZeroPoseUsesItsOwnFootHeight) {
  H3D_REQUIRE_REFERENCE();
  const auto s = spec_at(load_reference(JointMap::nao()), std::vector<double>(21, 0.0));
  expect_row(s, 0, Vector3d(218.7, 15, 12.31) / 219.6);
  expect_row(s, 2, Vector3d(0, 0, -248.01 / 248.09));
}

TEST(FkSpec, RandomConfigurationsMatchTheIndependentChain) {
  // pipeline.md section 2 on the independent frames: (end - spec origin - base) / length, and the
  // limb frame's orientation; the arms' end is the seed's hand point in the wrist frame.
  const RobotModel& m = RobotModel::nao();
  std::mt19937 rng(21);
  const Vector3d origin(0, 0, -0.085);
  struct Limb {
    const char* link;
    Vector3d offset, base;
    double length;
  };
  const Limb limbs[4] = {{"l_wrist", {0.05775, 0, 0.01231}, {0, 0.098, 0.185}, 0.2196},
                         {"r_wrist", {0.05775, 0, 0.01231}, {0, -0.098, 0.185}, 0.2196},
                         {"l_sole", {0, 0, 0}, {0, 0.050, 0}, 0.24809},
                         {"r_sole", {0, 0, 0}, {0, -0.050, 0}, 0.24809}};
  for (int k = 0; k < 200; ++k) {
    const auto q = random_angles(rng);
    const auto s = spec_at(m, q);
    const auto X = independent_fk(q);
    for (int l = 0; l < 4; ++l) {
      const Pose& F = X.at(limbs[l].link);
      const Vector3d p = (F.p + F.R * limbs[l].offset - origin - limbs[l].base) / limbs[l].length;
      for (int i = 0; i < 3; ++i) EXPECT_NEAR(s[static_cast<std::size_t>(7 * l + i)], p[i], 1e-12);
      const double* qs = s.data() + 7 * l + 3;
      EXPECT_GE(qs[0], 0);
      const Matrix3d R = Eigen::Quaterniond(qs[0], qs[1], qs[2], qs[3]).toRotationMatrix();
      EXPECT_LT((R - F.R).norm(), 1e-12);
    }
  }
}

// --- h3d fk
// ----------------------------------------------------------------------------------------

TEST(FkCli, WritesSpecsFloat64AndLinkFramesAndWarnsAboutLimits) {
  const std::string d = test::scratch_dir();
  std::mt19937 rng(4);
  const std::size_t T = 6;
  std::vector<double> q;
  for (std::size_t t = 0; t < T; ++t) {
    const auto a = t == 0 ? std::vector<double>(21, 0.0) : random_angles(rng);
    q.insert(q.end(), a.begin(), a.end());
  }
  q[0] = 0.0;
  q[3] = -0.0349066;    // LElbowRoll's upper limit: inside (0 is outside for both elbow rolls)
  q[8] = 0.0349066;     // RElbowRoll's lower limit
  q[21 * 2 + 1] = 1.5;  // LShoulderRoll beyond 1.32645: outside, warned, not clamped
  npy::save<double>(d + "/in/q.npy", {T, 21}, q.data());
  std::string log;
  const std::string cmd =
      h3d_program() + " fk " + d + "/in/q.npy -o " + d + "/out --float64 --links";
  ASSERT_EQ(test::run(cmd, &log), 0) << log;
  EXPECT_NE(log.find("1 of 126 angles outside the joint limits"), std::string::npos) << log;
  EXPECT_NE(log.find("LShoulderRoll x1"), std::string::npos) << log;
  EXPECT_NE(log.find("frame 2"), std::string::npos) << log;

  const RobotModel& m = RobotModel::nao();
  const auto spec = npy::load<float>(d + "/out/q.npy");
  ASSERT_EQ(spec.shape, (std::vector<std::size_t>{T, 4, 7}));
  const auto spec64 = npy::load<double>(d + "/out/q.npy.f64.npy");
  const auto links = npy::load<double>(d + "/out/q.npy.links.npy");
  ASSERT_EQ(links.shape, (std::vector<std::size_t>{T, m.links().size(), 4, 4}));
  std::ifstream names_in(d + "/out/q.npy.links.txt");
  std::vector<std::string> names;
  for (std::string line; std::getline(names_in, line);) names.push_back(line);
  ASSERT_EQ(names.size(), m.links().size());
  for (std::size_t t = 0; t < T; ++t) {
    const std::vector<double> qt(q.begin() + static_cast<long>(21 * t),
                                 q.begin() + static_cast<long>(21 * (t + 1)));
    const auto want = spec_at(m, qt);
    for (std::size_t i = 0; i < 28; ++i) {
      EXPECT_EQ(spec64.data[t * 28 + i], want[i]);
      EXPECT_EQ(spec.data[t * 28 + i], static_cast<float>(want[i]));
    }
    const auto X = independent_fk(qt);
    for (std::size_t l = 0; l < names.size(); ++l) {
      if (!X.count(names[l])) continue;
      const double* M = links.data.data() + (t * names.size() + l) * 16;
      const Pose& F = X.at(names[l]);
      for (int r = 0; r < 3; ++r) {
        EXPECT_NEAR(M[r * 4 + 3], F.p[r], 1e-12) << names[l];
        for (int c = 0; c < 3; ++c) EXPECT_NEAR(M[r * 4 + c], F.R(r, c), 1e-12) << names[l];
      }
      EXPECT_EQ(M[15], 1.0);
    }
  }
}

TEST(FkCli, HandOffsetUrdfAndReferenceModel) {
  const std::string d = test::scratch_dir();
  const std::vector<double> zero(2 * 21, 0.0);
  npy::save<double>(d + "/zero.npy", {2, 21}, zero.data());
  std::string log;
  ASSERT_EQ(test::run(h3d_program() + " fk -q --float64 --hand-offset urdf " + d + "/zero.npy -o " +
                          d + "/u",
                      &log),
            0)
      << log;
  const auto u = npy::load<double>(d + "/u/zero.npy.f64.npy");
  EXPECT_NEAR(u.data[2], -12.31 / 219.6, 1e-12);
  EXPECT_NEAR(u.data[7 + 2], -12.13 / 219.6, 1e-12);
  if (test::reference_dir().empty())
    GTEST_SKIP() << "../shared/reference is absent: --urdf part skipped";
  ASSERT_EQ(test::run(h3d_program() + " fk -q --float64 --urdf " + reference_urdf() + " " + d +
                          "/zero.npy -o " + d + "/r",
                      &log),
            0)
      << log;
  const auto r = npy::load<double>(d + "/r/zero.npy.f64.npy");
  EXPECT_NEAR(r.data[14 + 2], -248.01 / 248.09, 1e-12);
}

TEST(FkCli, BadInputsAndUsageErrors) {
  const std::string d = test::scratch_dir();
  const std::vector<double> v(4 * 20, 0.0);
  npy::save<double>(d + "/in/bad.npy", {4, 20}, v.data());
  std::vector<double> nan(3 * 21, 0.0);
  nan[21 + 5] = std::nan("");
  npy::save<double>(d + "/in/nan.npy", {3, 21}, nan.data());
  const std::vector<double> one(21, 0.0);
  npy::save<double>(d + "/in/one.npy", {21}, one.data());
  std::string log;
  EXPECT_EQ(test::run(h3d_program() + " fk -q " + d + "/in -o " + d + "/out", &log), 1) << log;
  EXPECT_NE(log.find("bad.npy: expected (T, 21) joint angles"), std::string::npos) << log;
  EXPECT_NE(log.find("(4, 20)"), std::string::npos) << log;
  EXPECT_NE(log.find("nan.npy: contains NaN (first at frame 1, joint RShoulderPitch)"),
            std::string::npos)
      << log;
  EXPECT_TRUE(fs::exists(d + "/out/one.npy"));
  EXPECT_FALSE(fs::exists(d + "/out/bad.npy"));
  EXPECT_EQ(test::run(h3d_program() + " fk --hand-offset left " + d + "/in -o " + d + "/o", &log),
            2);
  EXPECT_EQ(
      test::run(h3d_program() + " fk --urdf " + d + "/none.urdf " + d + "/in -o " + d + "/o", &log),
      2);
  EXPECT_NE(log.find("none.urdf"), std::string::npos) << log;
  EXPECT_EQ(test::run(h3d_program() + " fk --help", &log), 0);
  EXPECT_NE(log.find("--hand-offset"), std::string::npos);
}
