// ClipMapper: the IK path is IkSolver::solve_clip's; the network path's angles are within the
// limits and its summary is the NPR of those angles; IK refinement of the network's angles lowers
// the error.

#include <gtest/gtest.h>
#include <algorithm>
#include <cmath>
#include <random>

#include "converters/synth.hpp"
#include "formats/error.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/clip_mapper.hpp"
#include "mapper/collision.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/npr.hpp"

using namespace h3d;
using namespace h3d::mapper;

namespace {

// The spec of the first bundled synth motion (paper mode).
std::vector<double> synth_spec(std::size_t& T) {
  const auto motions = converters::load_motions(converters::default_motion_dir());
  const std::vector<double> j = converters::synthesize(motions.at(0), T);
  return limb_spec(j, T, SpecOptions{});
}

double mean_npr(const IkClipSummary& s) {
  double m = 0;
  for (const auto& f : s.frames) m += f.npr.total / static_cast<double>(s.frames.size());
  return m;
}

}  // namespace

TEST(ClipMapper, IkPathIsTheSolversClip) {
  std::size_t T = 0;
  const std::vector<double> spec = synth_spec(T);
  const RobotModel& m = RobotModel::nao();
  MappingSetup setup;
  ClipMapper cm(m, setup);
  std::vector<double> q(T * m.dof()), q2(T * m.dof());
  IkClipSummary s, s2;
  cm.map(spec.data(), T, q.data(), s);
  IkSolver(m, setup.ik).solve_clip(spec.data(), T, q2.data(), s2);
  EXPECT_EQ(q, q2);
  EXPECT_EQ(s.frames.size(), T);
  EXPECT_DOUBLE_EQ(s.mean.total, s2.mean.total);
}

TEST(ClipMapper, NetworkWithoutModelThrows) {
  MappingSetup setup;
  setup.use_net = true;
  EXPECT_THROW(ClipMapper(RobotModel::nao(), setup), Error);
}

TEST(ClipMapper, NetworkAnglesWithinLimitsAndSummaryIsTheirNpr) {
  const AngleNet net = AngleNet::load(default_model_path());
  std::size_t T = 0;
  const std::vector<double> spec = synth_spec(T);
  const RobotModel& m = RobotModel::nao();
  MappingSetup setup;
  setup.use_net = true;
  setup.net = &net;
  ClipMapper cm(m, setup);
  std::vector<double> q(T * m.dof());
  IkClipSummary s;
  cm.map(spec.data(), T, q.data(), s);
  ASSERT_EQ(s.frames.size(), T);
  FkData<double> fk;
  double pred[28];
  const auto lengths = limb_lengths(m);
  for (std::size_t t = 0; t < T; ++t) {
    for (std::size_t i = 0; i < m.dof(); ++i) {
      const Eigen::Index k = static_cast<Eigen::Index>(i);
      EXPECT_GE(q[t * m.dof() + i], m.lower()[k]);
      EXPECT_LE(q[t * m.dof() + i], m.upper()[k]);
    }
    robot_spec(m, q.data() + t * m.dof(), fk, pred);
    // To 1e-9: the summary's forward kinematics is the block path's where the processor has
    // AVX-512 (within 1e-15 of forward_kinematics()), and the NPR's rotation errors are angles
    // (acos): near zero an ulp of a frame becomes 1e-8 rad.
    EXPECT_NEAR(s.frames[t].npr.total, npr_report(pred, spec.data() + t * 28, lengths).total,
                1e-9);
  }
  // Refinement from the network's angles: lower error, still within the limits.
  setup.refine_iterations = 30;
  ClipMapper refined(m, setup);
  std::vector<double> qr(T * m.dof());
  IkClipSummary sr;
  refined.map(spec.data(), T, qr.data(), sr);
  EXPECT_LT(mean_npr(sr), mean_npr(s));
  for (std::size_t n = 0; n < qr.size(); ++n) {
    const Eigen::Index k = static_cast<Eigen::Index>(n % m.dof());
    EXPECT_GE(qr[n], m.lower()[k]);
    EXPECT_LE(qr[n], m.upper()[k]);
  }
  for (std::size_t t = 0; t < T; ++t) {
    robot_spec(m, qr.data() + t * m.dof(), fk, pred);
    EXPECT_NEAR(sr.frames[t].npr.total, npr_report(pred, spec.data() + t * 28, lengths).total,
                1e-9);
  }
}

TEST(ClipMapper, AngleWithinStaysWithinAfterRounding) {
  const double lo = 0.1 + 1e-12, hi = 0.3 - 1e-12;
  EXPECT_GE(static_cast<double>(angle_within(lo, lo, hi)), lo);
  EXPECT_LE(static_cast<double>(angle_within(hi, lo, hi)), hi);
  EXPECT_FLOAT_EQ(angle_within(0.2, lo, hi), 0.2f);
  // Several float32 ulps outside (the network's sigmoid at a limit): clamped.
  const float above =
      std::nextafter(std::nextafter(std::nextafter(static_cast<float>(hi), 1.f), 1.f), 1.f);
  EXPECT_LE(static_cast<double>(angle_within(above, lo, hi)), hi);
  EXPECT_GE(static_cast<double>(angle_within(-5.0, lo, hi)), lo);
}

TEST(ClipMapper, CollisionGuardLeavesNoFrameInContact) {
  // Targets that ask for contact (the robot spec of random poses with a pair 10 mm or more inside
  // each other, as one clip): the network's angles touch in some frames; with the guard (the
  // default) no frame is written in contact and those frames are counted; without it the contacts
  // are reported. Either way the clip's closest distance is the minimum over its frames.
  const RobotModel& m = RobotModel::nao();
  const AngleNet net = AngleNet::load(default_model_path());
  const SelfCollision sc(m);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  FkData<double> fk;
  std::vector<double> d(sc.pairs().size()), spec;
  std::size_t T = 0;
  for (int tries = 0; tries < 100000 && T < 60; ++tries) {
    Eigen::VectorXd q(static_cast<Eigen::Index>(m.dof()));
    for (Eigen::Index i = 0; i < q.size(); ++i)
      q[i] = m.lower()[i] + u(rng) * (m.upper()[i] - m.lower()[i]);
    forward_kinematics(m, q.data(), fk);
    sc.distances(fk, d.data());
    if (*std::min_element(d.begin(), d.end()) > -0.01) continue;
    spec.resize((T + 1) * 28);
    robot_spec(m, q.data(), fk, spec.data() + T * 28);
    ++T;
  }
  ASSERT_GE(T, 40u);
  auto exact_min = [&](const double* q) {
    forward_kinematics(m, q, fk);
    sc.distances(fk, d.data());
    return *std::min_element(d.begin(), d.end());
  };
  std::size_t contacts_without = 0;
  for (const int guard : {0, 200}) {
    MappingSetup setup;
    setup.use_net = true;
    setup.net = &net;
    setup.guard_iterations = guard;
    ClipMapper cm(m, setup);
    std::vector<double> q(T * m.dof());
    IkClipSummary s;
    cm.map(spec.data(), T, q.data(), s);
    std::size_t contacts = 0;
    double clip_min = std::numeric_limits<double>::infinity();
    for (std::size_t t = 0; t < T; ++t) {
      for (std::size_t i = 0; i < m.dof(); ++i) {
        const auto k = static_cast<Eigen::Index>(i);
        EXPECT_GE(q[t * m.dof() + i], m.lower()[k]);
        EXPECT_LE(q[t * m.dof() + i], m.upper()[k]);
      }
      const double dt = exact_min(q.data() + t * m.dof());
      contacts += dt < 0;
      clip_min = std::min(clip_min, dt);
    }
    EXPECT_EQ(s.contact_frames, contacts) << "guard " << guard;
    // To 1e-15 m: the summary's forward kinematics is the block path's where the processor has
    // AVX-512 (kinematics_block.hpp), within about 1e-16 m of forward_kinematics().
    EXPECT_NEAR(s.min_distance, clip_min, 1e-15) << "guard " << guard;
    if (guard == 0) {
      contacts_without = contacts;
      EXPECT_GT(contacts, 0u);
      EXPECT_EQ(s.guarded_frames, 0u);
    } else {
      EXPECT_EQ(contacts, 0u);
      EXPECT_EQ(s.guarded_frames, contacts_without);
    }
  }
}
