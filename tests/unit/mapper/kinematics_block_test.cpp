// The block forward kinematics (8 frames at once, its own sines and cosines; the network mapper's
// summary) against forward_kinematics(): its sine and cosine within an ulp of libm's (to 100 rad;
// 2 to 1e5), its frames within 1e-15 of the scalar path's for NAO and for a model with what NAO
// lacks (origins with a rotation, a prismatic joint, a base link that is not the root), the block's
// closest pairs against the scalar search, and the network mapper's results equal with the block
// path on and off.

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "converters/synth.hpp"
#include "formats/error.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/clip_mapper.hpp"
#include "mapper/collision.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"
#include "mapper/src/kinematics_block.hpp"
#include "tests/unit/mapper/joint_maps.hpp"

using namespace h3d;
using namespace h3d::mapper;

namespace {

// |a - b| in units of the last place of b.
double ulps(double a, double b) {
  const double u = std::nextafter(std::abs(b), HUGE_VAL) - std::abs(b);
  return std::abs(a - b) / u;
}

// Every entry of X_BL within tol of the scalar path's.
void expect_frames_near(const FkData<double>& got, const FkData<double>& want, double tol) {
  ASSERT_EQ(got.X_BL.size(), want.X_BL.size());
  for (std::size_t l = 0; l < want.X_BL.size(); ++l) {
    EXPECT_LE((got.X_BL[l].R - want.X_BL[l].R).cwiseAbs().maxCoeff(), tol) << "link " << l;
    EXPECT_LE((got.X_BL[l].p - want.X_BL[l].p).cwiseAbs().maxCoeff(), tol) << "link " << l;
  }
}

std::vector<int> all_links(const RobotModel& m) {
  std::vector<int> all(m.links().size());
  for (std::size_t l = 0; l < all.size(); ++l) all[l] = static_cast<int>(l);
  return all;
}

std::vector<double> random_angles(const RobotModel& m, std::size_t frames, std::mt19937& rng) {
  std::vector<double> q(frames * m.dof());
  for (std::size_t f = 0; f < frames; ++f)
    for (std::size_t i = 0; i < m.dof(); ++i) {
      const auto k = static_cast<Eigen::Index>(i);
      std::uniform_real_distribution<double> u(m.lower()[k], m.upper()[k]);
      q[f * m.dof() + i] = f % 5 == 4 ? (i % 2 ? m.lower()[k] : m.upper()[k]) : u(rng);
    }
  return q;
}

// Each n from 1 to 8 frames, rows `stride` apart, against forward_kinematics() frame by frame.
void check_model(const RobotModel& m, std::mt19937& rng) {
  const std::size_t stride = m.dof() + 3;
  for (std::size_t n = 1; n <= 8; ++n) {
    SCOPED_TRACE("frames " + std::to_string(n));
    const std::vector<double> rows = random_angles(m, n, rng);
    std::vector<double> q(n * stride, 99.0);  // padding between the rows: never read
    for (std::size_t f = 0; f < n; ++f)
      std::copy(rows.begin() + static_cast<long>(f * m.dof()),
                rows.begin() + static_cast<long>((f + 1) * m.dof()),
                q.begin() + static_cast<long>(f * stride));
    detail::FkBlock block;
    detail::forward_kinematics_block(m, q.data(), stride, n, block);
    for (std::size_t f = 0; f < n; ++f) {
      FkData<double> got, want;
      detail::block_frame(block, f, all_links(m), got);
      forward_kinematics(m, q.data() + f * stride, want);
      expect_frames_near(got, want, 1e-15);
    }
  }
}

const char* kOdd = R"(<?xml version="1.0"?>
<robot name="odd">
  <link name="root"/>
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="tip"/>
  <joint name="fix" type="fixed"><parent link="root"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.7 1.1"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2" rpy="0.5 0.1 -0.4"/><axis xyz="1 2 -2"/>
    <limit lower="-3" upper="3" velocity="2" effort="1"/></joint>
  <joint name="slide" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0" rpy="0 0.2 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-0.2" upper="0.4" velocity="2" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l2"/><child link="tip"/>
    <origin xyz="0 0.1 0" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-2" upper="2" velocity="2" effort="1"/></joint>
</robot>)";

// The odd model: a fixed first joint with a rotated origin, a general axis, a prismatic joint, a
// negative coordinate axis, and the base link one joint below the root.
RobotModel odd_model() {
  return RobotModel::from_urdf_string(
      kOdd, "odd.urdf", testing_maps::tip_limbs_map("odd", {"j1", "slide", "j2"}));
}

// Restores the block path's cap at the end of a scope.
struct BlockCap {
  int before;
  explicit BlockCap(int level) : before(detail::limit_fk_block(level)) {}
  ~BlockCap() { detail::limit_fk_block(before); }
};

}  // namespace

TEST(KinematicsBlock, SineAndCosineWithinAnUlpOfLibm) {
  if (detail::fk_block_lanes() == 0) GTEST_SKIP() << "no block path on this processor";
  std::vector<double> xs = {0.0,        -0.0,     1e-300,  -1e-300, 1e-9, 0.5,
                            M_PI_4,     -M_PI_4,  M_PI_2,  -M_PI_2, M_PI, -M_PI,
                            3 * M_PI_2, 2 * M_PI, 99999.0, -99999.0};
  for (double x = -10; x <= 10; x += 1.0 / 1024) xs.push_back(x);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> near(-100, 100), wide(-1e5, 1e5);
  for (int k = 0; k < 20000; ++k) xs.push_back(near(rng));
  const std::size_t n_near = xs.size();  // within 1 ulp up to here, 2 beyond (to 1e5)
  for (int k = 0; k < 20000; ++k) xs.push_back(wide(rng));
  while (xs.size() % 8) xs.push_back(0.25);
  double worst = 0;
  for (std::size_t i = 0; i < xs.size(); i += 8) {
    double s[8], c[8];
    detail::sin_cos8(xs.data() + i, s, c);
    for (std::size_t k = 0; k < 8; ++k) {
      const double x = xs[i + k];
      // Within an ulp of libm's, or of the value where it is tiny (near a zero of sin or cos the
      // reduced argument's last bits decide the result's).
      const double es = std::sin(x), ec = std::cos(x);
      const double ds = std::abs(es) > 1e-8 ? ulps(s[k], es) : std::abs(s[k] - es) / 1e-24;
      const double dc = std::abs(ec) > 1e-8 ? ulps(c[k], ec) : std::abs(c[k] - ec) / 1e-24;
      const double tol = i + k < n_near ? 1.0 : 2.0;
      if (i + k < n_near) worst = std::max({worst, ds, dc});
      EXPECT_LE(ds, tol) << "sin " << x << ": " << s[k] << " against " << es;
      EXPECT_LE(dc, tol) << "cos " << x << ": " << c[k] << " against " << ec;
    }
  }
  // Beyond 1e5 rad, NaN and infinity: libm's own values.
  const double far[8] = {1e6, -3e7, 1e300, HUGE_VAL, -HUGE_VAL, std::nan(""), 123456.5, 1e5};
  double s[8], c[8];
  detail::sin_cos8(far, s, c);
  for (int k = 0; k < 7; ++k) {
    if (std::isnan(std::sin(far[k]))) {
      EXPECT_TRUE(std::isnan(s[k]) && std::isnan(c[k])) << far[k];
    } else {
      EXPECT_EQ(s[k], std::sin(far[k])) << far[k];
      EXPECT_EQ(c[k], std::cos(far[k])) << far[k];
    }
  }
  RecordProperty("worst_ulps", std::to_string(worst));
}

TEST(KinematicsBlock, FramesAreTheScalarPathsWithin1e15) {
  if (detail::fk_block_lanes() == 0) GTEST_SKIP() << "no block path on this processor";
  std::mt19937 rng(11);
  {
    SCOPED_TRACE("NAO");
    check_model(RobotModel::nao(), rng);
  }
  {
    SCOPED_TRACE("odd model");
    const RobotModel odd = odd_model();
    ASSERT_NE(odd.base_link(), odd.root_link());
    check_model(odd, rng);
  }
  // Capped off there is no block path, and asking for one is an error (callers use
  // forward_kinematics() then: NetworkMapperGivesTheSameResultsEitherWay).
  const BlockCap off(0);
  EXPECT_EQ(detail::fk_block_lanes(), 0u);
  const RobotModel& m = RobotModel::nao();
  const std::vector<double> q = random_angles(m, 1, rng);
  detail::FkBlock block;
  EXPECT_THROW(detail::forward_kinematics_block(m, q.data(), m.dof(), 1, block), Error);
}

TEST(KinematicsBlock, NetworkMapperGivesTheSameResultsEitherWay) {
  // The network's angles and the collision guard's do not use the block path; the summary's NPR
  // and closest pairs agree to rounding, the guard re-solves the same frames.
  const AngleNet net = AngleNet::load(default_model_path());
  const RobotModel& m = RobotModel::nao();
  const auto motions = converters::load_motions(converters::default_motion_dir());
  MappingSetup setup;
  setup.use_net = true;
  setup.net = &net;
  setup.per_frame_json = true;  // every frame's closest pair exactly
  std::size_t guarded = 0;
  for (std::size_t k = 0; k < motions.size(); k += 4) {
    std::size_t T = 0;
    const std::vector<double> j = converters::synthesize(motions[k], T);
    const std::vector<double> spec = limb_spec(j, T, SpecOptions{});
    std::vector<double> q_on(T * m.dof()), q_off(T * m.dof());
    IkClipSummary on, off;
    {
      ClipMapper cm(m, setup);
      cm.map(spec.data(), T, q_on.data(), on);
    }
    {
      const BlockCap cap(0);
      ClipMapper cm(m, setup);
      cm.map(spec.data(), T, q_off.data(), off);
    }
    SCOPED_TRACE(motions[k].id);
    EXPECT_EQ(q_on, q_off);
    EXPECT_EQ(on.guarded_frames, off.guarded_frames);
    ASSERT_EQ(on.frames.size(), off.frames.size());
    for (std::size_t t = 0; t < T; ++t) {
      // The NPR's rotation errors are angles (acos): near zero an ulp of a frame becomes 1e-8 rad.
      EXPECT_NEAR(on.frames[t].npr.total, off.frames[t].npr.total, 1e-9) << t;
      EXPECT_NEAR(on.frames[t].min_distance, off.frames[t].min_distance, 1e-14) << t;
    }
    guarded += on.guarded_frames;
  }
  RecordProperty("guarded_frames", std::to_string(guarded));
}

TEST(KinematicsBlock, BlockClosestPairsAreTheScalarSearchs) {
  // SelfCollision::min_distance8 on a block's lanes against min_distance() on each frame's
  // frames taken from the same block: the same values within 1e-16 m (the end points' products
  // are summed in Eigen's order, not always its bits), with and without a bound, in contact and far
  // from it, for blocks of 1 to 8 frames; and on the path of processors without AVX-512 (frame by
  // frame), the scalar search's values to the bit.
  if (detail::fk_block_lanes() == 0) GTEST_SKIP() << "no block path on this processor";
  const RobotModel& m = RobotModel::nao();
  const SelfCollision sc(m);
  std::mt19937 rng(5);
  const std::vector<int> all = all_links(m);
  int contacts = 0;
  for (int rep = 0; rep < 300; ++rep) {
    const std::size_t n = 1 + static_cast<std::size_t>(rep % 8);
    const std::vector<double> q = random_angles(m, n, rng);
    detail::FkBlock block;
    detail::forward_kinematics_block(m, q.data(), m.dof(), n, block);
    for (const double below : {std::numeric_limits<double>::infinity(), 0.0, 0.01, -0.005}) {
      double got[8], scalar[8];
      sc.min_distance8(block.X.data()->v[0], n, below, got);
      {  // the path of processors without AVX-512: frame by frame, the scalar search's own values
        const int before = detail::limit_collision_vectors(0);
        sc.min_distance8(block.X.data()->v[0], n, below, scalar);
        detail::limit_collision_vectors(before);
      }
      FkData<double> fk;
      for (std::size_t f = 0; f < n; ++f) {
        detail::block_frame(block, f, all, fk);
        const double want = sc.min_distance(fk, below);
        EXPECT_NEAR(got[f], want, 1e-16) << rep << " " << f << " below " << below;
        const int before = detail::limit_collision_vectors(0);
        EXPECT_EQ(scalar[f], sc.min_distance(fk, below)) << rep << " " << f << " below " << below;
        detail::limit_collision_vectors(before);
        contacts += below > 1e9 && want < 0;
      }
    }
  }
  EXPECT_GT(contacts, 50);
}
