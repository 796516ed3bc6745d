#include <gtest/gtest.h>

#include <cmath>

#include "converters/motion_ops.hpp"
#include "converters/skeleton.hpp"
#include "converters/synth.hpp"

namespace h3d::converters {
namespace {

double bone(const std::vector<double>& j, std::size_t t, int a, int b) {
  const double* p = &j[(t * 22 + a) * 3];
  const double* q = &j[(t * 22 + b) * 3];
  return std::sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                   (p[2] - q[2]) * (p[2] - q[2]));
}

TEST(FixBoneLengths, MakesEveryBoneConstantAndKeepsDirections) {
  const Skeleton& skel = Skeleton::humanml3d();
  const auto motions = load_motions(default_motion_dir());
  std::size_t T = 0;
  std::vector<double> j = synthesize(motions.at(0), T);
  const std::vector<double> clean = j;
  // A consistent clip is left as it is.
  EXPECT_LT(fix_bone_lengths(j.data(), T, skel), 1e-6);
  for (std::size_t k = 0; k < j.size(); ++k) EXPECT_NEAR(j[k], clean[k], 1e-6);
  // Noise on every joint (a network's output): bones drift; fixed, each is constant.
  std::uint64_t s = 1;
  for (double& v : j) {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    v += 0.02 * (static_cast<double>(s >> 11) / 9007199254740992.0 - 0.5);
  }
  const std::vector<double> noisy = j;
  const double worst = fix_bone_lengths(j.data(), T, skel);
  EXPECT_GT(worst, 1e-3);
  for (int c = 1; c < 22; ++c) {
    const int p = skel.parents[c];
    const double l0 = bone(j, 0, c, p);
    for (std::size_t t = 1; t < T; ++t) ASSERT_NEAR(bone(j, t, c, p), l0, 1e-9) << c;
    // Directions kept: the fixed bone is parallel to the noisy one.
    for (std::size_t t = 0; t < T; t += 7) {
      double dot = 0, n1 = 0, n2 = 0;
      for (int k = 0; k < 3; ++k) {
        const double a = j[(t * 22 + c) * 3 + k] - j[(t * 22 + p) * 3 + k];
        const double b = noisy[(t * 22 + c) * 3 + k] - noisy[(t * 22 + p) * 3 + k];
        dot += a * b;
        n1 += a * a;
        n2 += b * b;
      }
      EXPECT_NEAR(dot / std::sqrt(n1 * n2), 1.0, 1e-9);
    }
  }
  // The root is untouched.
  for (std::size_t t = 0; t < T; ++t)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(j[t * 66 + k], noisy[t * 66 + k]);
}

}  // namespace
}  // namespace h3d::converters
