// The angle signal network's model files: the seed's weights reproduce its outputs; save/load round
// trips.

#include <gtest/gtest.h>
#include <algorithm>
#include <cmath>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "formats/npz.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/robot_model.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;
using namespace h3d::mapper;

namespace {
const char* kNaoqi26[] = {"HeadYaw",        "LHipYawPitch",  "LShoulderPitch", "RHipYawPitch",
                          "RShoulderPitch", "HeadPitch",     "LHipRoll",       "LShoulderRoll",
                          "RHipRoll",       "RShoulderRoll", "LHipPitch",      "LElbowYaw",
                          "RHipPitch",      "RElbowYaw",     "LKneePitch",     "LElbowRoll",
                          "RKneePitch",     "RElbowRoll",    "LAnklePitch",    "LWristYaw",
                          "RAnklePitch",    "RWristYaw",     "LAnkleRoll",     "LHand",
                          "RAnkleRoll",     "RHand"};
}  // namespace

TEST(AngleNet, SeedWeightsReproduceTheSeedsOutputs) {
  H3D_REQUIRE_REFERENCE();
  const std::string dir = test::reference_dir() + "/text2motion-nao/";
  const AngleNet net = AngleNet::load(dir + "angle_signal_net_best.npz");
  EXPECT_EQ(net.mlp().spec().inputs, 28);
  EXPECT_EQ(net.mlp().spec().hidden, (std::vector<int>{128, 128}));
  EXPECT_TRUE(net.mlp().spec().batch_norm);
  const auto spec = npy::load<float>(dir + "001_limb_spec.npy");
  const auto want = npy::load<double>(dir + "001_joint_angles_26.npy");
  const std::size_t T = spec.dim(0);
  std::vector<float> q(T * 21);
  AnglePredictor(net).predict(spec.data.data(), T, q.data());
  const auto& names = JointMap::nao().joints;
  double worst = 0;
  for (std::size_t j = 0; j < 21; ++j) {
    const auto col = static_cast<std::size_t>(
        std::find(std::begin(kNaoqi26), std::end(kNaoqi26), names[j]) - std::begin(kNaoqi26));
    ASSERT_LT(col, 26u) << names[j];
    for (std::size_t t = 0; t < T; ++t)
      worst = std::max(worst, std::fabs(q[t * 21 + j] - want.data[t * 26 + col]));
  }
  EXPECT_LT(worst, 1e-4);
}

TEST(AngleNet, SaveLoadRoundTripKeepsPredictionsAndMetadata) {
  nn::MlpSpec spec;
  AngleNet net(spec, Eigen::VectorXd::Constant(21, -1.0), Eigen::VectorXd::Constant(21, 2.0));
  nn::Rng rng(9);
  net.mlp().init(rng);
  net.info().spec_mode = "robust";
  net.info().training = R"({"epochs": 3})";
  const std::string path = test::scratch_dir() + "/model.npz";
  net.save(path);
  const AngleNet back = AngleNet::load(path);
  EXPECT_EQ(back.info().spec_mode, "robust");
  EXPECT_NE(back.info().training.find("epochs"), std::string::npos);
  std::vector<float> x(5 * 28);
  for (std::size_t k = 0; k < x.size(); ++k)
    x[k] = static_cast<float>(std::sin(0.37 * static_cast<double>(k)));
  std::vector<float> a(5 * 21), b(5 * 21);
  AnglePredictor(net).predict(x.data(), 5, a.data());
  AnglePredictor(back).predict(x.data(), 5, b.data());
  for (std::size_t k = 0; k < a.size(); ++k) {
    EXPECT_NEAR(a[k], b[k], 1e-5);
    EXPECT_GE(a[k], -1.0f);
    EXPECT_LE(a[k], 2.0f);
  }
}

TEST(AngleNet, DamagedModelFilesAreErrors) {
  const std::string dir = test::scratch_dir();
  EXPECT_THROW(AngleNet::load(dir + "/missing.npz"), Error);
  npz::Writer w;
  const std::vector<float> v(4, 0.f);
  w.add("something", {4}, v.data());
  w.save(dir + "/other.npz");
  try {
    AngleNet::load(dir + "/other.npz");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not an angle network"), std::string::npos);
  }
}

TEST(AngleNet, ModelArgumentsNameTheBundledModels) {
  EXPECT_EQ(resolve_model_path(""), default_model_path());
  EXPECT_EQ(resolve_model_path("default"), default_model_path());
  EXPECT_EQ(resolve_model_path("fast"), fast_model_path());
  EXPECT_EQ(resolve_model_path("some/model.npz"), "some/model.npz");
  // Both bundled models load, are limbs networks and keep their angles within the limits.
  for (const std::string& path : {default_model_path(), fast_model_path()}) {
    const AngleNet net = AngleNet::load(path);
    EXPECT_EQ(net.arch(), NetArch::kLimbs) << path;
    std::vector<float> spec(28, 0.0f), q(21);
    for (int limb = 0; limb < 4; ++limb) spec[static_cast<std::size_t>(limb * 7 + 3)] = 1.0f;
    AnglePredictor(net).predict(spec.data(), 1, q.data());
    const RobotModel& m = RobotModel::nao();
    for (int j = 0; j < 21; ++j) {
      EXPECT_GE(q[static_cast<std::size_t>(j)], m.lower()[j]) << path;
      EXPECT_LE(q[static_cast<std::size_t>(j)], m.upper()[j]) << path;
    }
  }
}
