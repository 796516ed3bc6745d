// The fast predictor's instruction-set variants (default, AVX2 + FMA, AVX-512): each one this CPU
// runs agrees with the double-precision forward pass, does not make a frame's angles depend on its
// block, and agrees with the other variants to float rounding; for both architectures, sigmoid and
// clamp outputs, ReLU and ELU, and widths that are not multiples of any variant's register blocking.

#include <gtest/gtest.h>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "formats/error.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/robot_model.hpp"
#include "tests/unit/mapper/random_specs.hpp"
#include "mapper/src/predictor_isa.hpp"

using namespace h3d;
using namespace h3d::mapper;
using detail::PredictorIsa;

namespace {

// Puts the process-wide variant back however the test ends.
struct IsaGuard {
  PredictorIsa saved = detail::predictor_isa();
  ~IsaGuard() { detail::set_predictor_isa(saved); }
};

std::vector<PredictorIsa> supported_isas() {
  std::vector<PredictorIsa> v;
  for (PredictorIsa isa : detail::kPredictorIsas)
    if (detail::isa_supported(isa)) v.push_back(isa);
  return v;
}

using testing_poses::random_specs;

struct Config {
  const char* name;
  NetArch arch;
  NetOutput output;
  nn::Activation activation;
  bool batch_norm;
  std::vector<int> hidden, leg_hidden;  // leg_hidden: limbs only
  int features;                         // limbs only
  int outputs = 21;                     // full only: other counts with made-up limits
};

AngleNet make_net(const Config& c, std::uint64_t seed) {
  const RobotModel& m = RobotModel::nao();
  nn::MlpSpec spec;
  spec.activation = c.activation;
  spec.batch_norm = c.batch_norm;
  spec.hidden = c.hidden;
  AngleNet net;
  if (c.arch == NetArch::kFull) {
    spec.outputs = c.outputs;
    Eigen::VectorXd lower = m.lower(), upper = m.upper();
    if (c.outputs != 21) {
      lower.resize(c.outputs), upper.resize(c.outputs);
      for (int j = 0; j < c.outputs; ++j) lower[j] = -1 - 0.1 * j, upper[j] = 1.5 + 0.05 * j;
    }
    net = AngleNet(spec, lower, upper);
  } else {
    LimbNetSpec limbs;
    limbs.arm_hidden = c.hidden;
    limbs.leg_hidden = c.leg_hidden;
    limbs.features = c.features;
    net = AngleNet(spec, limbs, LimbLayout::from_model(m), m.lower(), m.upper());
  }
  net.set_output(c.output);
  nn::Rng rng(seed);
  net.init(rng);
  // Larger raw outputs than a fresh network's: beyond the clamp's limits and into the sigmoid's
  // tails in some frames.
  net.mlp().layers.back().W.value *= 4.0;
  if (c.arch == NetArch::kLimbs) net.leg_mlp().layers.back().W.value *= 4.0;
  return net;
}

const std::vector<Config>& configs() {
  using A = nn::Activation;
  static const std::vector<Config> c = {
      {"full relu sigmoid", NetArch::kFull, NetOutput::kSigmoid, A::kReLU, true, {24, 13}, {}, 0},
      {"full relu clamp", NetArch::kFull, NetOutput::kClamp, A::kReLU, false, {13}, {}, 0},
      {"full elu sigmoid", NetArch::kFull, NetOutput::kSigmoid, A::kELU, true, {13, 24}, {}, 0},
      {"full elu clamp", NetArch::kFull, NetOutput::kClamp, A::kELU, true, {24, 13, 7}, {}, 0},
      // Outputs in whole tiles, or the last 7 (4 + 2 + 1 values per frame at the end), or 2.
      {"full relu sigmoid 24 outputs", NetArch::kFull, NetOutput::kSigmoid, A::kReLU, true, {13}, {}, 0, 24},
      {"full elu clamp 23 outputs", NetArch::kFull, NetOutput::kClamp, A::kELU, false, {13}, {}, 0, 23},
      {"full relu clamp 10 outputs", NetArch::kFull, NetOutput::kClamp, A::kReLU, true, {24}, {}, 0, 10},
      {"limbs relu sigmoid", NetArch::kLimbs, NetOutput::kSigmoid, A::kReLU, true, {24, 13}, {13}, 0},
      {"limbs relu clamp", NetArch::kLimbs, NetOutput::kClamp, A::kReLU, true, {13, 24}, {24, 13}, 1},
      {"limbs elu sigmoid", NetArch::kLimbs, NetOutput::kSigmoid, A::kELU, false, {24}, {13, 7}, 2},
      {"limbs elu clamp", NetArch::kLimbs, NetOutput::kClamp, A::kELU, true, {13, 13}, {24, 24}, 1},
  };
  return c;
}

}  // namespace

TEST(AngleNetIsa, TheDefaultVariantAlwaysRunsAndUnsupportedOnesAreRefused) {
  IsaGuard guard;
  EXPECT_TRUE(detail::isa_compiled(PredictorIsa::kDefault));
  EXPECT_TRUE(detail::isa_supported(PredictorIsa::kDefault));
  EXPECT_TRUE(detail::isa_supported(detail::predictor_isa()));
  for (PredictorIsa isa : detail::kPredictorIsas) {
    if (detail::isa_supported(isa)) {
      detail::set_predictor_isa(isa);
      EXPECT_EQ(detail::predictor_isa(), isa);
    } else {
      EXPECT_THROW(detail::set_predictor_isa(isa), Error) << detail::isa_name(isa);
    }
  }
  EXPECT_STREQ(detail::isa_name(PredictorIsa::kAvx2), "avx2");
}

TEST(AngleNetIsa, EveryVariantAgreesWithTheForwardPassAndTheOthers) {
  IsaGuard guard;
  const std::vector<PredictorIsa> isas = supported_isas();
  std::string names;
  for (PredictorIsa isa : isas) names += std::string(" ") + detail::isa_name(isa);
  std::printf("predictor variants run on this CPU:%s\n", names.c_str());
  const int T = 45;  // 32 + 13 (full) and 2 x 16 + 13 (limbs) frames: partial blocks
  const nn::Mat<double> X = random_specs(T, 41);
  std::vector<float> spec(static_cast<std::size_t>(T) * 28);
  for (int t = 0; t < T; ++t)
    for (int k = 0; k < 28; ++k) spec[static_cast<std::size_t>(t * 28 + k)] = static_cast<float>(X(k, t));
  std::uint64_t seed = 100;
  for (const Config& c : configs()) {
    SCOPED_TRACE(c.name);
    AngleNet net = make_net(c, ++seed);
    if (c.batch_norm) net.forward(random_specs(64, seed), true);  // running statistics move
    nn::Mat<double> Q = net.forward(X, false);
    net.scale_outputs(Q);
    const int J = net.outputs();
    std::vector<std::vector<float>> by_isa;
    for (PredictorIsa isa : isas) {
      SCOPED_TRACE(detail::isa_name(isa));
      detail::set_predictor_isa(isa);
      AnglePredictor pred(net);
      // One value past the frames: written by no variant.
      const float canary = -1234.5f;
      std::vector<float> q(static_cast<std::size_t>(T * J) + 1, canary),
          one(static_cast<std::size_t>(J) + 1, canary);
      pred.predict(spec.data(), static_cast<std::size_t>(T), q.data());
      EXPECT_EQ(q.back(), canary);
      double worst = 0, worst_single = 0;
      int clamped = 0;
      for (int t = 0; t < T; ++t) {
        pred.predict(spec.data() + t * 28, 1, one.data());
        EXPECT_EQ(one.back(), canary);
        for (int j = 0; j < J; ++j) {
          const float v = q[static_cast<std::size_t>(t * J + j)];
          const auto lo = static_cast<float>(net.lower()[j]), hi = static_cast<float>(net.upper()[j]);
          worst = std::max(worst, std::fabs(v - Q(j, t)));
          worst_single = std::max(
              worst_single, static_cast<double>(std::fabs(v - one[static_cast<std::size_t>(j)])));
          EXPECT_GE(v, lo);
          EXPECT_LE(v, hi);
          clamped += v == lo || v == hi;
        }
      }
      EXPECT_LT(worst, 2e-5);
      EXPECT_EQ(worst_single, 0.0);  // a frame's angles do not depend on its block
      if (c.output == NetOutput::kClamp) {
        EXPECT_GT(clamped, 0);  // the clamp is exercised
      }
      by_isa.push_back(std::move(q));
    }
    // The variants differ only in rounding (FMA or not, the exp's evaluation): here ~1e-6 rad,
    // as much as each differs from the double pass.
    for (std::size_t a = 1; a < by_isa.size(); ++a) {
      double d = 0;
      for (std::size_t k = 0; k < by_isa[0].size(); ++k)
        d = std::max(d, static_cast<double>(std::fabs(by_isa[a][k] - by_isa[0][k])));
      EXPECT_LT(d, 4e-6) << detail::isa_name(isas[a]) << " vs " << detail::isa_name(isas[0]);
    }
  }
}

// After a ReLU layer, an input that is zero in every sample of a tile is left out of the tile's
// sums. Here half the first hidden units are dead (always zero: left out of every tile) and the
// others are off in some frames only (left out where a tile holds none of those frames): every
// frame's angles are the same bits alone (a tile of one frame and its padding) as among 44 others,
// and agree with the double pass, on every variant.
TEST(AngleNetIsa, InputsZeroInAWholeTileAreLeftOutWithoutChangingABit) {
  IsaGuard guard;
  const int T = 45;
  const nn::Mat<double> X = random_specs(T, 7);
  std::vector<float> spec(static_cast<std::size_t>(T) * 28);
  for (int t = 0; t < T; ++t)
    for (int k = 0; k < 28; ++k)
      spec[static_cast<std::size_t>(t * 28 + k)] = static_cast<float>(X(k, t));
  for (const NetArch arch : {NetArch::kFull, NetArch::kLimbs}) {
    SCOPED_TRACE(arch == NetArch::kFull ? "full" : "limbs");
    Config c{"", arch, NetOutput::kClamp, nn::Activation::kReLU, false, {32, 24}, {24, 32}, 2};
    AngleNet net = make_net(c, 5);
    for (auto* mlp : {&net.mlp(), &net.leg_mlp()}) {
      if (mlp->layers.empty()) continue;
      auto& first = mlp->layers.front();
      for (Eigen::Index o = 0; o < first.b.value.rows(); ++o)
        first.b.value(o, 0) = o % 2 == 0 ? -1e3 : first.b.value(o, 0) - 0.3;
    }
    nn::Mat<double> Q = net.forward(X, false);
    net.scale_outputs(Q);
    const int J = net.outputs();
    for (PredictorIsa isa : supported_isas()) {
      SCOPED_TRACE(detail::isa_name(isa));
      detail::set_predictor_isa(isa);
      AnglePredictor pred(net);
      std::vector<float> q(static_cast<std::size_t>(T * J)), one(static_cast<std::size_t>(J));
      pred.predict(spec.data(), static_cast<std::size_t>(T), q.data());
      int differ = 0;
      double worst = 0;
      for (int t = 0; t < T; ++t) {
        pred.predict(spec.data() + t * 28, 1, one.data());
        for (int j = 0; j < J; ++j) {
          const float v = q[static_cast<std::size_t>(t * J + j)];
          differ += std::memcmp(&v, &one[static_cast<std::size_t>(j)], sizeof v) != 0;
          worst = std::max(worst, std::fabs(v - Q(j, t)));
        }
      }
      EXPECT_EQ(differ, 0);
      EXPECT_LT(worst, 2e-5);
    }
  }
}
