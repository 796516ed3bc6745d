// The human limb specification (mapper/limb_spec.hpp): conformance of paper mode with the seed's
// files, one test per weakness of paper mode (each shows the property failing in paper mode and
// holding in the modes that fix it), heading mode's guarantees (invariance to the heading, paper
// mode where paper mode is right), robust mode's own, the building blocks, and `h3d spec`.

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "converters/motion_ops.hpp"
#include "converters/skeleton.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::mapper;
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

constexpr double kPi = 3.14159265358979323846;

// --- helpers
// ---------------------------------------------------------------------------------------

std::string ref(const std::string& rel) {
  return (fs::path(test::reference_dir()) / rel).string();
}

std::vector<double> load(const std::string& path, std::vector<std::size_t>* shape = nullptr) {
  const auto a = npy::load<double>(path);
  if (shape) *shape = a.shape;
  return a.data;
}

SpecOptions mode(SpecMode m) {
  SpecOptions o;
  o.mode = m;
  return o;
}

// Max difference between two (T,4,7) specs, each quaternion compared up to its sign.
double spec_diff(const std::vector<double>& a, const std::vector<double>& b) {
  EXPECT_EQ(a.size(), b.size());
  double worst = 0;
  for (std::size_t r = 0; r + 7 <= std::min(a.size(), b.size()); r += 7) {
    for (int i = 0; i < 3; ++i) worst = std::max(worst, std::fabs(a[r + i] - b[r + i]));
    double plus = 0, minus = 0;
    for (int i = 3; i < 7; ++i) {
      plus = std::max(plus, std::fabs(a[r + i] - b[r + i]));
      minus = std::max(minus, std::fabs(a[r + i] + b[r + i]));
    }
    worst = std::max(worst, std::min(plus, minus));
  }
  return worst;
}

Eigen::Quaterniond quat(const std::vector<double>& spec, std::size_t t, int limb) {
  const double* q = spec.data() + (t * 4 + static_cast<std::size_t>(limb)) * 7 + 3;
  return {q[0], q[1], q[2], q[3]};
}

Vector3d pos(const std::vector<double>& spec, std::size_t t, int limb) {
  const double* p = spec.data() + (t * 4 + static_cast<std::size_t>(limb)) * 7;
  return {p[0], p[1], p[2]};
}

enum Limb { kLArm = 0, kRArm = 1, kLLeg = 2, kRLeg = 3 };

// A synthetic body in HumanML3D's world frame (Y up, facing +Z, left = +X): standing, arms
// hanging, feet flat with the ankle -> foot vector at the rest pitch robust mode assumes.
struct Pose {
  std::vector<Vector3d> J = std::vector<Vector3d>(22);

  Pose() {
    const double rest = SpecOptions{}.foot_rest_pitch;
    J[0] = {0, 0.95, 0};
    J[3] = {0, 1.05, 0};
    J[6] = {0, 1.18, 0};
    J[9] = {0, 1.25, 0};
    J[12] = {0, 1.45, 0};
    J[15] = {0, 1.55, 0.03};
    for (int s : {1, -1}) {
      const bool left = s > 0;
      J[left ? 1 : 2] = {0.06 * s, 0.87, 0};
      J[left ? 4 : 5] = {0.06 * s, 0.48, 0};
      J[left ? 7 : 8] = {0.06 * s, 0.07, 0};
      J[left ? 10 : 11] = J[left ? 7 : 8] + 0.14 * Vector3d(0, -std::sin(rest), std::cos(rest));
      J[left ? 13 : 14] = {0.07 * s, 1.38, 0};
      J[left ? 16 : 17] = {0.18 * s, 1.40, 0};
    }
    arm(true, {0, -1, 0}, {0, -1, 0});
    arm(false, {0, -1, 0}, {0, -1, 0});
  }
  // Points an arm: upper and lower directions in HumanML3D axes, segment lengths in m.
  Pose& arm(bool left, Vector3d upper, Vector3d lower, double l1 = 0.26, double l2 = 0.26) {
    const int s = left ? 16 : 17, e = left ? 18 : 19, w = left ? 20 : 21;
    J[e] = J[s] + l1 * upper.normalized();
    J[w] = J[e] + l2 * lower.normalized();
    return *this;
  }
  // Turns the body by `angle` about the axis through the root.
  Pose& rotate(const Vector3d& axis, double angle) {
    const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
    const Vector3d c = J[0];
    for (auto& p : J) p = c + R * (p - c);
    return *this;
  }
  Pose& yaw(double angle) { return rotate({0, 1, 0}, angle); }
};

std::vector<double> clip(const std::vector<Pose>& frames) {
  std::vector<double> out;
  for (const Pose& p : frames)
    for (const auto& j : p.J) out.insert(out.end(), {j.x(), j.y(), j.z()});
  return out;
}

// The spec of a clip, or the error's message.
std::vector<double> spec_of(const std::vector<Pose>& frames, SpecMode m, std::string* error) {
  try {
    return limb_spec(clip(frames), frames.size(), mode(m));
  } catch (const Error& e) {
    *error = e.what();
    return {};
  }
}

// Robot-axis direction of a HumanML3D direction: robot (x, y, z) = human (z, x, y).
Vector3d robot(const Vector3d& h) {
  return {h.z(), h.x(), h.y()};
}

// Arm rows (positions and rotations) of frame t equal those of frame 0.
::testing::AssertionResult arms_match(const std::vector<double>& s, std::size_t t, double tol) {
  for (int limb : {kLArm, kRArm}) {
    const double dp = (pos(s, t, limb) - pos(s, 0, limb)).norm();
    const double dq = quat(s, t, limb).angularDistance(quat(s, 0, limb));
    if (!(dp < tol && dq < tol))
      return ::testing::AssertionFailure()
             << "frame " << t << (limb == kLArm ? " left" : " right") << " arm differs from frame 0"
             << ": position by " << dp << ", rotation by " << dq << " rad";
  }
  return ::testing::AssertionSuccess();
}

// A weakness: the property fails in paper mode (its message is printed, it shows the weakness)
// and holds in robust mode and, where `heading` says so, in heading mode (which fixes the heading
// and the rotations, and keeps paper mode's lengths and heading-only feet).
template <class Property>
void expect_weakness(const Property& property, bool heading) {
  const ::testing::AssertionResult paper = property(SpecMode::kPaper);
  EXPECT_FALSE(paper) << "paper mode was expected to show the weakness";
  if (!paper) std::cout << "paper mode (the weakness): " << paper.message() << "\n";
  EXPECT_TRUE(property(SpecMode::kRobust));
  const ::testing::AssertionResult h = property(SpecMode::kHeading);
  if (heading)
    EXPECT_TRUE(h) << "heading mode";
  else
    EXPECT_FALSE(h) << "heading mode keeps this property of paper mode";
}

// --- conformance with the seed's own files
// -----------------------------------------------------------

void expect_reference(const std::string& joints, const std::string& spec_file) {
  std::vector<std::size_t> shape;
  const auto J = load(ref(joints), &shape);
  ASSERT_EQ(shape, (std::vector<std::size_t>{53, 22, 3}));
  const auto want = load(ref(spec_file), &shape);
  ASSERT_EQ(shape, (std::vector<std::size_t>{53, 4, 7}));
  const auto got = limb_spec(J, 53, mode(SpecMode::kPaper));
  EXPECT_LT(spec_diff(got, want), 1e-5);
}

}  // namespace

TEST(SpecPaper, ReproducesTheSeedsLimbSpec) {
  H3D_REQUIRE_REFERENCE();
  expect_reference("text2motion-nao/001.npy", "text2motion-nao/001_limb_spec.npy");
}

TEST(SpecPaper, ReproducesTheSeedsMirrorLimbSpec) {
  H3D_REQUIRE_REFERENCE();
  expect_reference("text2motion-nao/001_mirror.npy", "text2motion-nao/001_mirror_limb_spec.npy");
}

TEST(SpecPaper, FeatureInputGivesTheSpecOfItsDecodedJoints) {
  H3D_REQUIRE_REFERENCE();
  // h3d spec on (T,263) features decodes first; the official joints are the decoding to 2.4e-7.
  const std::string d = test::scratch_dir();
  const std::string cmd = h3d_program() + " spec -q --mode paper " +
                          ref("humanml3d/new_joint_vecs/012314.npy") + " -o " + d + "/f";
  std::string log;
  ASSERT_EQ(test::run(cmd, &log), 0) << log;
  std::vector<std::size_t> shape;
  const auto from_features = load(d + "/f/012314.npy", &shape);
  ASSERT_EQ(shape, (std::vector<std::size_t>{170, 4, 7}));
  const auto J = load(ref("humanml3d/new_joints/012314.npy"));
  EXPECT_LT(spec_diff(from_features, limb_spec(J, 170, mode(SpecMode::kPaper))), 1e-5);
}

TEST(SpecPaper, QuaternionsAreUnitWithWNonNegativeAndNoXTerm) {
  Pose p;
  p.arm(true, {0.3, 0.2, 1}, {0.5, 1, 0.2}).arm(false, {-1, -0.3, 0.4}, {0.1, -1, 0.9});
  const auto s = limb_spec(clip({p, Pose(p).yaw(0.4)}), 2, mode(SpecMode::kPaper));
  for (std::size_t t = 0; t < 2; ++t) {
    for (int limb = 0; limb < 4; ++limb) {
      const Eigen::Quaterniond q = quat(s, t, limb);
      EXPECT_NEAR(q.norm(), 1, 1e-12);
      EXPECT_GE(q.w(), 0);
      // A swing of (1,0,0) has no x component; the seed's formula takes the square root of a
      // rounding error there (about 1e-8).
      EXPECT_NEAR(q.x(), 0, 1e-7);
    }
  }
}

// --- each weakness: fails in paper mode, fixed in robust mode
// ----------------------------------------

// Weakness 1a: Procedure 1 returns the identity for opposite vectors. An arm whose forearm points
// exactly backwards gets the rotation of an arm pointing forwards.
::testing::AssertionResult forearm_rotation_is_exact(SpecMode m) {
  Pose p;
  p.arm(true, {0, -1, -0.2}, {0, 0, -1});  // left forearm straight backwards (human -Z)
  std::string err;
  const auto s = spec_of({p}, m, &err);
  if (s.empty()) return ::testing::AssertionFailure() << err;
  const Vector3d want = robot(p.J[20] - p.J[18]).normalized();
  const Vector3d got = quat(s, 0, kLArm) * Vector3d::UnitX();
  if ((got - want).norm() > 1e-9)
    return ::testing::AssertionFailure() << "the rotation takes (1,0,0) to " << got.transpose()
                                         << ", the forearm points " << want.transpose();
  return ::testing::AssertionSuccess();
}

TEST(SpecWeakness, OppositeVectorsArmPointingBackwards) {
  expect_weakness([](SpecMode m) { return forearm_rotation_is_exact(m); }, true);
}

// Weakness 1b: a person who has turned around by exactly 180 degrees is not turned back (R_t =
// Procedure 1 (f_t, f_0) = identity): the left arm appears on the right.
::testing::AssertionResult turning_around_keeps_the_arms(SpecMode m) {
  Pose p;
  p.arm(true, {1, 0, 0}, {1, 0.2, 0.5}).arm(false, {-0.5, -1, 0.3}, {0, -1, 1});
  std::string err;
  const auto s = spec_of({p, Pose(p).yaw(kPi)}, m, &err);
  if (s.empty()) return ::testing::AssertionFailure() << err;
  return arms_match(s, 1, 1e-9);
}

TEST(SpecWeakness, OppositeVectorsTurnedAround) {
  expect_weakness([](SpecMode m) { return turning_around_keeps_the_arms(m); }, true);
}

// Weakness 2a: the root forward vector (J_rhip - J_root) x (J_lhip - J_root) is zero when the hips
// are level with the root (and vertical when the root is a little in front of them): the
// spec is undefined (paper mode: an error, the seed: NaN) or rotated by 90 degrees.
::testing::AssertionResult level_hips_keep_the_arms(SpecMode m, double root_forward) {
  Pose p;
  p.arm(true, {1, -0.2, 0.3}, {0.2, 0.1, 1}).arm(false, {0, -1, 0}, {0, -1, 0.3});
  Pose level = p;
  level.J[0] = {0, 0.87, root_forward};  // root on (or 1 mm in front of) the line of the hips
  std::string err;
  const auto s = spec_of({p, level}, m, &err);
  if (s.empty()) return ::testing::AssertionFailure() << err;
  return arms_match(s, 1, 1e-9);
}

TEST(SpecWeakness, HeadingHipsLevelWithTheRoot) {
  expect_weakness([](SpecMode m) { return level_hips_keep_the_arms(m, 0.0); }, true);
  expect_weakness([](SpecMode m) { return level_hips_keep_the_arms(m, 0.001); }, true);
}

// Weakness 2b: hips above the root flip the forward vector: a person turned by 90 degrees with
// the hips 2 cm above the root is turned the wrong way (left and right swap).
::testing::AssertionResult raised_hips_keep_the_arms(SpecMode m) {
  Pose p;
  p.arm(true, {1, 0, 0}, {1, 0, 0}).arm(false, {-0.5, -1, 0.3}, {0, -1, 1});
  Pose turned = Pose(p).yaw(kPi / 2);
  turned.J[0] += Vector3d(0, -0.10, 0);  // root 2 cm below the hips (0.87 m), spine unchanged
  std::string err;
  const auto s = spec_of({p, turned}, m, &err);
  if (s.empty()) return ::testing::AssertionFailure() << err;
  return arms_match(s, 1, 1e-9);
}

TEST(SpecWeakness, HeadingHipsAboveTheRootFlip) {
  expect_weakness([](SpecMode m) { return raised_hips_keep_the_arms(m); }, true);
}

// Weakness 2c: the heading is relative to frame 0. A clip that starts lying on the back expresses
// its standing frames in a lying frame: the spec of a standing frame depends on how the clip began.
::testing::AssertionResult standing_frame_ignores_the_start(SpecMode m) {
  Pose stand;
  stand.arm(true, {0.3, -1, 0.5}, {0, 0.2, 1}).arm(false, {-1, 0, 0}, {-1, 0.5, 0});
  const Pose lying = Pose(stand).rotate({1, 0, 0}, -kPi / 2);  // on the back, head towards -Z
  std::string err;
  const auto alone = spec_of({stand}, m, &err);
  const auto after = spec_of({lying, stand}, m, &err);
  if (alone.empty() || after.empty()) return ::testing::AssertionFailure() << err;
  const std::vector<double> frame1(after.begin() + 28, after.end());
  const double d = spec_diff(frame1, alone);
  if (d > 1e-9)
    return ::testing::AssertionFailure()
           << "the standing frame's spec changes by " << d << " when the clip starts lying down";
  return ::testing::AssertionSuccess();
}

TEST(SpecWeakness, HeadingRelativeToALyingFirstFrame) {
  expect_weakness([](SpecMode m) { return standing_frame_ignores_the_start(m); }, true);
}

// Weakness 2d: a clip turned about the vertical (any clip that does not start facing +Z) gives a
// turned spec; robust mode is invariant, also for a body lying on its side (the across vector is
// vertical there and the chest normal gives the heading).
::testing::AssertionResult invariant_to_world_yaw(SpecMode m) {
  Pose stand;
  stand.arm(true, {0.3, -1, 0.5}, {0, 0.2, 1}).arm(false, {-1, 0, 0}, {-1, 0.5, 0});
  const Pose side = Pose(stand).rotate({0, 0, 1}, kPi / 2);  // lying on the right side
  for (const Pose& p : {stand, side}) {
    std::vector<Pose> a{p, Pose(p).yaw(0.3)}, b;
    for (const Pose& f : a) b.push_back(Pose(f).yaw(1.2));
    std::string err;
    const auto sa = spec_of(a, m, &err), sb = spec_of(b, m, &err);
    if (sa.empty() || sb.empty()) return ::testing::AssertionFailure() << err;
    const double d = spec_diff(sa, sb);
    if (d > 1e-9)
      return ::testing::AssertionFailure()
             << "turning the clip by 1.2 rad changes the spec by " << d;
  }
  return ::testing::AssertionSuccess();
}

TEST(SpecWeakness, HeadingDependsOnTheWorldYaw) {
  expect_weakness([](SpecMode m) { return invariant_to_world_yaw(m); }, true);
}

// Weakness 3: per-clip limb lengths (max over frames). Appending a segment whose arms are longer
// changes the normalised positions of every earlier frame.
::testing::AssertionResult frames_ignore_other_frames(SpecMode m) {
  std::vector<Pose> a;
  for (int k = 0; k < 4; ++k) {
    Pose p;
    p.arm(true, {0.2 * k, -1, 0.3}, {0.5, 0.3 * k, 1}, 0.27, 0.28)
        .arm(false, {-1, -0.1 * k, 0}, {0, 1, 0.2 * k}, 0.27, 0.28);
    a.push_back(p);
  }
  std::vector<Pose> ab = a;
  for (int k = 0; k < 3; ++k) {
    Pose p;  // a longer-armed stretch (a generated clip whose bones grow): 0.7 m instead of 0.55
    p.arm(true, {1, 0, 0.1 * k}, {1, 0, 0}, 0.35, 0.35)
        .arm(false, {0, 1, 0}, {0, 1, 0}, 0.35, 0.35);
    ab.push_back(p);
  }
  std::string err;
  const auto sa = spec_of(a, m, &err), sab = spec_of(ab, m, &err);
  if (sa.empty() || sab.empty()) return ::testing::AssertionFailure() << err;
  const double d = spec_diff(sa, std::vector<double>(sab.begin(), sab.begin() + 28 * 4));
  if (d > 1e-12)
    return ::testing::AssertionFailure()
           << "appending frames changes the earlier frames' spec by " << d;
  return ::testing::AssertionSuccess();
}

TEST(SpecWeakness, LengthsDependOnTheWholeClip) {
  expect_weakness([](SpecMode m) { return frames_ignore_other_frames(m); }, false);
}

// Weakness 4: the foot rotation keeps the heading only. A foot pitched 30 degrees below flat
// (pointing the toes) gets the rotation of a flat foot.
::testing::AssertionResult foot_keeps_its_pitch(SpecMode m) {
  const double rest = SpecOptions{}.foot_rest_pitch, pitch = 30 * kPi / 180, heading = 0.4;
  Pose p;
  // Left foot: 30 degrees below flat and turned out by 0.4 rad; right foot flat, straight.
  const Vector3d dir_robot(std::cos(rest + pitch) * std::cos(heading),
                           std::cos(rest + pitch) * std::sin(heading), -std::sin(rest + pitch));
  p.J[10] = p.J[7] + 0.14 * Vector3d(dir_robot.y(), dir_robot.z(), dir_robot.x());
  std::string err;
  const auto s = spec_of({p}, m, &err);
  if (s.empty()) return ::testing::AssertionFailure() << err;
  const Eigen::Quaterniond want(Eigen::AngleAxisd(heading, Vector3d::UnitZ()) *
                                Eigen::AngleAxisd(pitch, Vector3d::UnitY()));
  const double dl = quat(s, 0, kLLeg).angularDistance(want);
  const double dr = quat(s, 0, kRLeg).angularDistance(Eigen::Quaterniond::Identity());
  if (dl > 1e-9 || dr > 1e-9)
    return ::testing::AssertionFailure()
           << "left foot " << dl << " rad from Rz(0.4) Ry(30 deg), right foot " << dr
           << " rad from the identity";
  return ::testing::AssertionSuccess();
}

TEST(SpecWeakness, FootRotationDropsThePitch) {
  expect_weakness([](SpecMode m) { return foot_keeps_its_pitch(m); }, false);
}

// --- heading mode (the default)
// -----------------------------------------------------------------------

// Each frame of a (T,22,3) HumanML3D clip turned about the vertical through its root by yaw(t)
// and moved by shift(t): a person facing elsewhere, or turning in place while moving.
template <class Yaw>
std::vector<double> turn_clip(const std::vector<double>& J, std::size_t T, const Yaw& yaw) {
  std::vector<double> out(J.size());
  for (std::size_t t = 0; t < T; ++t) {
    const double a = yaw(t), c = std::cos(a), s = std::sin(a);
    const double* r = J.data() + t * 66;
    for (int j = 0; j < 22; ++j) {
      const double x = r[3 * j] - r[0], z = r[3 * j + 2] - r[2];
      double* o = out.data() + t * 66 + 3 * j;
      o[0] = r[0] + c * x + s * z + 0.3 * std::sin(0.1 * static_cast<double>(t));
      o[1] = r[3 * j + 1];
      o[2] = r[2] - s * x + c * z + 0.02 * static_cast<double>(t);
    }
  }
  return out;
}

TEST(SpecHeading, IsTheDefault) {
  EXPECT_EQ(SpecOptions{}.mode, SpecMode::kHeading);
  SpecMode m = SpecMode::kPaper;
  EXPECT_TRUE(parse_spec_mode("heading", &m));
  EXPECT_EQ(m, SpecMode::kHeading);
  EXPECT_STREQ(spec_mode_name(SpecMode::kHeading), "heading");
}

TEST(SpecHeading, InvariantToTurningInPlaceAndToTheFacing) {
  H3D_REQUIRE_REFERENCE();
  for (const char* f : {"humanml3d/new_joints/012314.npy", "humanml3d/new_joints/000000.npy",
                        "humanml3d/new_joints/007005.npy", "text2motion-nao/001.npy"}) {
    SCOPED_TRACE(f);
    std::vector<std::size_t> shape;
    const auto J = load(ref(f), &shape);
    const std::size_t T = shape[0];
    const auto base = limb_spec(J, T, mode(SpecMode::kHeading));
    // Turned by a constant angle, by 180 degrees, and turning through 180 degrees (and through a
    // full turn and a half, past the antipode twice) while it moves.
    const double Td = static_cast<double>(T - 1);
    const std::vector<std::function<double(std::size_t)>> yaws = {
        [](std::size_t) { return 1.1; }, [](std::size_t) { return kPi; },
        [&](std::size_t t) { return kPi * static_cast<double>(t) / Td; },
        [&](std::size_t t) { return -3 * kPi * static_cast<double>(t) / Td + 0.4; }};
    for (std::size_t k = 0; k < yaws.size(); ++k) {
      const auto turned = limb_spec(turn_clip(J, T, yaws[k]), T, mode(SpecMode::kHeading));
      EXPECT_LT(spec_diff(turned, base), 1e-9) << "turn " << k;
    }
    // Paper mode is not invariant to the same turn through 180 degrees.
    const auto paper = limb_spec(J, T, mode(SpecMode::kPaper));
    const auto paper_turned = limb_spec(turn_clip(J, T, yaws[2]), T, mode(SpecMode::kPaper));
    EXPECT_GT(spec_diff(paper_turned, paper), 0.1);
  }
}

TEST(SpecHeading, EqualsPaperModeOnAnUprightClipFacingZ) {
  // Facing +Z throughout, the pelvis upright: paper mode's R_t is the identity and so is heading
  // mode's; the limb rotations differ only where Procedure 1 snaps to the identity (|(1,0,0) x
  // d| < 1e-2, avoided here) and by paper mode's quaternion formula (~1e-8).
  std::vector<Pose> frames;
  for (int k = 0; k < 6; ++k) {
    Pose p;
    const double a = 0.3 * k;
    p.arm(true, {std::sin(a), -std::cos(a), 0.3}, {0.5, -0.5 + 0.2 * k, 1})
        .arm(false, {-0.2, -1, 0.4 * k}, {-1, 0.3 * k, 0.5});
    p.J[10] += Vector3d(0.02 * k, 0, 0.01);  // feet turned out a little
    p.J[11] += Vector3d(-0.01 * k, 0, 0);
    frames.push_back(p);
  }
  std::string err;
  const auto paper = spec_of(frames, SpecMode::kPaper, &err);
  const auto heading = spec_of(frames, SpecMode::kHeading, &err);
  ASSERT_FALSE(paper.empty()) << err;
  EXPECT_LT(spec_diff(heading, paper), 1e-7);
}

TEST(SpecHeading, CloseToPaperModeOnClipsFacingZ) {
  // Each clip turned so that its frame 0 faces +Z (as HumanML3D's canonical clips do). Where a
  // clip keeps facing +Z the two modes differ only by the pelvis tilt relative to frame 0 that
  // paper mode's root forward carries, by Procedure 1's snap to the identity, and by the turns
  // that paper mode gets wrong. Measured (and stated in docs/spec.md): on 001 (the seed's clip,
  // whose heading drifts by 10 degrees with the pelvis tilted forward by 10-12 degrees, so that
  // paper mode's shortest-arc R_t is a tilted rotation) positions within 0.057, rotations
  // within 3.4 degrees.
  H3D_REQUIRE_REFERENCE();
  std::vector<std::size_t> shape;
  auto J = load(ref("text2motion-nao/001.npy"), &shape);
  const std::size_t T = shape[0];
  SpecReport rep;
  limb_spec(J, T, mode(SpecMode::kPaper), &rep);
  // frame0_heading_deg is |psi_0|; its sign from the hips (robot y = HumanML3D x).
  const double* r = J.data();
  const double psi0 = std::atan2(-(r[5] - r[8]), r[3] - r[6]);  // robot axes: y / x of forward
  ASSERT_NEAR(std::abs(psi0) * 180 / kPi, rep.frame0_heading_deg, 1.0);
  J = turn_clip(J, T, [&](std::size_t) { return -psi0; });
  const auto paper = limb_spec(J, T, mode(SpecMode::kPaper));
  const auto heading = limb_spec(J, T, mode(SpecMode::kHeading));
  double dp = 0, dq = 0;
  for (std::size_t t = 0; t < T; ++t)
    for (int limb = 0; limb < 4; ++limb) {
      dp = std::max(dp, (pos(paper, t, limb) - pos(heading, t, limb)).norm());
      dq = std::max(dq, quat(paper, t, limb).angularDistance(quat(heading, t, limb)));
    }
  std::cout << "001 facing +Z: heading vs paper mode: positions " << dp << ", rotations "
            << dq * 180 / kPi << " degrees\n";
  EXPECT_LT(dp, 0.06);
  EXPECT_LT(dq, 3.5 * kPi / 180);
}

TEST(SpecHeading, DegenerateInputNeverFails) {
  std::vector<double> J(3 * 22 * 3, 0.5);
  SpecReport rep;
  const auto s = limb_spec(J, 3, mode(SpecMode::kHeading), &rep);
  for (double v : s) EXPECT_TRUE(std::isfinite(v));
  EXPECT_EQ(rep.heading_none, 3u);
  EXPECT_EQ(rep.rotations_held, 12u);
  // Hips level with the root (paper mode fails) and a zero-length forearm (held).
  Pose a, b;
  a.arm(true, {1, 0, 0}, {0, 1, 0});
  b.arm(true, {1, 0, 0}, {0, 1, 0});
  b.J[20] = b.J[18];
  b.J[0] = {0, 0.87, 0};
  const auto s2 = limb_spec(clip({a, b}), 2, mode(SpecMode::kHeading), &rep);
  EXPECT_EQ(rep.rotations_held, 1u);
  EXPECT_LT(quat(s2, 1, kLArm).angularDistance(quat(s2, 0, kLArm)), 1e-12);
}

// --- robust mode's own guarantees
// ---------------------------------------------------------------------

TEST(SpecRobust, ReferenceClipsAreBoundedUnitAndContinuous) {
  H3D_REQUIRE_REFERENCE();
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> noise(-1e-7, 1e-7);
  for (const char* f : {"text2motion-nao/001.npy", "humanml3d/new_joints/012314.npy",
                        "humanml3d/new_joints/007005.npy", "humanml3d/new_joints/000000.npy"}) {
    SCOPED_TRACE(f);
    std::vector<std::size_t> shape;
    const auto J = load(ref(f), &shape);
    SpecReport rep;
    const auto s = limb_spec(J, shape[0], mode(SpecMode::kRobust), &rep);
    EXPECT_TRUE(rep.warnings().empty());
    for (std::size_t t = 0; t < shape[0]; ++t) {
      for (int limb = 0; limb < 4; ++limb) {
        EXPECT_LE(pos(s, t, limb).norm(), 1 + 1e-12);
        EXPECT_NEAR(quat(s, t, limb).norm(), 1, 1e-12);
        EXPECT_GE(quat(s, t, limb).w(), 0);
      }
    }
    // A continuous function of the joints: 0.1 um of noise moves nothing by more than 1e-5
    // (segments are >= 5 cm long; no threshold or branch of its own flips).
    auto Jn = J;
    for (double& v : Jn) v += noise(rng);
    EXPECT_LT(spec_diff(limb_spec(Jn, shape[0], mode(SpecMode::kRobust)), s), 1e-5);
  }
}

TEST(SpecRobust, MirrorOfTheClipIsTheMirrorOfTheSpec) {
  H3D_REQUIRE_REFERENCE();
  std::vector<std::size_t> shape;
  auto J = load(ref("humanml3d/new_joints/012314.npy"), &shape);
  const std::size_t T = shape[0];
  for (SpecMode m : {SpecMode::kPaper, SpecMode::kRobust, SpecMode::kHeading}) {
    SCOPED_TRACE(spec_mode_name(m));
    const auto s = limb_spec(J, T, mode(m));
    auto M = J;
    converters::mirror_joints(M.data(), T, converters::Skeleton::humanml3d());
    const auto sm = limb_spec(M, T, mode(m));
    // Mirroring negates robot y and swaps the sides: (px,-py,pz), quaternion (w,-x,y,-z).
    std::vector<double> want(s.size());
    for (std::size_t t = 0; t < T; ++t) {
      for (int limb = 0; limb < 4; ++limb) {
        const double* a = s.data() + (t * 4 + static_cast<std::size_t>(limb ^ 1)) * 7;
        double* o = want.data() + (t * 4 + static_cast<std::size_t>(limb)) * 7;
        const double sign[7] = {1, -1, 1, 1, -1, 1, -1};
        for (int i = 0; i < 7; ++i) o[i] = sign[i] * a[i];
      }
    }
    // Paper mode's quaternion formula is accurate to about 1e-8 (square roots of differences).
    EXPECT_LT(spec_diff(sm, want), m == SpecMode::kPaper ? 1e-7 : 1e-9);
  }
}

TEST(SpecRobust, DegenerateInputNeverFails) {
  // All joints at one point: no heading, no limb; zeros and identities, with the reasons reported.
  std::vector<double> J(3 * 22 * 3, 0.5);
  SpecReport rep;
  const auto s = limb_spec(J, 3, mode(SpecMode::kRobust), &rep);
  for (double v : s) EXPECT_TRUE(std::isfinite(v));
  EXPECT_EQ(rep.heading_none, 3u);
  EXPECT_EQ(rep.rotations_held, 12u);
  EXPECT_EQ(rep.warnings().size(), 2u);
  EXPECT_THROW(limb_spec(J, 3, mode(SpecMode::kPaper)), Error);
  // A zero-length forearm keeps the previous frame's rotation.
  Pose a, b;
  a.arm(true, {1, 0, 0}, {0, 1, 0});
  b.arm(true, {1, 0, 0}, {0, 1, 0});
  b.J[20] = b.J[18];
  const auto s2 = limb_spec(clip({a, b}), 2, mode(SpecMode::kRobust), &rep);
  EXPECT_EQ(rep.rotations_held, 1u);
  EXPECT_LT(quat(s2, 1, kLArm).angularDistance(quat(s2, 0, kLArm)), 1e-12);
  try {
    limb_spec(clip({a, b}), 2, mode(SpecMode::kPaper));
    ADD_FAILURE() << "paper mode accepted a zero-length forearm";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("frame 1"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("left arm"), std::string::npos) << e.what();
  }
}

TEST(SpecRobust, PositionsArePerFrameReachRatios) {
  Pose p;
  p.arm(true, {1, 0, 0}, {1, 0, 0}, 0.3, 0.2).arm(false, {0, -1, 0}, {0, 0, 1}, 0.3, 0.2);
  const auto s = limb_spec(clip({p}), 1, mode(SpecMode::kRobust));
  EXPECT_NEAR((pos(s, 0, kLArm) - Vector3d(0, 1, 0)).norm(), 0, 1e-12);  // straight: |p| = 1
  EXPECT_NEAR((pos(s, 0, kRArm) - Vector3d(0.2, 0, -0.3) / 0.5).norm(), 0, 1e-12);
  // Standing legs point straight down; flat feet and hanging arms: paper and robust agree on the
  // rotations.
  const auto paper = limb_spec(clip({Pose()}), 1, mode(SpecMode::kPaper));
  const auto robust = limb_spec(clip({Pose()}), 1, mode(SpecMode::kRobust));
  for (int limb = 0; limb < 4; ++limb)
    EXPECT_LT(quat(paper, 0, limb).angularDistance(quat(robust, 0, limb)), 1e-9) << limb;
  EXPECT_NEAR(pos(robust, 0, kLLeg).z(), -1, 1e-12);
}

TEST(SpecRobust, KneelingFootIsUpsideDown) {
  // Kneeling on the instep: shin horizontal backwards, the foot plantar-flexed so that ankle ->
  // foot points backwards and 14 degrees down, sole up: the standing foot pitched by 166 - 16 =
  // 150 degrees. Robust mode's foot frame follows the shin there; it does not pretend the foot is
  // flat and turned around (a horizontal y would say so), and paper mode's heading-only rotation
  // is the identity (Procedure 1 on opposite vectors).
  Pose p;
  const double phi = 166 * kPi / 180;  // pitch of ankle -> foot, down > 0
  p.J[4] = {0.06, 0.07, 0.0};
  p.J[7] = {0.06, 0.07, -0.39};  // knee -> ankle backwards (-Z)
  p.J[10] = p.J[7] + 0.14 * Vector3d(0, -std::sin(phi), std::cos(phi));
  const auto s = limb_spec(clip({p}), 1, mode(SpecMode::kRobust));
  const Eigen::Quaterniond want(
      Eigen::AngleAxisd(phi - SpecOptions{}.foot_rest_pitch, Vector3d::UnitY()));
  EXPECT_LT(quat(s, 0, kLLeg).angularDistance(want), 1e-9);
  EXPECT_LT((quat(s, 0, kLLeg) * Vector3d::UnitZ()).z(), -0.8) << "the sole faces up";
}

// --- building blocks
// ------------------------------------------------------------------------------------

TEST(SpecBlocks, RotationBetweenIsExactForEveryPair) {
  std::mt19937 rng(7);
  std::normal_distribution<double> n;
  for (int k = 0; k < 2000; ++k) {
    const Vector3d u = Vector3d(n(rng), n(rng), n(rng)).normalized();
    Vector3d v = Vector3d(n(rng), n(rng), n(rng)).normalized();
    if (k % 4 == 1) v = -u;                            // opposite
    if (k % 4 == 2) v = (-u + 1e-9 * v).normalized();  // nearly opposite
    if (k % 4 == 3) v = (u + 1e-9 * v).normalized();   // nearly parallel
    const Eigen::Quaterniond q = rotation_between(u, v);
    EXPECT_NEAR(q.norm(), 1, 1e-12);
    EXPECT_GE(q.w(), 0);
    EXPECT_LT((q * u - v).norm(), 1e-7) << k;
  }
  // Opposite vectors turn about the preferred axis (the vertical), deterministically.
  const Eigen::Quaterniond q = rotation_between(Vector3d::UnitX(), -Vector3d::UnitX());
  EXPECT_NEAR(std::fabs(q.z()), 1, 1e-15);
  const Eigen::Quaterniond q2 = rotation_between(Vector3d::UnitZ(), -Vector3d::UnitZ());
  EXPECT_NEAR(q2.w(), 0, 1e-15);
  EXPECT_LT((q2 * Vector3d::UnitZ() + Vector3d::UnitZ()).norm(), 1e-15);
}

TEST(SpecBlocks, Procedure1IsTheSeedsRodrigues) {
  EXPECT_TRUE(procedure1({1, 0, 0}, {-1, 0, 0}).isIdentity(0));     // the opposite-vector quirk
  EXPECT_TRUE(procedure1({1, 0, 0}, {1, 0.009, 0}).isIdentity(0));  // |k| < 1e-2
  std::mt19937 rng(9);
  std::normal_distribution<double> n;
  for (int k = 0; k < 500; ++k) {
    const Vector3d a(n(rng), n(rng), n(rng)), b(n(rng), n(rng), n(rng));
    const Eigen::Matrix3d R = procedure1(a, b);
    if (a.normalized().cross(b.normalized()).norm() < 1e-2) continue;
    EXPECT_LT((R * a.normalized() - b.normalized()).norm(), 1e-12);
    EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    double q1[4], q2[4];
    paper_matrix_to_quaternion(R, q1);
    matrix_to_quaternion<double>(R, q2);
    for (int i = 0; i < 4; ++i) EXPECT_NEAR(q1[i], q2[i], 1e-7);
  }
}

TEST(SpecBlocks, OptionsAreValidated) {
  std::string why;
  EXPECT_TRUE(SpecOptions{}.IsValid(&why));
  SpecOptions o;
  o.heading_lo = 0.5;
  o.heading_hi = 0.2;
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_NE(why.find("heading_lo"), std::string::npos);
  o = {};
  o.min_segment = 0;
  EXPECT_FALSE(o.IsValid(&why));
  o = {};
  o.foot_rest_pitch = 2;
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_THROW(limb_spec(std::vector<double>(66, 0.0), 1, o), Error);
  EXPECT_THROW(limb_spec(std::vector<double>{}, 0, SpecOptions{}), Error);
  std::vector<double> nan(66, 0.0);
  nan[40] = std::nan("");
  EXPECT_THROW(limb_spec(nan, 1, SpecOptions{}), Error);
  SpecMode m;
  EXPECT_TRUE(parse_spec_mode("robust", &m));
  EXPECT_EQ(m, SpecMode::kRobust);
  EXPECT_FALSE(parse_spec_mode("exact", &m));
}

// --- h3d spec
// -------------------------------------------------------------------------------------------

TEST(SpecCli, WritesFloat32SpecsAndReportsBadFiles) {
  const std::string d = test::scratch_dir();
  Pose p;
  p.arm(true, {1, 0, 0}, {0, 1, 1});
  const auto J = clip({p, Pose(p).yaw(0.5), Pose(p).yaw(1.0)});
  npy::save<double>(d + "/in/good.npy", {3, 22, 3}, J.data());
  npy::save<double>(d + "/in/flat.npy", {3, 66}, J.data());
  const std::vector<double> angles(5 * 21, 0.0);
  npy::save<double>(d + "/in/angles.npy", {5, 21}, angles.data());
  std::string log;
  const std::string base = h3d_program() + " spec -q " + d + "/in -o " + d + "/out";
  EXPECT_EQ(test::run(base + " --mode robust --float64 --summary " + d + "/s.json", &log), 1)
      << log;
  EXPECT_NE(log.find("angles.npy"), std::string::npos) << log;
  EXPECT_NE(log.find("(5, 21)"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(d + "/out/angles.npy"));
  const auto good = npy::load<float>(d + "/out/good.npy");
  EXPECT_EQ(good.shape, (std::vector<std::size_t>{3, 4, 7}));
  const auto want = limb_spec(J, 3, mode(SpecMode::kRobust));
  for (std::size_t i = 0; i < want.size(); ++i)
    EXPECT_EQ(good.data[i], static_cast<float>(want[i])) << i;
  EXPECT_EQ(npy::load<double>(d + "/out/good.npy.f64.npy").data, want);
  EXPECT_EQ(npy::load<float>(d + "/out/flat.npy").data, good.data);  // (T,66) joints too
  EXPECT_TRUE(fs::exists(d + "/s.json"));
  // Skip existing, then usage errors (exit 2).
  EXPECT_EQ(
      test::run(h3d_program() + " spec -q --skip-existing " + d + "/in/good.npy -o " + d + "/out",
                &log),
      0)
      << log;
  EXPECT_NE(log.find("1 skipped"), std::string::npos) << log;
  EXPECT_EQ(test::run(h3d_program() + " spec --mode exact " + d + "/in -o " + d + "/o2", &log), 2);
  EXPECT_EQ(test::run(h3d_program() + " spec " + d + "/missing.npy -o " + d + "/o2", &log), 2);
  EXPECT_EQ(test::run(h3d_program() + " spec --help", &log), 0);
  EXPECT_NE(log.find("--mode"), std::string::npos);
}

TEST(SpecCli, PaperModeFailureNamesFileFrameAndFix) {
  const std::string d = test::scratch_dir();
  Pose p;
  Pose level = p;
  level.J[0] = {0, 0.87, 0};
  const auto J = clip({p, level});
  npy::save<double>(d + "/level.npy", {2, 22, 3}, J.data());
  std::string log;
  EXPECT_EQ(
      test::run(h3d_program() + " spec -q --mode paper " + d + "/level.npy -o " + d + "/o", &log),
      1);
  EXPECT_NE(log.find("level.npy: frame 1"), std::string::npos) << log;
  EXPECT_NE(log.find("--mode heading"), std::string::npos) << log;
  EXPECT_EQ(
      test::run(h3d_program() + " spec -q --mode robust " + d + "/level.npy -o " + d + "/o", &log),
      0)
      << log;
  EXPECT_EQ(test::run(h3d_program() + " spec -q " + d + "/level.npy -o " + d + "/o2", &log), 0)
      << "the default (heading) mode handles hips level with the root: " << log;
}

TEST(SpecPaper, WarnsWhenFrameZeroDoesNotFaceZ) {
  // Facing +Z: no warning; turned 60 degrees: frame0_heading_deg 60 and a warning naming robust
  // mode.
  for (const double deg : {0.0, 10.0, 60.0, -120.0}) {
    const std::vector<Pose> frames = {Pose().yaw(deg * M_PI / 180), Pose().yaw(deg * M_PI / 180)};
    SpecReport rep;
    limb_spec(clip(frames), frames.size(), mode(SpecMode::kPaper), &rep);
    EXPECT_NEAR(rep.frame0_heading_deg, std::abs(deg), 1e-9) << deg;
    const auto w = rep.warnings();
    const bool warned = !w.empty() && w.back().find("--mode heading") != std::string::npos;
    EXPECT_EQ(warned, std::abs(deg) > 15) << deg;
  }
}
