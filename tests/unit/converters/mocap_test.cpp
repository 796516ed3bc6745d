// Motion-capture import: BVH files written here with known poses (channel orders ZXY, ZYX, XYZ,
// with and without per-joint position channels, cm and m, Z up), resampling, the reference pose,
// joint maps (format, alternatives, zero-length fallbacks, auto), malformed files, and the real
// capture files of ../shared/reference/bvh (skipped where absent).

#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "converters/features.hpp"
#include "converters/mocap.hpp"
#include "converters/skeleton.hpp"
#include "formats/error.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;
using namespace h3d::converters;

namespace {

constexpr double kPi = 3.14159265358979323846;

// --- An independent BVH writer and forward kinematics ------------------------------------------

using Vec = std::array<double, 3>;
using Mat = std::array<double, 9>;

Mat matmul(const Mat& a, const Mat& b) {
  Mat c{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) c[3 * i + j] += a[3 * i + k] * b[3 * k + j];
  return c;
}
Vec matvec(const Mat& a, const Vec& v) {
  return {a[0] * v[0] + a[1] * v[1] + a[2] * v[2], a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
          a[6] * v[0] + a[7] * v[1] + a[8] * v[2]};
}
Mat axis_rot(char axis, double deg) {
  const double r = deg * kPi / 180, c = std::cos(r), s = std::sin(r);
  if (axis == 'X') return {1, 0, 0, 0, c, -s, 0, s, c};
  if (axis == 'Y') return {c, 0, s, 0, 1, 0, -s, 0, c};
  return {c, -s, 0, s, c, 0, 0, 0, 1};
}
// BVH: the channels multiply in the order listed.
Mat euler(const std::string& order, const Vec& deg) {
  return matmul(matmul(axis_rot(order[0], deg[0]), axis_rot(order[1], deg[1])),
                axis_rot(order[2], deg[2]));
}

struct TJoint {
  std::string name;
  int parent;
  Vec offset;  // m
};

// A skeleton with HumanML3D's joint names and parents (so that the smpl map takes it 1:1), bones
// along HumanML3D's raw directions with its target lengths; optionally a "world" root above.
std::vector<TJoint> named_skeleton() {
  const Skeleton& sk = Skeleton::humanml3d();
  std::vector<TJoint> s;
  for (std::size_t j = 0; j < sk.joints(); ++j) {
    const auto& d = sk.raw_offsets[j];
    const double l = sk.target_lengths[j];
    s.push_back({sk.names[j], sk.parents[j], {d[0] * l, d[1] * l, d[2] * l}});
  }
  return s;
}

struct TClip {
  std::vector<TJoint> skel;
  std::string order = "ZXY";
  bool positions_everywhere = false;  // 6 channels on every joint
  std::vector<Vec> root_pos;          // m, per frame
  // per frame, per joint: Euler angles (degrees, in channel order) and, with positions_everywhere,
  // the joint's local translation (m; replaces the offset, as BVH readers take it)
  std::vector<std::vector<Vec>> angles, local;
  std::size_t frames() const { return root_pos.size(); }
};

std::vector<std::size_t> dfs_order(const std::vector<TJoint>& s) {
  std::vector<std::size_t> out, stack{0};
  while (!stack.empty()) {
    const std::size_t j = stack.back();
    stack.pop_back();
    out.push_back(j);
    for (std::size_t c = s.size(); c-- > 1;)
      if (s[c].parent == static_cast<int>(j)) stack.push_back(c);
  }
  return out;
}

std::string write_bvh(const TClip& c, double units_per_m, const std::string& frame_time) {
  const auto order = dfs_order(c.skel);
  std::string out = "HIERARCHY\n";
  char buf[256];
  std::vector<int> depth(c.skel.size(), 0);
  for (std::size_t j = 1; j < c.skel.size(); ++j)
    depth[j] = depth[static_cast<std::size_t>(c.skel[j].parent)] + 1;
  std::vector<std::size_t> open;
  const std::string rot =
      std::string(1, c.order[0]) + "rotation " + c.order[1] + "rotation " + c.order[2] + "rotation";
  auto ind = [](int d) { return std::string(static_cast<std::size_t>(2 * d), ' '); };
  for (std::size_t j : order) {
    while (!open.empty() && depth[open.back()] >= depth[j]) {
      out += ind(depth[open.back()]) + "}\n";
      open.pop_back();
    }
    const Vec o = c.skel[j].offset;
    out += ind(depth[j]) + (j == 0 ? "ROOT " : "JOINT ") + c.skel[j].name + "\n" + ind(depth[j]) +
           "{\n";
    std::snprintf(buf, sizeof buf, "OFFSET %.6f %.6f %.6f\n", o[0] * units_per_m,
                  o[1] * units_per_m, o[2] * units_per_m);
    out += ind(depth[j] + 1) + buf;
    const bool pos = j == 0 || c.positions_everywhere;
    out += ind(depth[j] + 1) +
           (pos ? "CHANNELS 6 Xposition Yposition Zposition " + rot : "CHANNELS 3 " + rot) + "\n";
    bool leaf = true;
    for (const auto& k : c.skel) leaf = leaf && k.parent != static_cast<int>(j);
    if (leaf)
      out += ind(depth[j] + 1) + "End Site\n" + ind(depth[j] + 1) + "{\n" + ind(depth[j] + 2) +
             "OFFSET 0.0 1.0 0.0\n" + ind(depth[j] + 1) + "}\n";
    open.push_back(j);
  }
  while (!open.empty()) {
    out += ind(depth[open.back()]) + "}\n";
    open.pop_back();
  }
  out += "MOTION\nFrames: " + std::to_string(c.frames()) + "\nFrame Time: " + frame_time + "\n";
  for (std::size_t t = 0; t < c.frames(); ++t) {
    for (std::size_t j : order) {
      if (j == 0 || c.positions_everywhere) {
        const Vec p = j == 0 ? c.root_pos[t] : c.local[t][j];
        std::snprintf(buf, sizeof buf, "%.6f %.6f %.6f ", p[0] * units_per_m, p[1] * units_per_m,
                      p[2] * units_per_m);
        out += buf;
      }
      const Vec& a = c.angles[t][j];
      std::snprintf(buf, sizeof buf, "%.6f %.6f %.6f ", a[0], a[1], a[2]);
      out += buf;
    }
    out.back() = '\n';
  }
  return out;
}

// Global positions (frames, J, 3) in metres of a clip whose angles are given at time t by `at`.
std::vector<double> fk(const TClip& c, std::size_t t) {
  const std::size_t J = c.skel.size();
  std::vector<Mat> G(J);
  std::vector<Vec> P(J);
  for (std::size_t j : dfs_order(c.skel)) {
    const Mat L = euler(c.order, c.angles[t][j]);
    if (j == 0) {
      G[j] = L;
      P[j] = c.root_pos[t];
      continue;
    }
    const std::size_t p = static_cast<std::size_t>(c.skel[j].parent);
    const Vec off = c.positions_everywhere ? c.local[t][j] : c.skel[j].offset;
    const Vec r = matvec(G[p], off);
    P[j] = {P[p][0] + r[0], P[p][1] + r[1], P[p][2] + r[2]};
    G[j] = matmul(G[p], L);
  }
  std::vector<double> out;
  for (const Vec& v : P) out.insert(out.end(), v.begin(), v.end());
  return out;
}

TClip random_clip(std::size_t frames, unsigned seed, const std::string& order, bool positions) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  TClip c;
  c.skel = named_skeleton();
  c.order = order;
  c.positions_everywhere = positions;
  for (std::size_t t = 0; t < frames; ++t) {
    c.root_pos.push_back({0.3 * u(rng), 0.9 + 0.05 * u(rng), 0.3 * u(rng)});
    std::vector<Vec> a(c.skel.size()), l(c.skel.size());
    for (std::size_t j = 0; j < c.skel.size(); ++j) {
      const double amp = j == 0 ? 20 : 45;
      a[j] = {amp * u(rng), amp * u(rng), amp * u(rng)};
      const Vec& o = c.skel[j].offset;  // translations near the offsets, so that they matter
      l[j] = {o[0] + 0.02 * u(rng), o[1] + 0.02 * u(rng), o[2] + 0.02 * u(rng)};
    }
    c.angles.push_back(a);
    c.local.push_back(l);
  }
  return c;
}

std::string write_file(const std::string& dir, const std::string& name, const std::string& text) {
  const std::string p = dir + "/" + name;
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

ImportOptions options(const std::string& map = "smpl") {
  ImportOptions o;
  o.maps = resolve_joint_maps(map, &o.auto_select);
  o.first_frame = ImportOptions::FirstFrame::kKeep;
  return o;
}

double max_diff(const double* a, const double* b, std::size_t n) {
  double m = 0;
  for (std::size_t i = 0; i < n; ++i) m = std::max(m, std::fabs(a[i] - b[i]));
  return m;
}

std::string error_of(const std::string& path, const ImportOptions& o) {
  try {
    import_motion(path, o);
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

// --- Known poses ---------------------------------------------------------------------------------

struct OrderCase {
  std::string order;
  bool positions;
  double units_per_m;  // 100: cm, 1: m
};
void PrintTo(const OrderCase& c, std::ostream* os) {
  *os << c.order << (c.positions ? " with" : " without") << " position channels, "
      << (c.units_per_m == 100 ? "cm" : "m");
}

class MocapKnownPose : public ::testing::TestWithParam<OrderCase> {};

TEST_P(MocapKnownPose, ImportsTheForwardKinematicsOfTheFile) {
  const OrderCase oc = GetParam();
  const TClip c = random_clip(6, 7u + static_cast<unsigned>(oc.order[0]) + oc.positions, oc.order,
                              oc.positions);
  const std::string dir = test::scratch_dir();
  const std::string path = write_file(dir, "pose.bvh", write_bvh(c, oc.units_per_m, "0.05"));
  ImportOptions o = options();
  o.up = 'y';
  const ImportedMotion m = import_motion(path, o);
  ASSERT_EQ(m.frames, c.frames());
  EXPECT_EQ(m.report.map, "smpl");
  EXPECT_EQ(m.report.units_name, oc.units_per_m == 100 ? "cm" : "m");  // guessed from the legs
  for (std::size_t t = 0; t < c.frames(); ++t) {
    const std::vector<double> want = fk(c, t);
    EXPECT_LT(max_diff(&m.joints[t * 66], want.data(), 66), 2e-5)
        << "frame " << t << " order " << oc.order << (oc.positions ? " with" : " without")
        << " position channels";
  }
}

INSTANTIATE_TEST_SUITE_P(Orders, MocapKnownPose,
                         ::testing::Values(OrderCase{"ZXY", false, 100},
                                           OrderCase{"ZXY", true, 100}, OrderCase{"ZYX", false, 1},
                                           OrderCase{"ZYX", true, 100},
                                           OrderCase{"XYZ", false, 100}, OrderCase{"XYZ", true, 1},
                                           OrderCase{"YXZ", false, 1}, OrderCase{"YZX", true, 100},
                                           OrderCase{"XZY", false, 100}),
                         [](const ::testing::TestParamInfo<OrderCase>& p) {
                           return p.param.order + (p.param.positions ? "_pos" : "_rot") +
                                  (p.param.units_per_m == 100 ? "_cm" : "_m");
                         });

TEST(MocapImport, ZUpFilesAreTurnedToYUpAsTheReferenceDoes) {
  // The same body with a "world" root rotated so that the file is Z up: (x, y, z)_file =
  // C (x, y, z)_yup with C the inverse of the reference's (swap Y and Z, negate X), C = C^-1.
  TClip c = random_clip(4, 11, "ZXY", false);
  for (auto& a : c.angles) a[0] = {5, 3, -4};  // a mostly upright pelvis
  const Mat C = {-1, 0, 0, 0, 0, 1, 0, 1, 0};
  Vec world{};
  bool found = false;
  for (int a = 0; a < 4 && !found; ++a)
    for (int b = 0; b < 4 && !found; ++b)
      for (int d = 0; d < 4 && !found; ++d) {
        const Mat m = euler("ZXY", {90.0 * a, 90.0 * b, 90.0 * d});
        double e = 0;
        for (int k = 0; k < 9; ++k) e = std::max(e, std::fabs(m[k] - C[k]));
        if (e < 1e-12) {
          world = {90.0 * a, 90.0 * b, 90.0 * d};
          found = true;
        }
      }
  ASSERT_TRUE(found);
  TClip z = c;
  z.skel.insert(z.skel.begin(), TJoint{"world", -1, {0, 0, 0}});
  for (std::size_t j = 1; j < z.skel.size(); ++j) ++z.skel[j].parent;
  z.skel[1].parent = 0;
  for (std::size_t t = 0; t < z.frames(); ++t) {
    z.angles[t].insert(z.angles[t].begin(), world);
    z.local[t].insert(z.local[t].begin(), Vec{0, 0, 0});
  }
  // "world" is the ROOT (position channels, at 0); the pelvis becomes a joint with 6 channels.
  z.positions_everywhere = true;
  for (std::size_t t = 0; t < z.frames(); ++t) {
    z.local[t][1] = c.root_pos[t];
    for (std::size_t j = 2; j < z.skel.size(); ++j) z.local[t][j] = z.skel[j].offset;
    z.root_pos[t] = {0, 0, 0};
  }
  const std::string dir = test::scratch_dir();
  const std::string path = write_file(dir, "zup.bvh", write_bvh(z, 100, "0.05"));
  for (char up : {'z', '\0'}) {
    ImportOptions o = options();
    o.up = up;
    const ImportedMotion m = import_motion(path, o);
    EXPECT_EQ(m.report.up, 'z');
    ASSERT_EQ(m.frames, c.frames());
    for (std::size_t t = 0; t < c.frames(); ++t)
      EXPECT_LT(max_diff(&m.joints[t * 66], fk(c, t).data(), 66), 2e-5) << "frame " << t;
  }
}

// A clip whose joints each turn about one axis at a constant rate: key interpolation (slerp,
// lerp) then reproduces the continuous motion exactly, at any time.
TClip ramp_clip(std::size_t frames, double fps) {
  TClip c;
  c.skel = named_skeleton();
  for (std::size_t t = 0; t < frames; ++t) {
    const double s = static_cast<double>(t) / fps;
    c.root_pos.push_back({0.4 * s, 0.9 + 0.05 * s, -0.3 * s});
    std::vector<Vec> a(c.skel.size());
    for (std::size_t j = 0; j < c.skel.size(); ++j) {
      const double a0 = 7.0 * static_cast<double>(j % 5) - 10,
                   rate = 20 + 3.0 * static_cast<double>(j);
      a[j] = {0, 0, 0};
      a[j][j % 3] = a0 + rate * s;
    }
    c.angles.push_back(a);
    c.local.push_back(a);
  }
  return c;
}

TClip ramp_at(double s) {  // the same motion at time s, one frame
  TClip c = ramp_clip(1, 1);
  const TClip one = ramp_clip(2, 1.0 / s);  // frame 1 of a clip at 1/s fps is time s
  c.root_pos[0] = one.root_pos[1];
  c.angles[0] = one.angles[1];
  return c;
}

TEST(MocapImport, ResamplesTo20FpsByInterpolation) {
  const std::string dir = test::scratch_dir();
  for (double fps : {30.0, 25.0, 40.0}) {
    const TClip c = ramp_clip(static_cast<std::size_t>(fps) + 1, fps);  // 1 s
    char ft[32];
    std::snprintf(ft, sizeof ft, "%.7f", 1.0 / fps);
    const std::string path = write_file(dir, "ramp.bvh", write_bvh(c, 100, ft));
    ImportOptions o = options();
    const ImportedMotion m = import_motion(path, o);
    EXPECT_EQ(m.report.source_fps, fps);
    ASSERT_EQ(m.frames, 21u) << fps << " fps";
    for (std::size_t n = 0; n < m.frames; ++n) {
      const TClip at = ramp_at(static_cast<double>(n) / 20.0);
      EXPECT_LT(max_diff(&m.joints[n * 66], (n ? fk(at, 0) : fk(c, 0)).data(), 66), 2e-5)
          << fps << " fps, output frame " << n;
    }
  }
}

TEST(MocapImport, DecimatesAsTheReferenceWhenAsked) {
  const std::string dir = test::scratch_dir();
  // 120 fps written with a rounded frame time (as CMU's 0.0083333): read as 120, every 6th frame.
  {
    const TClip c = ramp_clip(61, 120);
    const std::string path = write_file(dir, "r120.bvh", write_bvh(c, 100, "0.0083333"));
    for (bool dec : {false, true}) {
      ImportOptions o = options();
      o.decimate = dec;
      const ImportedMotion m = import_motion(path, o);
      EXPECT_EQ(m.report.source_fps, 120.0);
      ASSERT_EQ(m.frames, 11u);
      for (std::size_t n = 0; n < m.frames; ++n)
        EXPECT_LT(max_diff(&m.joints[n * 66], fk(c, 6 * n).data(), 66), 2e-5);
    }
  }
  // 30 fps: int(30 / 20) = 1 keeps every frame, and says that the clip then plays slower.
  {
    const TClip c = ramp_clip(31, 30);
    const std::string path = write_file(dir, "r30.bvh", write_bvh(c, 100, "0.0333333"));
    ImportOptions o = options();
    o.decimate = true;
    const ImportedMotion m = import_motion(path, o);
    ASSERT_EQ(m.frames, 31u);
    for (std::size_t n = 0; n < m.frames; ++n)
      EXPECT_LT(max_diff(&m.joints[n * 66], fk(c, n).data(), 66), 2e-5);
    bool warned = false;
    for (const auto& w : m.report.warnings)
      warned = warned || w.find("1.5x slower") != std::string::npos;
    EXPECT_TRUE(warned);
  }
  // Below 20 fps decimation is impossible.
  {
    const TClip c = ramp_clip(11, 10);
    const std::string path = write_file(dir, "r10.bvh", write_bvh(c, 100, "0.1"));
    ImportOptions o = options();
    o.decimate = true;
    EXPECT_NE(error_of(path, o).find("below the output rate"), std::string::npos);
    o.decimate = false;
    EXPECT_EQ(import_motion(path, o).frames, 21u);
  }
}

TEST(MocapImport, DropsAnAddedReferencePoseInFrame0) {
  TClip c = ramp_clip(40, 120);
  for (auto& a : c.angles[0]) a = {0, 0, 0};  // a T-pose of whole numbers before the motion
  for (std::size_t t = 1; t < c.frames(); ++t)
    for (std::size_t j = 1; j < c.skel.size(); ++j) c.angles[t][j][(j + 1) % 3] += 35.5;
  const std::string dir = test::scratch_dir();
  const std::string path = write_file(dir, "ref.bvh", write_bvh(c, 100, "0.0083333"));
  ImportOptions o = options();
  o.first_frame = ImportOptions::FirstFrame::kAuto;
  const ImportedMotion m = import_motion(path, o);
  EXPECT_TRUE(m.report.dropped_first);
  ASSERT_EQ(m.frames, 7u);  // source frames 1..39: 38/120 s
  EXPECT_LT(max_diff(&m.joints[0], fk(c, 1).data(), 66), 2e-5);
  EXPECT_LT(max_diff(&m.joints[66], fk(c, 7).data(), 66), 2e-5);
  o.first_frame = ImportOptions::FirstFrame::kKeep;
  const ImportedMotion k = import_motion(path, o);
  EXPECT_FALSE(k.report.dropped_first);
  EXPECT_EQ(k.frames, 7u);
  EXPECT_LT(max_diff(&k.joints[0], fk(c, 0).data(), 66), 2e-5);
  // A motion that starts moving is not a reference pose.
  const TClip plain = ramp_clip(40, 120);
  o.first_frame = ImportOptions::FirstFrame::kAuto;
  EXPECT_FALSE(import_motion(write_file(dir, "plain.bvh", write_bvh(plain, 100, "0.0083333")), o)
                   .report.dropped_first);
}

TEST(MocapImport, UnitsAreGuessedOrTaken) {
  const TClip c = random_clip(3, 5, "ZXY", false);
  const std::string dir = test::scratch_dir();
  const std::string in = write_file(dir, "inches.bvh", write_bvh(c, 1 / 0.0254, "0.05"));
  ImportOptions o = options();
  ImportedMotion m = import_motion(in, o);
  EXPECT_EQ(m.report.units_name, "in");
  EXPECT_LT(max_diff(m.joints.data(), fk(c, 0).data(), 66), 2e-5);
  // Given units are used, with a warning when the legs come out implausible.
  o.units = parse_units("cm");
  m = import_motion(in, o);
  EXPECT_NEAR(m.joints[1], fk(c, 0)[1] * 0.01 / 0.0254, 1e-4);
  ASSERT_FALSE(m.report.warnings.empty());
  EXPECT_NE(m.report.warnings[0].find("are the units right"), std::string::npos);
  EXPECT_DOUBLE_EQ(parse_units("cmu"), 0.0254 / 0.45);
  EXPECT_DOUBLE_EQ(parse_units("0.5"), 0.5);
  EXPECT_THROW(parse_units("furlong"), Error);
  EXPECT_THROW(parse_units("-1"), Error);
}

// --- Joint maps ----------------------------------------------------------------------------------

const char* kAllJoints[] = {
    "pelvis",     "left_hip",    "right_hip",    "spine1",     "left_knee",     "right_knee",
    "spine2",     "left_ankle",  "right_ankle",  "spine3",     "left_foot",     "right_foot",
    "neck",       "left_collar", "right_collar", "head",       "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist",   "right_wrist"};

std::string identity_map_text() {
  std::string s = "# every joint by its own name\n";
  for (const char* j : kAllJoints) s += std::string(j) + "   " + j + "\n";
  return s;
}

TEST(MocapJointMap, ParsesTermsAlternativesQuotesAndComments) {
  std::string text = identity_map_text();
  text += "";
  const JointMap m0 = parse_joint_map(text, "id.map");
  EXPECT_EQ(m0.rules[4].size(), 1u);
  EXPECT_EQ(m0.rules[4][0].a, "left_knee");
  std::string t2;
  for (const char* j : kAllJoints) {
    if (std::string(j) == "left_hip")
      t2 += "left_hip  \"Bip01 L Thigh\" | mix A B 0.25 | along Hips \"Neck 1\" 0.5  # three\n";
    else
      t2 += std::string(j) + " " + j + "\n";
  }
  t2 += "require Hips \"Neck 1\"\n";
  const JointMap m = parse_joint_map(t2, "x.map");
  ASSERT_EQ(m.rules[1].size(), 3u);
  EXPECT_EQ(m.rules[1][0].a, "Bip01 L Thigh");
  EXPECT_EQ(m.rules[1][1].kind, JointMapTerm::Kind::kMix);
  EXPECT_DOUBLE_EQ(m.rules[1][1].w, 0.25);
  EXPECT_EQ(m.rules[1][2].kind, JointMapTerm::Kind::kAlong);
  EXPECT_EQ(m.rules[1][2].b, "Neck 1");
  EXPECT_EQ(m.rules[1][2].str(), "along Hips \"Neck 1\" 0.5");
  EXPECT_EQ(m.required, (std::vector<std::string>{"Hips", "Neck 1"}));
}

TEST(MocapJointMap, RejectsMalformedMapsNamingTheLine) {
  const std::string good = identity_map_text();
  auto err = [](const std::string& t) {
    try {
      parse_joint_map(t, "bad.map");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  EXPECT_NE(err("pelvic Hips\n" + good).find("line 1: unknown HumanML3D joint 'pelvic'"),
            std::string::npos);
  EXPECT_NE(err(good + "pelvis Hips\n").find("already mapped on line"), std::string::npos);
  EXPECT_NE(err("pelvis Hips\n").find("joints not mapped: left_hip"), std::string::npos);
  EXPECT_NE(err(good + "").find("(no error)"), std::string::npos);
  std::string g = good;
  g.replace(g.find("left_hip   left_hip"), 19, "left_hip mix A B 1.5");
  EXPECT_NE(err(g).find("must be a number in [0, 1]"), std::string::npos);
  g = good;
  g.replace(g.find("left_hip   left_hip"), 19, "left_hip mix A B");
  EXPECT_NE(err(g).find("needs two node names and a number"), std::string::npos);
  g = good;
  g.replace(g.find("left_hip   left_hip"), 19, "left_hip \"A B");
  EXPECT_NE(err(g).find("unterminated quoted name"), std::string::npos);
  g = good;
  g.replace(g.find("left_hip   left_hip"), 19, "left_hip A B");
  EXPECT_NE(err(g).find("alternatives are separated by '|'"), std::string::npos);
  g = good;
  g.replace(g.find("left_hip   left_hip"), 19, "left_hip A |");
  EXPECT_NE(err(g).find("expected a node name"), std::string::npos);
  EXPECT_NE(err(good).find("(no error)"), std::string::npos);
}

TEST(MocapJointMap, BuiltInMapsLoadAndUnknownNamesFail) {
  const auto names = builtin_joint_map_names();
  for (const char* n : {"bandai", "cmu", "lafan", "mixamo", "smpl"})
    EXPECT_NE(std::find(names.begin(), names.end(), n), names.end()) << n;
  bool autos = false;
  EXPECT_EQ(resolve_joint_maps("auto", &autos).size(), names.size());
  EXPECT_TRUE(autos);
  EXPECT_EQ(resolve_joint_maps("cmu", &autos).front().name, "cmu");
  EXPECT_FALSE(autos);
  EXPECT_THROW(resolve_joint_maps("no-such-map", &autos), Error);
}

TEST(MocapJointMap, FindsNodesExactlyIgnoringCaseOrAfterAPrefix) {
  SourceAnimation a;
  for (const char* n : {"mixamorig:Hips", "mixamorig:LeftArm", "LeftForeArm", "spine",
                        "Spine_$AssimpFbx$_Rotation", "m_avg_L_Hip", "R_Hip", "x_R_Hip"})
    a.nodes.push_back({n, -1, std::string(n).find("$AssimpFbx$") != std::string::npos});
  EXPECT_EQ(a.find("Hips"), 0);
  EXPECT_EQ(a.find("LeftArm"), 1);
  EXPECT_EQ(a.find("LeftForeArm"), 2);
  EXPECT_EQ(a.find("Spine"), 3);     // case ignored
  EXPECT_EQ(a.find("ForeArm"), -1);  // no separator before it
  EXPECT_EQ(a.find("L_Hip"), 5);
  EXPECT_EQ(a.find("R_Hip"), 6);      // the exact name wins over x_R_Hip
  EXPECT_EQ(a.find("Hip"), -2);       // several
  EXPECT_EQ(a.find("Rotation"), -1);  // helpers are never matched
}

// A CMU-like skeleton (MotionBuilder names): zero-length LHipJoint, LowerBack and Neck joints,
// clavicles (LeftShoulder) exactly on Spine1.
TClip cmu_like() {
  TClip c;
  c.skel = {{"Hips", -1, {0, 0, 0}},
            {"LHipJoint", 0, {0, 0, 0}},
            {"LeftUpLeg", 1, {0.08, -0.10, 0.04}},
            {"LeftLeg", 2, {0.0, -0.40, 0}},
            {"LeftFoot", 3, {0, -0.41, 0}},
            {"LeftToeBase", 4, {0, -0.03, 0.13}},
            {"RHipJoint", 0, {0, 0, 0}},
            {"RightUpLeg", 6, {-0.08, -0.10, 0.04}},
            {"RightLeg", 7, {0.0, -0.40, 0}},
            {"RightFoot", 8, {0, -0.41, 0}},
            {"RightToeBase", 9, {0, -0.03, 0.13}},
            {"LowerBack", 0, {0, 0, 0}},
            {"Spine", 11, {0, 0.115, -0.01}},
            {"Spine1", 12, {0, 0.116, 0}},
            {"Neck", 13, {0, 0, 0}},
            {"Neck1", 14, {0, 0.099, 0.01}},
            {"Head", 15, {0, 0.099, 0}},
            {"LeftShoulder", 13, {0, 0, 0}},
            {"LeftArm", 17, {0.19, 0.068, -0.018}},
            {"LeftForeArm", 18, {0.28, 0, 0}},
            {"LeftHand", 19, {0.20, 0, 0}},
            {"RightShoulder", 13, {0, 0, 0}},
            {"RightArm", 21, {-0.19, 0.068, -0.018}},
            {"RightForeArm", 22, {-0.28, 0, 0}},
            {"RightHand", 23, {-0.20, 0, 0}}};
  for (int t = 0; t < 30; ++t) {
    c.root_pos.push_back({0.01 * t, 0.95, 0.02 * t});
    std::vector<Vec> a(c.skel.size(), Vec{0, 0, 0});
    for (std::size_t j = 0; j < c.skel.size(); ++j)
      a[j] = {3.0 * std::sin(0.1 * t + static_cast<double>(j)), 2.5 * std::cos(0.2 * t), 1.5};
    c.angles.push_back(a);
    c.local.push_back(a);
  }
  return c;
}

TEST(MocapJointMap, CmuSkeletonGetsNoZeroLengthBones) {
  const TClip c = cmu_like();
  const std::string dir = test::scratch_dir();
  const std::string path =
      write_file(dir, "cmu_like.bvh", write_bvh(c, 1 / (0.0254 / 0.45), "0.05"));
  ImportOptions o = options("auto");
  const ImportedMotion m = import_motion(path, o);
  EXPECT_EQ(m.report.map, "cmu");
  EXPECT_EQ(m.report.units_name, "cmu");
  ASSERT_EQ(m.frames, c.frames());
  EXPECT_NE(m.report.notes.at(0).find("joint map auto: 'cmu' (pelvis=Hips"), std::string::npos);
  // Every bone has a length; the collar is halfway along the clavicle; spine3 is on the spine.
  const Skeleton& sk = Skeleton::humanml3d();
  const std::vector<double> want = fk(c, 0);
  auto src = [&](std::size_t node) {
    return Vec{want[3 * node], want[3 * node + 1], want[3 * node + 2]};
  };
  for (std::size_t j = 1; j < 22; ++j) {
    const double* a = &m.joints[3 * j];
    const double* b = &m.joints[3 * static_cast<std::size_t>(sk.parents[j])];
    EXPECT_GT(std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]), 0.01) << sk.names[j];
  }
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(m.joints[3 * 13 + k], 0.5 * (src(13)[k] + src(18)[k]), 1e-5);  // collar
  // spine3 at 0.60224 of the path Hips-Spine-Spine1-Neck1 (zero-length joints add nothing).
  const Vec h = src(0), s = src(12), s1 = src(13), n1 = src(15);
  auto dist = [](Vec a, Vec b) { return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]); };
  const double L = dist(h, s) + dist(s, s1) + dist(s1, n1), at = 0.60224 * L - dist(h, s);
  ASSERT_GT(at, 0);
  ASSERT_LT(at, dist(s, s1));
  for (int k = 0; k < 3; ++k)
    EXPECT_NEAR(m.joints[3 * 9 + k], s[k] + at / dist(s, s1) * (s1[k] - s[k]), 1e-5);
  // The encoder takes it (it divides by every bone's length).
  const std::vector<double> f = encode(m.joints, m.frames, sk);
  for (double v : f) ASSERT_TRUE(std::isfinite(v));

  // A user map that reuses Spine1 for spine3 and puts the collar on the clavicle joint (which
  // sits on Spine1) would make a zero-length bone: the collar falls back to its next alternative,
  // and without one the import fails, saying why.
  auto user_map = [&](const std::string& collar) {
    const JointMap cmu = resolve_joint_maps("cmu", nullptr).front();
    std::string text;
    for (std::size_t j = 0; j < 22; ++j) {
      text += sk.names[j] + " ";
      if (j == 3)
        text += "along Hips Spine 0.5";
      else if (j == 6)
        text += "Spine";
      else if (j == 9)
        text += "Spine1";
      else if (j == 13)
        text += collar;
      else
        for (std::size_t k = 0; k < cmu.rules[j].size(); ++k)
          text += (k ? " | " : "") + cmu.rules[j][k].str();
      text += "\n";
    }
    ImportOptions u;
    u.maps = {parse_joint_map(text, "user.map")};
    u.first_frame = ImportOptions::FirstFrame::kKeep;
    return u;
  };
  EXPECT_EQ(import_motion(path, user_map("LeftShoulder | mix LeftShoulder LeftArm 0.5"))
                .report.matched[13],
            "mix LeftShoulder LeftArm 0.5");
  const std::string e = error_of(path, user_map("LeftShoulder"));
  EXPECT_NE(e.find("cmu_like.bvh: joint map 'user.map' cannot place left_collar ('LeftShoulder' "
                   "is where spine3 is (a zero-length bone))"),
            std::string::npos)
      << e;
}

TEST(MocapJointMap, AutoReportsWhatFitsNothing) {
  TClip c = random_clip(3, 3, "ZXY", false);
  c.skel[20].name = "palm";
  const std::string dir = test::scratch_dir();
  const std::string path = write_file(dir, "odd.bvh", write_bvh(c, 100, "0.05"));
  const std::string e = error_of(path, options("auto"));
  EXPECT_NE(e.find("odd.bvh: no built-in joint map fits"), std::string::npos) << e;
  EXPECT_NE(e.find("the closest, 'smpl', cannot place left_wrist (no node 'left_wrist'; no node "
                   "'L_Wrist')"),
            std::string::npos)
      << e;
}

// --- Malformed files -----------------------------------------------------------------------------

TEST(MocapErrors, MalformedBvhFilesGetCleanErrors) {
  const TClip c = random_clip(4, 9, "ZXY", false);
  const std::string good = write_bvh(c, 100, "0.05");
  const std::string dir = test::scratch_dir();
  const std::string hier = good.substr(0, good.find("MOTION"));
  const std::string motion = good.substr(good.find("MOTION"));
  std::vector<std::string> lines;
  for (std::size_t p = 0, q; p < motion.size(); p = q + 1) {
    q = motion.find('\n', p);
    if (q == std::string::npos) q = motion.size();
    lines.push_back(motion.substr(p, q - p));
  }
  // lines: MOTION, Frames:, Frame Time:, 4 data lines
  auto with_data = [&](const std::vector<std::string>& data, const std::string& frames = "4") {
    std::string s = hier + "MOTION\nFrames: " + frames + "\nFrame Time: 0.05\n";
    for (const auto& l : data) s += l + "\n";
    return s;
  };
  std::vector<std::string> d(lines.begin() + 3, lines.begin() + 7);
  auto replace_value = [](std::string l, std::size_t k, const std::string& v) {
    std::size_t p = 0;
    for (std::size_t i = 0; i < k; ++i) p = l.find(' ', p) + 1;
    return l.substr(0, p) + v + l.substr(l.find(' ', p));
  };
  std::string rotated = good;
  rotated.replace(rotated.find("Zrotation Xrotation Yrotation"), 9, "Zrotatoin");
  std::string seven = good;
  seven.replace(seven.find("CHANNELS 3"), 10, "CHANNELS 7");
  std::string pos_only = good;
  pos_only.replace(pos_only.find("CHANNELS 3 Zrotation Xrotation Yrotation"), 40,
                   "CHANNELS 3 Xposition Yposition Zposition");
  std::string no_wrist = good;
  for (std::size_t p; (p = no_wrist.find("left_wrist")) != std::string::npos;)
    no_wrist.replace(p, 10, "left_palm_");
  std::string no_motion = hier;
  std::vector<std::string> d_nan = d, d_short = d, d_long = d;
  d_nan[2] = replace_value(d_nan[2], 5, "nan");
  d_short[1] = d_short[1].substr(0, d_short[1].rfind(' '));
  d_long[3] += " 1.0";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"", "the file is empty"},
      {"HIERARCH\n", "not a BVH file"},
      {with_data({}, "0"), "no frames (Frames: 0)"},
      {with_data(d, "2.5"), "frame count must be a whole number"},
      {with_data(d_nan), "line " /* the data line */},
      {with_data(d_nan), "value 6 (pelvis Yrotation) is NaN"},
      {with_data(d_short), "frame 1 has 68 values, the hierarchy has 69 channels"},
      {with_data(d_long), "frame 3 has 70 values"},
      {with_data({d[0], d[1]}), "truncated: 4 frames declared, 2 data lines found"},
      {with_data({d[0], d[1], d[2], d[3], d[3]}), "more data lines than the 4 frames"},
      {with_data({d[0], d[1], d[2], replace_value(d[3], 2, "x")}), "'x' is not a number"},
      {rotated, "unknown channel 'Zrotatoin'"},
      {seven, "channel count must be an integer from 0 to 6"},
      {pos_only, "position channels are supported only together with all three rotations"},
      {no_motion, "expected 'MOTION'"},
      {hier + "MOTION\nFrames: 4\nFrame Time: 0\n", "the frame time must be positive"},
      {no_wrist,
       "joint map 'smpl' cannot place left_wrist (no node 'left_wrist'; no node 'L_Wrist')"},
  };
  int k = 0;
  for (const auto& [text, want] : cases) {
    const std::string path = write_file(dir, "bad" + std::to_string(k++) + ".bvh", text);
    const std::string e = error_of(path, options());
    EXPECT_NE(e.find(path + ": "), std::string::npos) << "no file name in: " << e;
    EXPECT_NE(e.find(want), std::string::npos) << "expected '" << want << "' in: " << e;
  }
  // Not a file assimp reads, and a missing file.
  const std::string junk = write_file(dir, "junk.fbx", "this is not an FBX file at all\n");
  EXPECT_NE(error_of(junk, options()).find(junk + ": cannot import (assimp)"), std::string::npos);
  EXPECT_NE(error_of(dir + "/missing.bvh", options()).find("missing.bvh"), std::string::npos);
}

// --- The real capture files ----------------------------------------------------------------------

struct Plausible {
  double min_ratio = 1e9, max_ratio = 0;
};

Plausible bone_ratios(const ImportedMotion& m) {
  const Skeleton& sk = Skeleton::humanml3d();
  Plausible p;
  for (std::size_t j = 1; j < 22; ++j) {
    const double* a = &m.joints[3 * j];
    const double* b = &m.joints[3 * static_cast<std::size_t>(sk.parents[j])];
    const double r = std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]) / sk.target_lengths[j];
    p.min_ratio = std::min(p.min_ratio, r);
    p.max_ratio = std::max(p.max_ratio, r);
  }
  return p;
}

// Encodes, decodes, and checks feet on the floor and frame 0 facing +Z (toes forward).
void check_encodes(const ImportedMotion& m, const std::string& what) {
  const Skeleton& sk = Skeleton::humanml3d();
  const std::vector<double> f = encode(m.joints, m.frames, sk);
  std::vector<double> g((m.frames - 1) * 66);
  decode(f.data(), m.frames - 1, 22, g.data());
  double feet = 1e9;
  for (std::size_t t = 0; t + 1 < m.frames; ++t)
    for (int j : {7, 8, 10, 11}) feet = std::min(feet, g[t * 66 + 3 * j + 1]);
  EXPECT_NEAR(feet, 0, 2e-3) << what;
  const double toes_z = g[3 * 10 + 2] - g[3 * 7 + 2] + g[3 * 11 + 2] - g[3 * 8 + 2];
  const double toes_x = g[3 * 10] - g[3 * 7] + g[3 * 11] - g[3 * 8];
  EXPECT_GT(toes_z, 2 * std::fabs(toes_x)) << what << ": frame 0 does not face +Z";
}

TEST(MocapReference, CmuMotionBuilderBvh) {
  H3D_REQUIRE_REFERENCE();
  const std::string p = test::reference_dir() + "/bvh/cmu-motionbuilder/01_01.bvh";
  ImportOptions o = options("auto");
  o.first_frame = ImportOptions::FirstFrame::kAuto;
  const ImportedMotion m = import_motion(p, o);
  EXPECT_EQ(m.report.map, "cmu");
  EXPECT_EQ(m.report.units_name, "cmu");
  EXPECT_EQ(m.report.up, 'y');
  EXPECT_EQ(m.report.source_fps, 120.0);
  EXPECT_TRUE(m.report.dropped_first);  // the added T-pose
  EXPECT_EQ(m.frames, 459u);            // (2752 - 2) / 120 s at 20 fps, + 1
  const Plausible r = bone_ratios(m);
  EXPECT_GT(r.min_ratio, 0.5);
  EXPECT_LT(r.max_ratio, 1.6);
  check_encodes(m, "01_01");
}

TEST(MocapReference, Cmu3dsMaxBvhUsesTheOtherNames) {
  H3D_REQUIRE_REFERENCE();
  const std::string p = test::reference_dir() + "/bvh/cmu-3dsmax/131_01.bvh";
  const ImportedMotion m = import_motion(p, options("cmu"));
  EXPECT_EQ(m.report.matched[16], "LeftShoulder");  // the upper arm in this naming
  EXPECT_EQ(m.report.matched[13], "mix LeftCollar LeftShoulder 0.5");
  EXPECT_EQ(m.report.matched[1], "LeftHip");
  EXPECT_EQ(m.frames, 166u);
  const Plausible r = bone_ratios(m);
  EXPECT_GT(r.min_ratio, 0.5);
  EXPECT_LT(r.max_ratio, 1.6);
  check_encodes(m, "131_01");
}

TEST(MocapReference, CmuFbxRootRotatedAndScaledCurvesOnTheirOwnTimes) {
  H3D_REQUIRE_REFERENCE();
  const std::string p = test::reference_dir() + "/bvh/cmu-fbx/07_01_cmu.fbx";
  ImportOptions o = options("auto");
  o.first_frame = ImportOptions::FirstFrame::kAuto;
  const ImportedMotion m = import_motion(p, o);
  EXPECT_EQ(m.report.map, "cmu");
  EXPECT_EQ(m.report.up, 'y');  // the root's -90 deg about X already turns it Y up
  EXPECT_EQ(m.report.source_fps, 120.0);
  EXPECT_EQ(m.frames, 53u);
  const Plausible r = bone_ratios(m);
  EXPECT_GT(r.min_ratio, 0.5);
  EXPECT_LT(r.max_ratio, 1.6);
  check_encodes(m, "07_01_cmu.fbx");
}

TEST(MocapReference, BandaiBvhAt30FpsWithSixChannelsEverywhere) {
  H3D_REQUIRE_REFERENCE();
  const std::string p = test::reference_dir() + "/bvh/bandai/dataset-1_byebye_normal_001.bvh";
  const ImportedMotion m = import_motion(p, options("auto"));
  EXPECT_EQ(m.report.map, "bandai");
  EXPECT_EQ(m.report.units_name, "cm");
  EXPECT_EQ(m.report.source_fps, 30.0);
  EXPECT_EQ(m.frames, 81u);  // 120 / 30 s at 20 fps, + 1
  const Plausible r = bone_ratios(m);
  EXPECT_GT(r.min_ratio, 0.5);
  EXPECT_LT(r.max_ratio, 1.6);
  check_encodes(m, "bandai byebye");
}

}  // namespace
