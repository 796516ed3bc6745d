// Conformance with the reference pipeline's own files in ../shared/reference (humanml3d.md).
// Tolerances: decode within 1e-5 m of new_joints (measured: 2.4e-7, the float32 storage of the
// reference); encode within 1e-4 of the reference encoder's output (measured: 8e-6), at most 0.5%
// of foot-contact entries different (measured: 0).

#include <cmath>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "converters/convert_job.hpp"
#include "converters/features.hpp"
#include "converters/motion_ops.hpp"
#include "formats/npy.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::converters;

namespace {

std::string ref_path(const std::string& rel) {
  return (fs::path(test::reference_dir()) / rel).string();
}

struct Diff {
  double max_abs = 0;
  std::size_t at = 0;
};

template <class A, class B>
Diff max_diff(const A& a, const B& b, std::size_t row, std::size_t cols_from, std::size_t cols_to) {
  Diff d;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const std::size_t c = i % row;
    if (c < cols_from || c >= cols_to) continue;
    const double e = std::fabs(static_cast<double>(a[i]) - static_cast<double>(b[i]));
    if (!(e <= d.max_abs)) d = {e, i};
  }
  return d;
}

std::vector<float> convert_file(const std::string& path, const ClipOptions& opt,
                                std::vector<std::size_t>& shape) {
  ClipWorkspace ws;
  npy::load(path, ws.input, ws.file);
  ClipOutput out;
  convert_clip(opt, ws, out);
  shape = out.shape;
  return out.data;
}

const char* kClips[] = {"012314", "000000", "007005", "M010655", "011673", "009548", "M010968"};

}  // namespace

TEST(ReferenceDecode, NewJointVecsGiveNewJoints) {
  H3D_REQUIRE_REFERENCE();
  for (const char* id : kClips) {
    SCOPED_TRACE(id);
    const std::string vec = ref_path(std::string("humanml3d/new_joint_vecs/") + id + ".npy");
    if (!fs::exists(vec)) continue;
    ClipOptions opt;
    opt.to = Target::kJoints;
    std::vector<std::size_t> shape;
    const std::vector<float> got = convert_file(vec, opt, shape);
    const auto want =
        npy::load<double>(ref_path(std::string("humanml3d/new_joints/") + id + ".npy"));
    ASSERT_EQ(shape, want.shape);
    const Diff d = max_diff(got, want.data, 66, 0, 66);
    EXPECT_LT(d.max_abs, 1e-5) << "at flat index " << d.at;
  }
}

TEST(ReferenceEncode, NewJointsGiveReencoded) {
  H3D_REQUIRE_REFERENCE();
  int compared = 0;
  for (const char* id : kClips) {
    const std::string want_path = ref_path(std::string("humanml3d/reencoded/") + id + ".npy");
    if (!fs::exists(want_path)) continue;
    SCOPED_TRACE(id);
    ClipOptions opt;
    opt.to = Target::kFeatures;
    std::vector<std::size_t> shape;
    const std::vector<float> got =
        convert_file(ref_path(std::string("humanml3d/new_joints/") + id + ".npy"), opt, shape);
    const auto want = npy::load<double>(want_path);
    ASSERT_EQ(shape, want.shape);
    const Diff d = max_diff(got, want.data, 263, 0, 259);
    EXPECT_LT(d.max_abs, 1e-4) << "row " << d.at / 263 << " column " << d.at % 263;
    std::size_t differ = 0, total = 0;
    for (std::size_t i = 0; i < got.size(); ++i)
      if (i % 263 >= 259) {
        ++total;
        differ += got[i] != static_cast<float>(want.data[i]);
      }
    EXPECT_LE(static_cast<double>(differ), 0.005 * static_cast<double>(total));
    ++compared;
  }
  EXPECT_GE(compared, 4);
}

TEST(ReferenceEncode, MirroredJointsGiveMirroredReencoding) {
  H3D_REQUIRE_REFERENCE();
  ClipOptions opt;
  opt.to = Target::kFeatures;
  opt.mirror = true;
  std::vector<std::size_t> shape;
  const std::vector<float> got =
      convert_file(ref_path("humanml3d/new_joints/012314.npy"), opt, shape);
  const auto want =
      npy::load<double>(ref_path("humanml3d/reencoded/M012314_from_mirrored_joints.npy"));
  ASSERT_EQ(shape, want.shape);
  EXPECT_LT(max_diff(got, want.data, 263, 0, 259).max_abs, 1e-4);
}

TEST(ReferenceEncode, QuirksAreTheDefaultAndFixesChangeTheResult) {
  H3D_REQUIRE_REFERENCE();
  const std::string in = ref_path("humanml3d/new_joints/012314.npy");
  const auto want = npy::load<double>(ref_path("humanml3d/reencoded/012314.npy"));
  for (int fix = 0; fix < 2; ++fix) {
    ClipOptions opt;
    opt.to = Target::kFeatures;
    if (fix == 0) opt.encode.swapped_ik_hips = false;
    if (fix == 1) opt.encode.identity_first_root = false;
    std::vector<std::size_t> shape;
    const std::vector<float> got = convert_file(in, opt, shape);
    EXPECT_GT(max_diff(got, want.data, 263, 0, 259).max_abs, 1e-3)
        << "fix " << fix << " has no effect";
  }
}

// The seed's own sample: normalised generator output -> denormalise (its Mean/Std) -> first 53 rows
// -> decode -> Gaussian smoothing sigma 2.5 (mode nearest) gives 001.npy (claimed to 1.5e-8).
TEST(ReferenceSeed, DenormCutDecodeSmoothGives001) {
  H3D_REQUIRE_REFERENCE();
  ClipOptions opt;
  opt.to = Target::kJoints;
  opt.denorm = corpus::load_normalization(ref_path("text2motion-nao/Mean.npy"),
                                          ref_path("text2motion-nao/Std.npy"));
  opt.length = 53;
  opt.smooth_sigma = 2.5;
  std::vector<std::size_t> shape;
  const std::vector<float> got = convert_file(
      ref_path("text2motion-nao/A_person_raises_his_right_arm_and_then_lowers_it.npy"), opt, shape);
  const auto want = npy::load<double>(ref_path("text2motion-nao/001.npy"));
  ASSERT_EQ(shape, want.shape);
  EXPECT_LT(max_diff(got, want.data, 66, 0, 66).max_abs, 1e-5);
}

TEST(ReferenceSeed, MirrorOf001) {
  H3D_REQUIRE_REFERENCE();
  ClipOptions opt;
  opt.to = Target::kJoints;
  opt.mirror = true;
  std::vector<std::size_t> shape;
  const std::vector<float> got = convert_file(ref_path("text2motion-nao/001.npy"), opt, shape);
  const auto want = npy::load<double>(ref_path("text2motion-nao/001_mirror.npy"));
  ASSERT_EQ(shape, want.shape);
  EXPECT_LT(max_diff(got, want.data, 66, 0, 66).max_abs, 1e-6);
}

TEST(ReferenceDecode, GeneratorOutputWithWrongPairIsFlagged) {
  H3D_REQUIRE_REFERENCE();
  // MoMask's example is unnormalised already: decoding it as is is plausible, "denormalising" it
  // again with the evaluator's pair is not.
  ClipOptions opt;
  opt.to = Target::kJoints;
  std::vector<std::size_t> shape;
  ClipWorkspace ws;
  ClipOutput out;
  npy::load(ref_path("humanml3d/generator-outputs/momask_example_000612.npy"), ws.input, ws.file);
  convert_clip(opt, ws, out);
  EXPECT_TRUE(out.warnings.empty()) << out.warnings.front();
  opt.denorm = corpus::load_normalization(ref_path("humanml3d/t2m_mean.npy"),
                                          ref_path("humanml3d/t2m_std.npy"));
  convert_clip(opt, ws, out);
  EXPECT_FALSE(out.warnings.empty());
}
