// Unit tests of the converters: decoding, encoding, their invariants, smoothing, mirroring, the
// per-clip pipeline, plausibility warnings and the synthetic motions.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <random>
#include <set>
#include <string>

#include <gtest/gtest.h>

#include "converters/convert_job.hpp"
#include "converters/features.hpp"
#include "converters/motion_ops.hpp"
#include "converters/plausibility.hpp"
#include "converters/synth.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;
using namespace h3d::converters;

namespace {

const Skeleton& sk() {
  return Skeleton::humanml3d();
}

std::vector<double> synth_clip(const std::string& id, std::size_t& frames) {
  for (const auto& m : load_motions(default_motion_dir()))
    if (m.id == id) return synthesize(m, frames);
  ADD_FAILURE() << "no bundled motion " << id;
  return {};
}

double max_abs_diff(const double* a, const double* b, std::size_t n) {
  double m = 0;
  for (std::size_t i = 0; i < n; ++i) m = std::max(m, std::fabs(a[i] - b[i]));
  return m;
}

// s * Ry(angle) * p + t for every joint.
std::vector<double> transform(const std::vector<double>& j, double s, double angle, double tx,
                              double ty, double tz) {
  std::vector<double> o(j.size());
  const double c = std::cos(angle), n = std::sin(angle);
  for (std::size_t k = 0; k < j.size(); k += 3) {
    o[k] = s * (c * j[k] + n * j[k + 2]) + tx;
    o[k + 1] = s * j[k + 1] + ty;
    o[k + 2] = s * (-n * j[k] + c * j[k + 2]) + tz;
  }
  return o;
}

}  // namespace

TEST(Layout, FeatureColumns) {
  const FeatureLayout L{22};
  EXPECT_EQ(L.dim(), 263u);
  EXPECT_EQ(L.ric(), 4u);
  EXPECT_EQ(L.rot(), 67u);
  EXPECT_EQ(L.local_vel(), 193u);
  EXPECT_EQ(L.contacts(), 259u);
  EXPECT_EQ(joints_for_dim(263), 22u);
  EXPECT_EQ(joints_for_dim(251), 21u);
  EXPECT_EQ(joints_for_dim(264), 0u);
  EXPECT_EQ(joints_for_dim(66), 0u);
}

TEST(Decode, StillFramesAreRicPlusRootHeight) {
  std::vector<double> f(2 * 263, 0.0);
  for (int t = 0; t < 2; ++t) {
    f[t * 263 + 3] = 0.9;
    for (int k = 0; k < 63; ++k) f[t * 263 + 4 + k] = 0.01 * k;
  }
  std::vector<double> j(2 * 66);
  decode(f.data(), 2, 22, j.data());
  for (int t = 0; t < 2; ++t) {
    EXPECT_DOUBLE_EQ(j[t * 66 + 0], 0.0);
    EXPECT_DOUBLE_EQ(j[t * 66 + 1], 0.9);
    EXPECT_DOUBLE_EQ(j[t * 66 + 2], 0.0);
    for (int k = 0; k < 63; ++k) EXPECT_NEAR(j[t * 66 + 3 + k], 0.01 * k, 1e-15);
  }
}

TEST(Decode, RotationAndTranslationFollowTheSpec) {
  // f[0,0] = pi/4 (a half angle): frame 1 is turned by -pi/2 about Y; f[0,1:3] = (1, 0) is a step
  // along the frame-1 facing x axis, i.e. world (cos(pi/2), 0, sin(pi/2)) rotated by q^-1 -> (0, 0,
  // 1).
  std::vector<double> f(2 * 263, 0.0);
  f[0] = M_PI / 4;
  f[1] = 1.0;
  f[263 + 4] = 1.0;  // joint 1 at ric (1, 0, 0) in frame 1
  std::vector<double> j(2 * 66);
  decode(f.data(), 2, 22, j.data());
  // root of frame 1: step (1,0,0) rotated by -90 deg about Y: x' = cos(-90) x + sin(-90)... = (0,
  // 0, 1)
  EXPECT_NEAR(j[66 + 0], 0.0, 1e-15);
  EXPECT_NEAR(j[66 + 2], 1.0, 1e-15);
  // joint 1 of frame 1: (1,0,0) rotated the same way, plus the root's x, z.
  EXPECT_NEAR(j[66 + 3], 0.0, 1e-15);
  EXPECT_NEAR(j[66 + 5], 2.0, 1e-15);
}

TEST(Decode, SingleFrame) {
  std::vector<double> f(263, 0.5);
  std::vector<double> j(66);
  decode(f.data(), 1, 22, j.data());
  EXPECT_EQ(j[0], 0.0);
  EXPECT_EQ(j[1], 0.5);
  EXPECT_EQ(j[2], 0.0);
  EXPECT_NEAR(j[3], 0.5, 1e-15);
}

TEST(Encode, DecodeOfEncodeGivesTheGlobalPositions) {
  // Synthetic clips are on the target skeleton, on the floor and start at the origin: once turned
  // to face +Z (their left and right bones differ in length, so they face +Z only nearly) the
  // encoder's normalisation leaves them as they are, and decoding its features gives them back.
  for (const char* id : {"h3d_walk_and_turn", "h3d_squat", "h3d_wave_right_hand"}) {
    SCOPED_TRACE(id);
    std::size_t T = 0;
    std::vector<double> j = synth_clip(id, T);
    double ax = j[3 * 2] - j[3 * 1] + j[3 * 17] - j[3 * 16],
           az = j[3 * 2 + 2] - j[3 * 1 + 2] + j[3 * 17 + 2] - j[3 * 16 + 2];
    const double fx = az / std::hypot(ax, az),
                 fz = -ax / std::hypot(ax, az);  // forward = Y x across
    j = transform(j, 1, std::atan2(-fx, fz), 0, 0, 0);
    const std::vector<double> f = encode(j, T, sk());
    ASSERT_EQ(f.size(), (T - 1) * 263);
    std::vector<double> back((T - 1) * 66);
    decode(f.data(), T - 1, 22, back.data());
    EXPECT_LT(max_abs_diff(back.data(), j.data(), back.size()), 1e-9);
  }
}

TEST(Encode, InvariantToYawTranslationAndScale) {
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_walk_and_turn", T);
  const std::vector<double> f0 = encode(j, T, sk());
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  for (int k = 0; k < 5; ++k) {
    const double s = 0.5 + 1.5 * u(rng), a = 2 * M_PI * u(rng);
    const std::vector<double> jt =
        transform(j, s, a, 10 * u(rng) - 5, 3 * u(rng) - 1, 10 * u(rng) - 5);
    const std::vector<double> f1 = encode(jt, T, sk());
    EXPECT_LT(max_abs_diff(f0.data(), f1.data(), f0.size()), 1e-8) << "scale " << s << " yaw " << a;
  }
}

TEST(Encode, ScaleAppliesToTheRootTrajectory) {
  // Halving a clip halves its legs: the uniform skeleton restores the bones and scales the root
  // path by 2, so root velocities are those of the original.
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_walk_and_turn", T);
  const std::vector<double> f = encode(transform(j, 0.5, 0, 0, 0, 0), T, sk());
  const std::vector<double> g = encode(j, T, sk());
  EXPECT_LT(max_abs_diff(f.data(), g.data(), f.size()), 1e-9);
  double travelled = 0;
  for (std::size_t t = 0; t + 1 < T; ++t) travelled += f[t * 263 + 2];
  EXPECT_NEAR(travelled, 1.40, 0.05);  // the motion walks 1.4 m forward
}

TEST(Encode, FootContactsUseTheThreshold) {
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_raise_right_arm", T);
  const std::vector<double> f = encode(j, T, sk());
  for (std::size_t t = 0; t + 1 < T; ++t)
    for (int c = 259; c < 263; ++c)
      EXPECT_EQ(f[t * 263 + c], 1.0) << "feet do not move in this clip";
  EncodeOptions never;
  never.feet_threshold = 0.0;
  const std::vector<double> g = encode(j, T, sk(), never);
  for (std::size_t t = 0; t + 1 < T; ++t)
    for (int c = 259; c < 263; ++c) EXPECT_EQ(g[t * 263 + c], 0.0);
}

TEST(Encode, FirstRootQuirkOnlyTouchesFrameZeroTerms) {
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_boxing", T);
  EncodeOptions fixed;
  fixed.identity_first_root = false;
  const std::vector<double> a = encode(j, T, sk());
  const std::vector<double> b = encode(j, T, sk(), fixed);
  // Rows after the first only depend on r[t >= 1].
  EXPECT_LT(max_abs_diff(a.data() + 263, b.data() + 263, a.size() - 263), 1e-12);
}

TEST(Encode, RejectsDegenerateInput) {
  std::size_t T = 0;
  std::vector<double> j = synth_clip("h3d_squat", T);
  EXPECT_THROW(encode(std::vector<double>(j.begin(), j.begin() + 66), 1, sk()), Error);
  std::vector<double> zero_bone = j;
  for (int c = 0; c < 3; ++c)
    zero_bone[5 * 66 + 3 * 4 + c] = zero_bone[5 * 66 + 3 * 1 + c];  // knee on hip
  try {
    encode(zero_bone, T, sk());
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("zero-length bone left_hip -> left_knee in frame 5"),
              std::string::npos)
        << e.what();
  }
  std::vector<double> nan = j;
  nan[10 * 66 + 7] = std::nan("");
  EXPECT_THROW(encode(nan, T, sk()), Error);
  std::vector<double> point(T * 66, 1.0);
  EXPECT_THROW(encode(point, T, sk()), Error);
}

TEST(Smoothing, KernelIsScipys) {
  const std::vector<double> w = gaussian_kernel(1.0);
  ASSERT_EQ(w.size(), 9u);  // radius int(4 * 1 + 0.5)
  EXPECT_NEAR(w[4], 3.98943469e-01, 1e-9);
  EXPECT_NEAR(w[0], 1.33830625e-04, 1e-12);
  EXPECT_EQ(gaussian_kernel(2.5).size(), 21u);
  EXPECT_EQ(gaussian_kernel(20).size(), 161u);
}

TEST(Smoothing, StepWithNearestEdges) {
  // scipy.ndimage.gaussian_filter1d([0,0,0,0,1,1,1,1], 1, mode='nearest')
  std::vector<double> x{0, 0, 0, 0, 1, 1, 1, 1}, scratch;
  gaussian_filter_time(x.data(), 8, 1, 1.0, scratch);
  const double want[] = {1.33830625e-04, 4.56569224e-03, 5.85568197e-02, 3.00528265e-01,
                         6.99471735e-01, 9.41443180e-01, 9.95434308e-01, 9.99866169e-01};
  for (int i = 0; i < 8; ++i) EXPECT_NEAR(x[i], want[i], 1e-9) << i;
}

TEST(Smoothing, ColumnsAreIndependentAndConstantsStay) {
  std::vector<double> x(50 * 2), scratch;
  for (int t = 0; t < 50; ++t) {
    x[2 * t] = 3.0;
    x[2 * t + 1] = t;
  }
  gaussian_filter_time(x.data(), 50, 2, 2.5, scratch);
  for (int t = 0; t < 50; ++t) EXPECT_NEAR(x[2 * t], 3.0, 1e-12);
  EXPECT_NEAR(x[2 * 25 + 1], 25.0, 1e-9);  // a ramp is unchanged away from the edges
  EXPECT_GT(x[1], 0.0);                    // and pulled inwards at them
}

TEST(Mirror, IsAnInvolutionAndSwapsSides) {
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_raise_right_arm", T);
  std::vector<double> m = j;
  mirror_joints(m.data(), T, sk());
  // Mid-clip, the mirrored body raises its LEFT wrist (20) to where the right one (21) was, x
  // negated.
  const std::size_t t = T / 2;
  EXPECT_NEAR(m[t * 66 + 3 * 20 + 1], j[t * 66 + 3 * 21 + 1], 1e-15);
  EXPECT_NEAR(m[t * 66 + 3 * 20 + 0], -j[t * 66 + 3 * 21 + 0], 1e-15);
  mirror_joints(m.data(), T, sk());
  EXPECT_EQ(m, j);
}

TEST(ConvertClip, ClassifiesShapes) {
  EXPECT_TRUE(classify({10, 263}).features);
  EXPECT_EQ(classify({10, 251}).joints, 21u);
  EXPECT_FALSE(classify({10, 22, 3}).features);
  EXPECT_EQ(classify({10, 66}).joints, 22u);
  EXPECT_EQ(classify({1, 10, 263}).frames, 10u);
  EXPECT_EQ(classify({1, 22, 3}).frames, 1u);  // a one-frame clip, not a batch of one
  EXPECT_EQ(classify({1, 1, 22, 3}).frames, 1u);
  EXPECT_EQ(classify({1, 5, 22, 3}).frames, 5u);
  try {
    classify({120, 250});
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("got shape (120, 250)"), std::string::npos);
  }
  EXPECT_THROW(classify({263}), Error);
  EXPECT_THROW(classify({10, 22, 2}), Error);
}

TEST(ConvertClip, PipelineOrderAndChecks) {
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_wave_right_hand", T);
  ClipWorkspace ws;
  ClipOutput out;
  ClipOptions opt;
  ws.input.shape = {T, 22, 3};
  ws.input.data = j;
  opt.to = Target::kFeatures;
  opt.length = 30;
  convert_clip(opt, ws, out);
  EXPECT_EQ(out.shape, (std::vector<std::size_t>{29, 263}));
  opt.to = Target::kJoints;
  opt.length = 0;
  opt.smooth_sigma = 2.5;
  convert_clip(opt, ws, out);
  EXPECT_EQ(out.shape, (std::vector<std::size_t>{T, 22, 3}));
  opt.denorm = corpus::Normalization{std::vector<double>(263, 0.0), std::vector<double>(263, 1.0)};
  EXPECT_THROW(convert_clip(opt, ws, out), Error);  // --denorm on joints
  opt.denorm.reset();
  ws.input.shape = {0, 22, 3};
  ws.input.data.clear();
  EXPECT_THROW(convert_clip(opt, ws, out), Error);
  ws.input.shape = {1, 22, 3};
  ws.input.data.assign(66, 0.1);
  opt.to = Target::kFeatures;
  EXPECT_THROW(convert_clip(opt, ws, out), Error);  // one frame cannot be encoded
  opt.to = Target::kJoints;
  ws.input.data[5] = std::numeric_limits<double>::infinity();
  EXPECT_THROW(convert_clip(opt, ws, out), Error);
}

TEST(ConvertClip, DenormalisesFeatures) {
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_squat", T);
  std::vector<double> f = encode(j, T, sk());
  corpus::Normalization n{std::vector<double>(263), std::vector<double>(263)};
  for (int c = 0; c < 263; ++c) {
    n.mean[c] = 0.01 * c;
    n.std[c] = 0.5 + 0.001 * c;
  }
  std::vector<double> fn = f;
  normalize(fn.data(), T - 1, 263, n);
  ClipWorkspace ws;
  ws.input.shape = {T - 1, 263};
  ws.input.data = fn;
  ClipOptions opt;
  opt.denorm = n;
  ClipOutput out;
  convert_clip(opt, ws, out);
  std::vector<double> want((T - 1) * 66);
  decode(f.data(), T - 1, 22, want.data());
  for (std::size_t k = 0; k < want.size(); ++k) EXPECT_NEAR(out.data[k], want[k], 1e-6);
  EXPECT_TRUE(out.warnings.empty());
}

// Runs check() with the vector paths capped at each level in turn (limit(): the library's
// detail::limit_*_vectors()), the cap restored after.
template <class Limit, class Check>
void on_every_vector_path(Limit limit, std::initializer_list<int> levels, Check check) {
  for (int level : levels) {
    SCOPED_TRACE("vector level " + std::to_string(level));
    const int before = limit(level);
    check();
    limit(before);
  }
}

// decode()'s vector path (x86 AVX) against the portable loop, bit for bit, on random features
// of several skeletons (signed zeros, large and tiny values), float64 and float32, into double
// and float32 joints; the float32 joints are the double ones rounded.
void check_vector_path_bits() {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  for (std::size_t J : {2, 3, 5, 6, 21, 22, 23, 40}) {
    for (std::size_t T : {0, 1, 2, 7, 64}) {
      const std::size_t D = feature_dim(J);
      std::vector<double> f(T * D);
      for (std::size_t k = 0; k < f.size(); ++k) {
        const int kind = static_cast<int>(k % 7);
        f[k] = kind == 0 ? -0.0 : kind == 1 ? 1e6 * u(rng) : kind == 2 ? 1e-30 * u(rng) : u(rng);
      }
      const std::vector<float> ff(f.begin(), f.end());
      std::vector<double> a(T * J * 3, 7.0), b(T * J * 3, 7.0), c(T * J * 3, 7.0);
      std::vector<float> af(T * J * 3, 7.0f), bf(T * J * 3, 7.0f), df(T * J * 3, 7.0f);
      decode(f.data(), T, J, a.data());
      detail::decode_portable(f.data(), T, J, b.data());
      decode(ff.data(), T, J, af.data());
      detail::decode_portable(ff.data(), T, J, bf.data());
      decode(ff.data(), T, J, c.data());
      decode(f.data(), T, J, df.data());
      std::vector<float> cf(T * J * 3, 7.0f), cff(T * J * 3, 7.0f);  // the checked decode
      ASSERT_EQ(decode_finite(f.data(), T, J, cf.data()), kAllFinite);
      ASSERT_EQ(decode_finite(ff.data(), T, J, cff.data()), kAllFinite);
      if (T == 0) continue;  // (nothing written: a and b hold no values)
      ASSERT_EQ(std::memcmp(cf.data(), df.data(), cf.size() * sizeof(float)), 0) << J << " " << T;
      ASSERT_EQ(std::memcmp(cff.data(), af.data(), cff.size() * sizeof(float)), 0) << J << " " << T;
      ASSERT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(double)), 0) << J << " " << T;
      ASSERT_EQ(std::memcmp(af.data(), bf.data(), af.size() * sizeof(float)), 0) << J << " " << T;
      for (std::size_t k = 0; k < c.size(); ++k) {
        const float want = static_cast<float>(c[k]), want_d = static_cast<float>(a[k]);
        ASSERT_EQ(std::memcmp(&af[k], &want, sizeof(float)), 0) << J << " " << T << " at " << k;
        ASSERT_EQ(std::memcmp(&df[k], &want_d, sizeof(float)), 0) << J << " " << T << " at " << k;
      }
    }
  }
}

// Headings over every quadrant, at and next to multiples of pi/2 and pi/4, both signs, tiny and
// beyond 2^20 rad (the vector sine and cosine's reduction and its libm fallback), 517 frames (the
// 16-frame blocks and their 8- and 4-lane groups, and a partial last block): the vector path's
// joints have the portable loop's bits.
void check_heading_bits() {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(-1, 1);
  const std::size_t J = 22, T = 517, D = feature_dim(J);
  std::vector<double> f(T * D);
  for (double& v : f) v = u(rng);
  const double quarter = std::acos(0.0) / 2;  // pi/4
  double theta = 0;
  for (std::size_t t = 0; t + 1 < T; ++t) {
    // theta[t + 1] = theta[t] + f[t, 0]: aim at k pi/4 (+ a few ulp), at random, or far away.
    const int kind = static_cast<int>(t % 5);
    const double k = std::round(u(rng) * 40);
    double next = kind == 0   ? k * quarter
                  : kind == 1 ? std::nextafter(k * quarter, 1e9)
                  : kind == 2 ? 8 * u(rng)
                  : kind == 3 ? 1e-300 * u(rng)
                              : 3e6 * u(rng);
    f[t * D] = next - theta;
    theta += f[t * D];
  }
  const std::vector<float> ff(f.begin(), f.end());
  std::vector<double> a(T * J * 3), b(T * J * 3);
  std::vector<float> af(T * J * 3), bf(T * J * 3), cf(T * J * 3), df(T * J * 3);
  decode(f.data(), T, J, a.data());
  detail::decode_portable(f.data(), T, J, b.data());
  decode(ff.data(), T, J, af.data());
  detail::decode_portable(ff.data(), T, J, bf.data());
  ASSERT_EQ(decode_finite(f.data(), T, J, cf.data()), kAllFinite);
  ASSERT_EQ(decode_finite(ff.data(), T, J, df.data()), kAllFinite);
  for (std::size_t k = 0; k < a.size(); ++k) {
    ASSERT_EQ(std::memcmp(&a[k], &b[k], sizeof(double)), 0) << "value " << k;
    ASSERT_EQ(std::memcmp(&af[k], &bf[k], sizeof(float)), 0) << "value " << k;
    ASSERT_EQ(std::memcmp(&df[k], &bf[k], sizeof(float)), 0) << "value " << k;
    const float want = static_cast<float>(b[k]);
    ASSERT_EQ(std::memcmp(&cf[k], &want, sizeof(float)), 0) << "value " << k;
  }
}

// Every vector path the processor has (AVX, AVX-512; decode() takes the widest), capped in turn.
TEST(Decode, VectorPathHasThePortableBits) {
  on_every_vector_path(detail::limit_decode_vectors, {2, 1}, [] {
    check_vector_path_bits();
    check_heading_bits();
  });
}

// decode_finite() (the checked decode every clip from outside goes through, which tests each row
// inside the rotation by a sum) finds the first NaN or infinity wherever it is: any column (those
// decoding reads and those it does not), any frame of a block of 16 or of the last, partial one,
// float32 and float64; and finite values whose sums overflow are not taken for infinite.
template <class V>
void check_decode_finite() {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (std::size_t J : {2, 5, 22}) {
    const std::size_t D = feature_dim(J), T = 37;
    std::vector<V> clean(T * D);
    for (V& v : clean) v = static_cast<V>(u(rng));
    std::vector<float> want(T * J * 3), got(T * J * 3);
    ASSERT_EQ(decode_finite(clean.data(), T, J, want.data()), kAllFinite);
    const V bad[] = {std::numeric_limits<V>::quiet_NaN(), std::numeric_limits<V>::infinity(),
                     -std::numeric_limits<V>::infinity()};
    for (std::size_t t : {std::size_t{0}, std::size_t{1}, std::size_t{15}, std::size_t{16},
                          std::size_t{31}, std::size_t{32}, T - 1})
      for (std::size_t c : {std::size_t{0}, std::size_t{3}, std::size_t{4}, D / 2, D - 2, D - 1})
        for (V b : bad) {
          std::vector<V> f = clean;
          f[t * D + c] = b;
          if (t + 3 < T) f[(t + 3) * D] = b;  // a later one too: the first is reported
          ASSERT_EQ(decode_finite(f.data(), T, J, got.data()), t * D + c)
              << J << " joints, frame " << t << ", column " << c << ", " << b;
        }
    // Huge finite values everywhere decoding does not read: every row's sum overflows.
    std::vector<V> huge = clean;
    for (std::size_t t = 0; t < T; ++t)
      for (std::size_t c = 3 * J + 1; c < D; ++c)
        huge[t * D + c] =
            (c % 2 ? 1 : -1) * std::numeric_limits<V>::max() * static_cast<V>(c % 3 ? 1 : 0.75);
    ASSERT_EQ(decode_finite(huge.data(), T, J, got.data()), kAllFinite) << J;
    ASSERT_EQ(std::memcmp(got.data(), want.data(), got.size() * sizeof(float)), 0) << J;
  }
}

TEST(Decode, CheckedDecodeFindsTheFirstValueNotFiniteAnywhere) {
  on_every_vector_path(detail::limit_decode_vectors, {2, 1, 0}, [] {
    check_decode_finite<double>();
    check_decode_finite<float>();
  });
}

// The heading's sine and cosine (decode()'s own, vectorised) against libm's: within 2^-52 from
// tiny angles to 2^20 rad, at and around multiples of pi/2, of both signs, and libm's itself
// beyond (and for infinity and NaN).
TEST(Decode, HeadingSineAndCosineAreLibmsWithin2ToTheMinus52) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0, 1);
  double worst = 0;
  auto check = [&](double a) {
    double s = 0, c = 0;
    detail::heading_sin_cos(a, s, c);
    worst = std::max({worst, std::abs(s - std::sin(a)), std::abs(c - std::cos(a))});
  };
  for (int i = 0; i < 400000; ++i) {
    const double mag = std::pow(10.0, -12 + 18.3 * u(rng));  // 1e-12 .. 2e6
    check(i % 2 ? mag : -mag);
  }
  for (int k = -3000; k <= 3000; ++k)
    for (double d : {-1e-9, -1e-15, 0.0, 1e-15, 1e-9}) check(k * 1.5707963267948966 + d);
  for (double a : {0.0, -0.0, 0.7853981633974483, 1048575.9999999999, -1048575.9999999999})
    check(a);
  EXPECT_LE(worst, 0x1p-52);
  for (double a : {1048576.0, -3e7, 1e300}) {
    double s = 0, c = 0;
    detail::heading_sin_cos(a, s, c);
    EXPECT_EQ(s, std::sin(a));
    EXPECT_EQ(c, std::cos(a));
  }
  double s = 0, c = 0;
  detail::heading_sin_cos(std::numeric_limits<double>::infinity(), s, c);
  EXPECT_TRUE(std::isnan(s) && std::isnan(c));
  detail::heading_sin_cos(std::nan(""), s, c);
  EXPECT_TRUE(std::isnan(s) && std::isnan(c));
  std::printf("largest difference from libm: %.3g (2^-52 = %.3g)\n", worst, 0x1p-52);
}

TEST(Plausibility, FlagsWrongScaleAndHeight) {
  std::size_t T = 0;
  const std::vector<double> j = synth_clip("h3d_boxing", T);
  EXPECT_TRUE(plausibility_warnings(j.data(), T, sk()).empty());
  const std::vector<double> big = transform(j, 10, 0, 0, 0, 0);
  EXPECT_FALSE(plausibility_warnings(big.data(), T, sk()).empty());
  const std::vector<double> high = transform(j, 1, 0, 0, 5, 0);
  const auto w = plausibility_warnings(high.data(), T, sk());
  ASSERT_EQ(w.size(), 1u);
  EXPECT_NE(w[0].find("root height"), std::string::npos);
}

namespace {
// The plausibility rule written out: medians over 64 evenly spaced frames (element n/2) of each
// bone's length (index 0: the root's height) ...
std::vector<double> medians_by_sorting(const std::vector<double>& j, std::size_t T) {
  const std::size_t n = std::min<std::size_t>(T, 64), J = 22;
  auto median = [n](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[n / 2];
  };
  std::vector<std::size_t> fr(n);
  for (std::size_t i = 0; i < n; ++i) fr[i] = n == T ? i : i * (T - 1) / (n - 1);
  std::vector<double> out(J), h(n);
  for (std::size_t b = 1; b < J; ++b) {
    std::vector<double> len(n);
    const std::size_t p = static_cast<std::size_t>(sk().parents[b]);
    for (std::size_t i = 0; i < n; ++i) {
      const double* x = &j[(fr[i] * J + b) * 3];
      const double* y = &j[(fr[i] * J + p) * 3];
      len[i] = (x[0] - y[0]) * (x[0] - y[0]) + (x[1] - y[1]) * (x[1] - y[1]) +
               (x[2] - y[2]) * (x[2] - y[2]);
    }
    out[b] = std::sqrt(median(len));
  }
  for (std::size_t i = 0; i < n; ++i) h[i] = j[fr[i] * J * 3 + 1];
  out[0] = median(h);
  return out;
}

// ... the worst bone's relative error and the root height against the limits: the number of
// warnings it gives.
std::size_t warnings_by_medians(const std::vector<double>& j, std::size_t T) {
  const std::vector<double> m = medians_by_sorting(j, T);
  double worst = 0;
  for (std::size_t b = 1; b < m.size(); ++b)
    worst = std::max(worst, std::fabs(m[b] / sk().target_lengths[b] - 1.0));
  return (worst <= 0.30 ? 0u : 1u) + (m[0] >= -0.10 && m[0] <= 2.00 ? 0u : 1u);
}

// The bone warning the rule gives ("" when none): the first bone of the largest relative error
// (bones in order, a later one replacing only a larger one), its median length printed as %.3g.
std::string bone_warning_by_medians(const std::vector<double>& j, std::size_t T) {
  const std::vector<double> m = medians_by_sorting(j, T);
  double worst = 0;
  std::size_t worst_b = 0;
  for (std::size_t b = 1; b < m.size(); ++b) {
    const double rel = std::fabs(m[b] / sk().target_lengths[b] - 1.0);
    if (rel > worst) worst = rel, worst_b = b;
  }
  if (worst <= 0.30) return "";
  char buf[300];
  std::snprintf(buf, sizeof buf,
                "implausible motion: bone %s -> %s is %.3g m long (median) where the skeleton "
                "has %.3g m; wrong Mean/Std pair, or features that need --denorm?",
                sk().names[static_cast<std::size_t>(sk().parents[worst_b])].c_str(),
                sk().names[worst_b].c_str(), m[worst_b], sk().target_lengths[worst_b]);
  return buf;
}
}  // namespace

// Clips at and around every limit (whole clips and some of their frames scaled, raised or
// lowered): the warnings are those the medians give, to the last rounding.
void check_WarnsExactlyWhereTheMediansPassALimit() {
  std::size_t T = 0;
  const std::vector<double> base = synth_clip("h3d_walk_and_turn", T);
  ASSERT_GT(T, 64u);
  int warned = 0, cases = 0;
  for (double edge : {1.3, 0.7}) {
    for (double d : {-1e-3, -1e-9, -1e-14, 0.0, 1e-14, 1e-9, 1e-3}) {
      for (std::size_t every : {1, 2, 3}) {  // every frame, or every 2nd / 3rd frame scaled
        std::vector<double> j = base;
        const double s = edge + d;
        for (std::size_t t = 0; t < T; t += every)
          for (std::size_t k = 0; k < 22; ++k)
            for (int c = 0; c < 3; ++c) {
              double& v = j[(t * 22 + k) * 3 + c];
              const double r = base[t * 66 + c];  // scaled about the frame's root
              v = r + s * (v - r);
            }
        // The whole clip (64 frames sampled) and its first 37 and 5 frames (all of them:
        // vectors of 8 frames and a partial one).
        for (std::size_t len : {T, std::size_t{37}, std::size_t{5}}) {
          const std::size_t got = plausibility_warnings(j.data(), len, sk()).size();
          EXPECT_EQ(got, warnings_by_medians(j, len)) << "scale " << s << " every " << every;
          const std::vector<float> jf(j.begin(), j.end());  // float32 joints: their own medians
          EXPECT_EQ(plausibility_warnings(jf.data(), len, sk()).size(),
                    warnings_by_medians(std::vector<double>(jf.begin(), jf.end()), len))
              << "float32, scale " << s << " every " << every << ", " << len << " frames";
          warned += got > 0;
          ++cases;
        }
      }
    }
  }
  for (double y : {-0.1, 2.0}) {
    for (double d : {-1e-3, -1e-15, 0.0, 1e-15, 1e-3}) {
      std::vector<double> j = base;
      for (std::size_t t = 0; t < T; ++t) {
        const double dy = y + d - base[t * 66 + 1];
        for (std::size_t k = 0; k < 22; ++k) j[(t * 22 + k) * 3 + 1] += dy;
      }
      const std::size_t got = plausibility_warnings(j.data(), T, sk()).size();
      EXPECT_EQ(got, warnings_by_medians(j, T)) << "root at " << y + d;
      const std::vector<float> jf(j.begin(), j.end());
      EXPECT_EQ(plausibility_warnings(jf.data(), T, sk()).size(),
                warnings_by_medians(std::vector<double>(jf.begin(), jf.end()), T))
          << "float32, root at " << y + d;
      warned += got > 0;
      ++cases;
    }
  }
  // Both outcomes occur, so that the comparison covers both paths.
  EXPECT_GT(warned, 0);
  EXPECT_LT(warned, cases);
}

// On every vector path the processor has (AVX-512, AVX2, the scalar loops), capped in turn.
TEST(Plausibility, WarnsExactlyWhereTheMediansPassALimit) {
  on_every_vector_path(detail::limit_plausibility_vectors, {2, 1, 0},
                       check_WarnsExactlyWhereTheMediansPassALimit);
}

// The bone a warning names, and its length, are those of the medians: the first of the worst
// (clips scaled as a whole make every bone about equally wrong), also where a few bones are far
// off, and for decoded random features (every bone wrong), float32 and float64 joints.
void check_WarningNamesTheMediansWorstBone() {
  std::size_t T = 0;
  const std::vector<double> base = synth_clip("h3d_walk_and_turn", T);
  std::vector<std::vector<double>> clips;
  for (double sc : {1.3000001, 1.5, 2.0, 0.5, 0.69, 10.0}) {
    std::vector<double> j = base;
    for (std::size_t t = 0; t < T; ++t)
      for (std::size_t k = 0; k < 66; ++k)
        j[t * 66 + k] = base[t * 66 + k % 3] + sc * (base[t * 66 + k] - base[t * 66 + k % 3]);
    clips.push_back(j);
  }
  for (std::size_t stretched : {3, 9, 15, 20}) {  // one joint (and what hangs below it) moved off
    std::vector<double> j = base;
    for (std::size_t t = 0; t < T; ++t)
      j[(t * 22 + stretched) * 3 + 1] += 0.4 + 0.01 * static_cast<double>(stretched);
    clips.push_back(j);
  }
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0, 1);
  for (std::size_t len : {200, 40}) {
    std::vector<double> f(len * 263), out(len * 66);
    for (double& v : f) v = g(rng);
    decode(f.data(), len, 22, out.data());
    out.resize(T * 66, 0.0);  // (T frames, the rest still)
    clips.push_back(out);
  }
  int named = 0;
  for (std::size_t c = 0; c < clips.size(); ++c) {
    const std::vector<double>& j = clips[c];
    const std::vector<float> jf(j.begin(), j.end());
    const std::vector<double> jfd(jf.begin(), jf.end());
    for (int kind = 0; kind < 2; ++kind) {
      const std::vector<std::string> w = kind == 0 ? plausibility_warnings(j.data(), T, sk())
                                                   : plausibility_warnings(jf.data(), T, sk());
      const std::string want = bone_warning_by_medians(kind == 0 ? j : jfd, T);
      std::string got;
      for (const std::string& m : w)
        if (m.find("implausible motion: bone") == 0) got = m;
      EXPECT_EQ(got, want) << "clip " << c << (kind ? " float32" : " float64");
      named += !want.empty();
    }
  }
  EXPECT_GE(named, 20);  // (nearly) every case names a bone
  // The root height's warning, word for word as printf writes its numbers.
  for (double dy : {5.0, -3.25, 123.456789}) {
    std::vector<double> j = base;
    for (std::size_t v = 1; v < j.size(); v += 3) j[v] += dy;
    char want[300];
    std::snprintf(want, sizeof want,
                  "implausible motion: median root height %.3g m is outside [%.2f, %.2f] m; wrong "
                  "Mean/Std pair, or features that need --denorm?",
                  medians_by_sorting(j, T)[0], -0.10, 2.00);
    const std::vector<float> jf(j.begin(), j.end());
    for (const auto& w :
         {plausibility_warnings(j.data(), T, sk()), plausibility_warnings(jf.data(), T, sk())}) {
      ASSERT_FALSE(w.empty());
      EXPECT_EQ(w.back(), want) << dy;
    }
  }
}

// On every vector path the processor has (AVX-512, AVX2, the scalar loops), capped in turn.
TEST(Plausibility, WarningNamesTheMediansWorstBone) {
  on_every_vector_path(detail::limit_plausibility_vectors, {2, 1, 0},
                       check_WarningNamesTheMediansWorstBone);
}

TEST(Synth, RestPoseAndMotionsAreOnTheTargetSkeleton) {
  const std::vector<double> rest = rest_pose();
  for (std::size_t j = 1; j < 22; ++j) {
    const std::size_t p = static_cast<std::size_t>(sk().parents[j]);
    const double len = std::hypot(rest[3 * j] - rest[3 * p], rest[3 * j + 1] - rest[3 * p + 1],
                                  rest[3 * j + 2] - rest[3 * p + 2]);
    EXPECT_NEAR(len, sk().target_lengths[j], 1e-12) << sk().names[j];
  }
  const auto motions = load_motions(default_motion_dir());
  EXPECT_GE(motions.size(), 32u);
  for (const auto& m : motions) {
    std::size_t T = 0;
    const std::vector<double> j = synthesize(m, T);
    EXPECT_EQ(T, static_cast<std::size_t>(std::llround(m.duration * 20)) + 1);
    EXPECT_TRUE(plausibility_warnings(j.data(), T, sk()).empty()) << m.id;
    double min_y = 1e9;
    for (std::size_t k = 1; k < j.size(); k += 3) min_y = std::min(min_y, j[k]);
    EXPECT_NEAR(min_y, 0.0, 1e-12) << m.id << " is not on the floor";
  }
}

TEST(Synth, ParseErrorsNameTheFile) {
  EXPECT_THROW(parse_motion("{", "m.json"), Error);
  const std::string bad_joint =
      R"({"id":"x","caption":"c","tokens":"c/NOUN","duration":1,"keys":[{"t":0,"pose":{"elbow":[0,0,0]}}]})";
  try {
    parse_motion(bad_joint, "m.json");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), "m.json");
    EXPECT_NE(std::string(e.what()).find("unknown joint 'elbow'"), std::string::npos);
  }
  const std::string order =
      R"({"id":"x","caption":"c","tokens":"c/NOUN","duration":2,"keys":[{"t":0},{"t":1.5},{"t":1.0}]})";
  EXPECT_THROW(parse_motion(order, "m.json"), Error);
}

namespace {
// The error a motion file's text raises (empty when it parses).
std::string motion_error(const std::string& text) {
  try {
    parse_motion(text, "m.json");
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), "m.json");
    return e.what();
  }
  return "";
}
const char* kKeys = R"("duration":1,"keys":[{"t":0}])";
}  // namespace

TEST(Synth, SeveralCaptionsAreWrittenInOrder) {
  const std::string text =
      std::string(R"({"id":"x","captions":[)") +
      R"({"text":"a person walks forward","tokens":"a/DET person/NOUN walk/VERB forward/ADV"},)" +
      R"({"text":"someone takes a few steps.","tokens":"someone/PRON take/VERB a/DET few/ADJ step/NOUN"},)" +
      R"({"text":"the man walks","tokens":"the/DET man/NOUN walk/VERB"}],)" + kKeys + "}";
  const SynthMotion m = parse_motion(text, "m.json");
  ASSERT_EQ(m.captions.size(), 3u);
  EXPECT_EQ(m.caption().text, "a person walks forward");
  EXPECT_EQ(m.captions[1].text, "someone takes a few steps.");
  ASSERT_EQ(m.captions[1].tokens.size(), 5u);
  EXPECT_EQ(m.captions[1].tokens[4].word, "step");
  EXPECT_EQ(m.captions[1].tokens[4].pos, "NOUN");
  const std::string dir = test::scratch_dir();
  EXPECT_EQ(write_synth_corpus({m}, dir), std::vector<std::string>{"x"});
  EXPECT_EQ(files::read_text(dir + "/texts/x.txt"),
            "a person walks forward#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0\n"
            "someone takes a few steps.#someone/PRON take/VERB a/DET few/ADJ step/NOUN#0.0#0.0\n"
            "the man walks#the/DET man/NOUN walk/VERB#0.0#0.0\n");
  const auto back = corpus::read_captions(dir + "/texts/x.txt");
  ASSERT_EQ(back.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_EQ(back[i].text, m.captions[i].text);
  // The single caption form still reads, as one caption.
  const SynthMotion one = parse_motion(
      std::string(R"({"id":"y","caption":"a man bows","tokens":"a/DET man/NOUN bow/VERB",)") +
          kKeys + "}",
      "m.json");
  ASSERT_EQ(one.captions.size(), 1u);
  EXPECT_EQ(one.caption().text, "a man bows");
}

TEST(Synth, CaptionErrorsNameTheFile) {
  auto has = [](const std::string& text, const std::string& what) {
    const std::string e = motion_error(text);
    EXPECT_NE(e.find(what), std::string::npos) << "'" << e << "' lacks '" << what << "'";
  };
  const std::string head = R"({"id":"x",)";
  has(head + kKeys + "}", "has no caption");
  has(head + R"("caption":"a man bows","tokens":"a/DET man/NOUN bow/VERB",)" +
          R"("captions":[{"text":"a man bows","tokens":"a/DET man/NOUN bow/VERB"}],)" + kKeys + "}",
      "has both");
  has(head + R"("captions":[],)" + kKeys + "}", "non-empty list");
  has(head + R"("captions":"a man bows",)" + kKeys + "}", "non-empty list");
  has(head + R"("captions":[{"text":"a man bows"}],)" + kKeys + "}", "caption 1");
  has(head + R"("captions":[{"text":"a man bows","tokens":"a/DET man/NOUN bow/VERB"},)" +
          R"({"text":"a man bows","tokens":"a/DET man bow/VERB"}],)" + kKeys + "}",
      "caption 2: token 'man' is not a word/POS pair");
  has(head + R"("captions":[{"text":"","tokens":"a/DET"}],)" + kKeys + "}", "caption 1");
  has(head + R"("captions":[{"text":"a man\nbows","tokens":"a/DET man/NOUN bow/VERB"}],)" + kKeys +
          "}",
      "line breaks");
  has(head + R"("captions":[{"text":"a man bows","tokens":""}],)" + kKeys + "}", "no tokens");
  has(head + R"("caption":"a man bows",)" + kKeys + "}", "go together");
  has(head + R"("caption":"a man bows","tokens":"a/DET man/ bow/VERB",)" + kKeys + "}",
      "not a word/POS pair");
}

TEST(Synth, LiftRaisesTheBodyOffTheFloor) {
  const SynthMotion m = parse_motion(
      std::string(R"({"id":"j","caption":"a man jumps","tokens":"a/DET man/NOUN jump/VERB",)") +
          R"("duration":1,"keys":[{"t":0},{"t":0.5,"root":{"lift":0.3}},{"t":1}]})",
      "m.json");
  std::size_t T = 0;
  const std::vector<double> j = synthesize(m, T);
  ASSERT_EQ(T, 21u);
  auto min_y = [&](std::size_t t) {
    double y = 1e9;
    for (std::size_t k = 0; k < 22; ++k) y = std::min(y, j[t * 66 + 3 * k + 1]);
    return y;
  };
  EXPECT_NEAR(min_y(0), 0.0, 1e-12);
  EXPECT_NEAR(min_y(10), 0.3, 1e-12);
  EXPECT_NEAR(min_y(20), 0.0, 1e-12);
  EXPECT_NE(motion_error(R"({"id":"j","caption":"a","tokens":"a/DET","duration":1,)"
                         R"("keys":[{"t":0,"root":{"lift":-1}}]})")
                .find("lift"),
            std::string::npos);
}

TEST(Synth, BundledMotionsHaveSeveralHumanMl3dCaptions) {
  const auto motions = load_motions(default_motion_dir());
  std::set<std::string> ids;
  for (const auto& m : motions) {
    EXPECT_TRUE(ids.insert(m.id).second) << m.id << " twice";
    EXPECT_GE(m.captions.size(), 3u) << m.id;
    EXPECT_GE(m.duration, 3.0) << m.id;
    EXPECT_LE(m.duration, 8.0) << m.id;
    std::set<std::string> texts;
    for (const auto& c : m.captions) {
      EXPECT_TRUE(texts.insert(c.text).second) << m.id << ": '" << c.text << "' twice";
      for (char ch : c.text)
        EXPECT_FALSE(ch >= 'A' && ch <= 'Z') << m.id << ": '" << c.text << "' is not lower case";
      ASSERT_FALSE(c.tokens.empty()) << m.id;
      for (const auto& t : c.tokens) {
        EXPECT_FALSE(t.word.empty()) << m.id << ": " << c.text;
        for (char ch : t.word) EXPECT_TRUE(ch >= 'a' && ch <= 'z') << m.id << ": " << t.word;
        EXPECT_FALSE(t.pos.empty()) << m.id << ": " << t.word;
        for (char ch : t.pos) EXPECT_TRUE(ch >= 'A' && ch <= 'Z') << m.id << ": " << t.pos;
      }
    }
  }
}
