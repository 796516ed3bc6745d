// BVH export: Euler conventions, the file's structure, export -> import round trips (bundled
// motions, HumanML3D reference clips) within 1e-4 m, non-rigid clips reported, bad input.

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "converters/bvh_export.hpp"
#include "converters/mocap.hpp"
#include "converters/skeleton.hpp"
#include "converters/synth.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;
using namespace h3d::converters;

namespace {

const char* kOrders[] = {"XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"};

double max_diff(const double* a, const double* b, std::size_t n) {
  double m = 0;
  for (std::size_t i = 0; i < n; ++i) m = std::max(m, std::fabs(a[i] - b[i]));
  return m;
}

TEST(BvhEuler, MatrixToEulerInvertsEveryOrderIncludingGimbalLock) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-180, 180), v(-90, 90);
  for (const char* o : kOrders) {
    for (int k = 0; k < 300; ++k) {
      double a[3] = {u(rng), v(rng), u(rng)};
      if (k % 10 == 0) a[1] = k % 20 ? 90 : -90;  // the middle angle at the lock
      double R[9], b[3], R2[9];
      euler_to_matrix(o, a, R);
      matrix_to_euler(o, R, b);
      EXPECT_LE(std::fabs(b[1]), 90 + 1e-9);
      euler_to_matrix(o, b, R2);
      EXPECT_LT(max_diff(R, R2, 9), 1e-9) << o << " " << a[0] << " " << a[1] << " " << a[2];
    }
  }
  // The BVH convention: channels multiply in the order listed, R = Rz Rx Ry for ZXY.
  const double a[3] = {90, 0, 0};
  double R[9];
  euler_to_matrix("ZXY", a, R);
  EXPECT_NEAR(R[3], 1, 1e-12);  // Rz(90) takes x to y
}

std::vector<double> load_synth(const std::string& id, std::size_t& frames) {
  for (const auto& m : load_motions(default_motion_dir()))
    if (m.id == id) return synthesize(m, frames);
  ADD_FAILURE() << "no bundled motion " << id;
  return {};
}

ImportedMotion reimport(const std::string& text, const std::string& dir, const std::string& name) {
  const std::string p = dir + "/" + name;
  std::ofstream(p, std::ios::binary) << text;
  ImportOptions o;
  o.maps = resolve_joint_maps("auto", &o.auto_select);
  return import_motion(p, o);
}

TEST(BvhExport, WritesTheHumanML3DSkeleton) {
  std::size_t T = 0;
  const std::vector<double> j = load_synth("h3d_raise_right_arm", T);
  ASSERT_GT(T, 10u);
  BvhExportReport rep;
  const std::string text = export_bvh(j.data(), T, {}, &rep);
  const BvhInfo info = inspect_bvh(text, "export");
  std::vector<std::string> names = info.joints, want = Skeleton::humanml3d().names;
  std::sort(names.begin(), names.end());
  std::sort(want.begin(), want.end());
  EXPECT_EQ(names, want);  // in depth-first order in the file
  EXPECT_EQ(info.joints[4], "left_foot");
  EXPECT_EQ(info.frames, T);
  EXPECT_DOUBLE_EQ(info.frame_time, 0.05);
  EXPECT_EQ(info.total_channels, 6u + 21u * 3u);
  EXPECT_EQ(info.channels[0][3], "Zrotation");
  EXPECT_EQ(info.channels[1], (std::vector<std::string>{"Zrotation", "Xrotation", "Yrotation"}));
  std::size_t ends = 0;
  for (std::size_t p = 0; (p = text.find("End Site", p)) != std::string::npos; ++p) ++ends;
  EXPECT_EQ(ends, 5u);  // feet, head, wrists
  EXPECT_EQ(text.find("-0.000000"), std::string::npos);
  EXPECT_LT(rep.max_error, 1e-9);
  EXPECT_TRUE(rep.warnings.empty());
  // Offsets are the clip's bone lengths, in cm: the left shin (knee -> ankle) is 43.2433 cm.
  EXPECT_NE(text.find("OFFSET 0.000000 -43.243300 0.000000"), std::string::npos);
}

TEST(BvhExport, RoundTripsTheBundledMotions) {
  const std::string dir = test::scratch_dir();
  const std::vector<std::pair<std::string, double>> variants = {
      {"ZXY", 0.01}, {"ZYX", 1.0}, {"XYZ", 0.01}, {"YXZ", 0.001}};
  std::size_t v = 0;
  for (const auto& m : load_motions(default_motion_dir())) {
    std::size_t T = 0;
    std::vector<double> j = synthesize(m, T);
    // Turned and moved, so that heading crosses 180 degrees and the root is away from 0.
    for (std::size_t k = 0; k < j.size(); k += 3) {
      const double x = j[k], z = j[k + 2];
      j[k] = -x + 1.5;
      j[k + 2] = -z - 2.0;
    }
    BvhExportOptions o;
    o.order = variants[v % variants.size()].first;
    o.units = variants[v % variants.size()].second;
    ++v;
    BvhExportReport rep;
    const std::string text = export_bvh(j.data(), T, o, &rep);
    EXPECT_LT(rep.max_error, 1e-9) << m.id;
    const ImportedMotion back = reimport(text, dir, m.id + ".bvh");
    EXPECT_EQ(back.report.map, "smpl");
    ASSERT_EQ(back.frames, T) << m.id;
    EXPECT_LT(max_diff(back.joints.data(), j.data(), j.size()), 1e-4)
        << m.id << " order " << o.order << " units " << o.units;
  }
}

TEST(BvhExport, RoundTripsTheReferenceClips) {
  H3D_REQUIRE_REFERENCE();
  const std::string dir = test::scratch_dir();
  const std::string nj = test::reference_dir() + "/humanml3d/new_joints";
  std::size_t n = 0;
  for (const std::string& f : files::find_below(nj, ".npy")) {
    const npy::Array<double> a = npy::load<double>(f);
    const std::size_t T = a.dim(0);
    BvhExportReport rep;
    const std::string text = export_bvh(a.data.data(), T, {}, &rep);
    EXPECT_LT(rep.max_error, 1e-5) << f;  // float32 clips: bones agree to ~1e-7
    const ImportedMotion back = reimport(text, dir, files::stem(f) + ".bvh");
    ASSERT_EQ(back.frames, T) << f;
    EXPECT_LT(max_diff(back.joints.data(), a.data.data(), a.size()), 1e-4) << f;
    ++n;
  }
  EXPECT_GT(n, 0u);
}

TEST(BvhExport, ReportsClipsItCannotReproduce) {
  std::size_t T = 0;
  std::vector<double> j = load_synth("h3d_squat", T);
  std::mt19937 rng(1);
  std::normal_distribution<double> g(0, 0.01);
  for (double& x : j) x += g(rng);  // bones that change length: no fixed skeleton fits
  BvhExportReport rep;
  export_bvh(j.data(), T, {}, &rep);
  EXPECT_GT(rep.max_error, 1e-3);
  ASSERT_EQ(rep.warnings.size(), 1u);
  EXPECT_NE(rep.warnings[0].find("reproduces the positions within"), std::string::npos);
}

TEST(BvhExport, RejectsBadInput) {
  std::vector<double> j(66, 0.1);
  EXPECT_THROW(export_bvh(j.data(), 0, {}), Error);
  j[10] = NAN;
  try {
    export_bvh(j.data(), 1, {});
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("contains NaN (first at frame 0)"), std::string::npos);
  }
  BvhExportOptions o;
  o.order = "XXY";
  std::string why;
  EXPECT_FALSE(o.IsValid(&why));
  o = {};
  o.fps = 0;
  EXPECT_FALSE(o.IsValid(&why));
  o = {};
  o.units = -1;
  EXPECT_FALSE(o.IsValid(&why));
}

}  // namespace
