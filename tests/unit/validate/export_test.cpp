// Controller clips (validate/export.hpp): every guarantee of ClipExporter::make() as a property on
// random and adversarial inputs (angles far outside the limits, jumps far above the speed limits,
// one frame, very short clips, blends of 0), each checked here against the robot model directly
// (not the clip's own copy of its limits); PCHIP passes through the frames and never leaves the
// range of two neighbouring frames; the writers' bytes parse back (CSV, JSON, NAOqi and YAML by
// small readers written here, npy by formats/npy.hpp) to the same float32 values; the seed style
// against the seed's own 001_joint_commands_12ms_26.npy.

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/robot_model.hpp"
#include "tests/support/test_support.hpp"
#include "validate/export.hpp"

using namespace h3d;
using namespace h3d::validate;

namespace {

const mapper::RobotModel& nao() { return mapper::RobotModel::nao(); }

std::size_t index_of(const std::vector<std::string>& v, const std::string& s) {
  return static_cast<std::size_t>(std::find(v.begin(), v.end(), s) - v.begin());
}

// The speed limit a clip must respect for controller joint i, from the model and nao.md's table.
double speed_limit(std::size_t i, SpeedLimits which) {
  const double urdf = nao().controller_velocity(i);
  const double act = nao_actuator_speed(nao().map().controller_joints[i]);
  switch (which) {
    case SpeedLimits::kUrdf: return urdf;
    case SpeedLimits::kActuator: return act > 0 ? act : urdf;
    case SpeedLimits::kStrictest: return act > 0 ? std::min(urdf, act) : urdf;
  }
  return urdf;
}

std::vector<float> default_row() {
  const auto& m = nao();
  std::vector<double> d(m.dof()), c(m.controller_size());
  for (std::size_t k = 0; k < m.dof(); ++k) d[k] = m.default_pose()[static_cast<Eigen::Index>(k)];
  m.to_controller(d.data(), c.data());
  return std::vector<float>(c.begin(), c.end());
}

// Every guarantee of make(), checked against the model; `what` names the case in failures.
void expect_guarantees(const ControllerClip& clip, const ExportOptions& opt,
                       const std::string& what) {
  SCOPED_TRACE(what);
  const auto& m = nao();
  const std::size_t n = m.controller_size();
  ASSERT_EQ(clip.names, m.map().controller_joints);
  ASSERT_GE(clip.rows, 1u);
  ASSERT_EQ(clip.angles.size(), clip.rows * n);
  EXPECT_EQ(clip.blend_in_rows + clip.clip_rows + clip.blend_out_rows, clip.rows);
  EXPECT_DOUBLE_EQ(clip.dt, opt.rate_ms / 1000);
  const double dt = opt.rate_ms / 1000;
  double worst_limit = 0, worst_speed = 0;
  for (std::size_t k = 0; k < clip.rows; ++k)
    for (std::size_t j = 0; j < n; ++j) {
      const auto [lo, hi] = m.controller_limits(j);
      const double v = clip.at(k, j);
      ASSERT_TRUE(std::isfinite(v));
      worst_limit = std::max({worst_limit, lo - v, v - hi});
      if (k > 0) {
        const double step = std::abs(v - static_cast<double>(clip.at(k - 1, j)));
        const double lim = speed_limit(j, opt.speed_limits) * opt.velocity_scale;
        if (lim > 0) worst_speed = std::max(worst_speed, step / (lim * dt));
      }
    }
  EXPECT_LE(worst_limit, 0.0) << "an angle outside the joint limits";
  EXPECT_LE(worst_speed, 1.0) << "a step above the speed limit";
  const std::size_t lh = index_of(clip.names, "LHipYawPitch"),
                    rh = index_of(clip.names, "RHipYawPitch");
  for (std::size_t k = 0; k < clip.rows; ++k) ASSERT_EQ(clip.at(k, lh), clip.at(k, rh)) << k;
  const std::vector<float> d = default_row();
  for (std::size_t j = 0; j < n; ++j) {
    EXPECT_EQ(clip.at(0, j), d[j]) << "first row, " << clip.names[j];
    EXPECT_EQ(clip.at(clip.rows - 1, j), d[j]) << "last row, " << clip.names[j];
  }
  EXPECT_TRUE(check_clip(clip, m).ok());
}

std::vector<double> random_clip(std::mt19937& rng, std::size_t T, double spread, bool jumps) {
  const auto& m = nao();
  const std::size_t dof = m.dof();
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> q(T * dof);
  std::vector<double> cur(dof);
  for (std::size_t d = 0; d < dof; ++d)
    cur[d] = m.default_pose()[static_cast<Eigen::Index>(d)];
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t d = 0; d < dof; ++d) {
      const double lo = m.lower()[static_cast<Eigen::Index>(d)],
                   hi = m.upper()[static_cast<Eigen::Index>(d)], mid = (lo + hi) / 2,
                   half = (hi - lo) / 2;
      if (jumps)  // anywhere in a range `spread` times the joint's, every frame
        cur[d] = mid + spread * half * (2 * u(rng) - 1);
      else  // a random walk of small steps
        cur[d] = std::clamp(cur[d] + 0.05 * (2 * u(rng) - 1), lo, hi);
      q[t * dof + d] = cur[d];
    }
  return q;
}

}  // namespace

TEST(ExportOptions, ValidatesAndParses) {
  ExportOptions o;
  std::string why;
  EXPECT_TRUE(o.IsValid(&why)) << why;
  o.rate_ms = 0;
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_NE(why.find("cycle"), std::string::npos);
  o = {};
  o.blend_in_s = -1;
  EXPECT_FALSE(o.IsValid(&why));
  o = {};
  o.velocity_scale = 1.5;
  EXPECT_FALSE(o.IsValid(&why));
  o = {};
  o.input_fps = std::nan("");
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_THROW(ClipExporter(nao(), o), Error);
  EXPECT_EQ(parse_export_interp("seed"), ExportInterp::kSeed);
  EXPECT_THROW(parse_export_interp("cubic"), Error);
  EXPECT_EQ(parse_speed_limits("urdf"), SpeedLimits::kUrdf);
  EXPECT_EQ(parse_export_format("ros2"), ExportFormat::kRos2);
  EXPECT_STREQ(export_extension(ExportFormat::kNaoqi), ".naoqi.json");
  EXPECT_THROW(parse_export_format("bvh"), Error);
  EXPECT_DOUBLE_EQ(nao_actuator_speed("RShoulderPitch"), 7.0);
  EXPECT_DOUBLE_EQ(nao_actuator_speed("LKneePitch"), 6.4);
  EXPECT_DOUBLE_EQ(nao_actuator_speed("RAnkleRoll"), 4.0);
  EXPECT_DOUBLE_EQ(nao_actuator_speed("LHipYawPitch"), 4.0);
  EXPECT_DOUBLE_EQ(nao_actuator_speed("LHand"), 0.0);
}

TEST(ExportClip, GuaranteesHoldOnRandomAndAdversarialInputs) {
  std::mt19937 rng(20240601);
  const std::size_t lengths[] = {1, 2, 3, 5, 17, 53, 120};
  const ExportInterp interps[] = {ExportInterp::kPchip, ExportInterp::kLinear, ExportInterp::kSeed};
  const double blends[][2] = {{3, 3}, {0, 0}, {0.05, 1}, {1.5, 0}};
  const double rates[] = {12, 5, 40};
  std::size_t cases = 0, limited = 0, clamped = 0;
  for (std::size_t T : lengths)
    for (int kind = 0; kind < 3; ++kind)
      for (ExportInterp interp : interps)
        for (const auto& b : blends) {
          ExportOptions o;
          o.interp = interp;
          o.blend_in_s = b[0];
          o.blend_out_s = b[1];
          o.rate_ms = rates[cases % 3];
          o.speed_limits = static_cast<SpeedLimits>(cases % 3);
          o.velocity_scale = cases % 5 == 0 ? 0.5 : 1.0;
          // kind 0: a slow walk within the limits; 1: every frame anywhere within the limits
          // (jumps far above the speed limits); 2: anywhere within 3 times the limits' range.
          const auto q = random_clip(rng, T, kind == 2 ? 3.0 : 1.0, kind > 0);
          const ControllerClip clip = ClipExporter(nao(), o).make(q.data(), T);
          std::ostringstream what;
          what << "T " << T << " kind " << kind << " interp " << export_interp_name(interp)
               << " blend " << b[0] << "/" << b[1] << " rate " << o.rate_ms;
          expect_guarantees(clip, o, what.str());
          if (kind == 2) {
            EXPECT_GT(clip.clamped, 0u) << what.str();
          }
          limited += clip.speed_limited > 0;
          clamped += clip.clamped > 0;
          ++cases;
        }
  EXPECT_GT(limited, 10u);  // the adversarial inputs did reach the limiter
  EXPECT_GT(clamped, 10u);
}

TEST(ExportClip, OneFrameAtTheDefaultPoseWithoutBlendsIsOneRow) {
  const auto& m = nao();
  std::vector<double> d(m.dof());
  for (std::size_t k = 0; k < m.dof(); ++k) d[k] = m.default_pose()[static_cast<Eigen::Index>(k)];
  ExportOptions o;
  o.blend_in_s = o.blend_out_s = 0;
  const ControllerClip c = ClipExporter(m, o).make(d.data(), 1);
  EXPECT_EQ(c.rows, 1u);
  expect_guarantees(c, o, "one frame at the default pose");
  o.blend_in_s = o.blend_out_s = 3;
  const ControllerClip c3 = ClipExporter(m, o).make(d.data(), 1);
  EXPECT_EQ(c3.rows, 250u + 1u + 250u);  // 3 s = 250 cycles in, the frame, 250 out
  expect_guarantees(c3, o, "one frame, 3 s blends");
}

TEST(ExportClip, BlendsOfZeroAreTheFastestTheSpeedLimitsAllow) {
  const auto& m = nao();
  std::vector<double> q(m.dof());
  for (std::size_t k = 0; k < m.dof(); ++k) q[k] = m.upper()[static_cast<Eigen::Index>(k)];
  ExportOptions o;
  o.blend_in_s = o.blend_out_s = 0;
  const ControllerClip c = ClipExporter(m, o).make(q.data(), 1);
  expect_guarantees(c, o, "one frame at the upper limits, no blend");
  EXPECT_TRUE(c.blend_in_extended);
  EXPECT_GT(c.blend_in_rows, 1u);
  // Minimal: with one interval fewer, some joint would move faster than its limit. The largest
  // distance over speed decides: n = ceil(1.875 * max |delta| / (v dt)).
  double need = 0;
  const std::vector<float> d = default_row();
  std::vector<double> cq(m.controller_size());
  m.to_controller(q.data(), cq.data());
  for (std::size_t j = 0; j < m.controller_size(); ++j) {
    const double v = speed_limit(j, SpeedLimits::kStrictest);
    if (v > 0) need = std::max(need, 1.875 * std::abs(cq[j] - d[j]) / (v * 0.012));
  }
  EXPECT_NEAR(static_cast<double>(c.blend_in_rows), std::ceil(need), 1.0);
  // A short blend asked for is extended, with a warning.
  o.blend_in_s = 0.1;
  const ControllerClip c2 = ClipExporter(m, o).make(q.data(), 1);
  expect_guarantees(c2, o, "0.1 s blend");
  EXPECT_TRUE(c2.blend_in_extended);
  bool warned = false;
  for (const auto& w : c2.warnings) warned |= w.find("blend-in extended") != std::string::npos;
  EXPECT_TRUE(warned);
}

TEST(ExportClip, PchipPassesThroughTheFramesAndNeverLeavesTheirRange) {
  std::mt19937 rng(7);
  const auto& m = nao();
  const std::size_t dof = m.dof(), T = 61;
  // Slow enough for the speed limits (0.04 rad per 50 ms frame at most), with plateaus at the
  // limits and sharp turns: where a C2 spline would overshoot.
  std::vector<double> q(T * dof);
  std::uniform_real_distribution<double> u(0, 1);
  for (std::size_t d = 0; d < dof; ++d) {
    const double lo = m.lower()[static_cast<Eigen::Index>(d)];
    double v = m.default_pose()[static_cast<Eigen::Index>(d)];
    for (std::size_t t = 0; t < T; ++t) {
      if (t > 10 && t < 20) v = std::max(lo, v - 0.04);  // down to the limit and hold
      if (t >= 30) v += 0.02 * (2 * u(rng) - 1);
      q[t * dof + d] = std::clamp(v, lo, m.upper()[static_cast<Eigen::Index>(d)]);
    }
  }
  ExportOptions o;
  const ControllerClip c = ClipExporter(m, o).make(q.data(), T);
  expect_guarantees(c, o, "pchip");
  EXPECT_EQ(c.speed_limited, 0u);
  EXPECT_EQ(c.clip_rows, static_cast<std::size_t>(std::ceil(60 * 50 / 12.0)) + 1);
  for (std::size_t d = 0; d < dof; ++d) {
    const std::size_t j = index_of(c.names, m.map().joints[d]);
    for (std::size_t r = 0; r < c.clip_rows; ++r) {
      const double s = std::min(static_cast<double>(r) * 12 * 20 / 1000.0, 60.0);
      const std::size_t i = std::min<std::size_t>(static_cast<std::size_t>(s), T - 2);
      const double a = q[i * dof + d], b = q[(i + 1) * dof + d];
      const double v = c.at(c.blend_in_rows + r, j);
      EXPECT_GE(v, std::min(a, b) - 1e-6) << m.map().joints[d] << " row " << r;
      EXPECT_LE(v, std::max(a, b) + 1e-6) << m.map().joints[d] << " row " << r;
      if (r % 25 == 0) {  // 25 cycles of 12 ms = 6 frames of 50 ms: on a frame
        EXPECT_NEAR(v, q[(r / 25 * 6) * dof + d], 1e-6) << m.map().joints[d] << " row " << r;
      }
    }
  }
}

TEST(ExportClip, JumpsAboveTheSpeedLimitsAreLimitedAndReported) {
  const auto& m = nao();
  const std::size_t dof = m.dof(), T = 20;
  std::vector<double> q(T * dof);
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t d = 0; d < dof; ++d)
      q[t * dof + d] = t < 10 ? m.lower()[static_cast<Eigen::Index>(d)]
                              : m.upper()[static_cast<Eigen::Index>(d)];  // a step of the range
  for (ExportInterp interp : {ExportInterp::kPchip, ExportInterp::kSeed}) {
    ExportOptions o;
    o.interp = interp;
    const ControllerClip c = ClipExporter(m, o).make(q.data(), T);
    expect_guarantees(c, o, export_interp_name(interp));
    EXPECT_GT(c.speed_limited, 0u);
    bool warned = false;
    for (const auto& w : c.warnings) warned |= w.find("speed limits") != std::string::npos;
    EXPECT_TRUE(warned);
  }
}

TEST(ExportClip, BadInputsAreErrorsNamingFrameAndJoint) {
  const auto& m = nao();
  ClipExporter ex(m, ExportOptions{});
  std::vector<double> q(3 * m.dof(), 0.0);
  EXPECT_THROW(ex.make(q.data(), 0), Error);
  q[2 * m.dof() + 4] = std::nan("");
  try {
    ex.make(q.data(), 3);
    FAIL() << "NaN accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("NaN"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("frame 2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(m.map().joints[4]), std::string::npos) << e.what();
  }
  q[2 * m.dof() + 4] = HUGE_VAL;
  EXPECT_THROW(ex.make(q.data(), 3), Error);
}

TEST(ExportClip, ControllerOrderInputEqualsTheControlledJoints) {
  std::mt19937 rng(3);
  const auto& m = nao();
  const std::size_t T = 30, dof = m.dof(), nc = m.controller_size();
  const auto q = random_clip(rng, T, 1.0, false);
  std::vector<double> q26(T * nc);
  for (std::size_t t = 0; t < T; ++t) m.to_controller(q.data() + t * dof, q26.data() + t * nc);
  ClipExporter ex(m, ExportOptions{});
  const ControllerClip a = ex.make(q.data(), T), b = ex.make_from_controller(q26.data(), T);
  EXPECT_EQ(a.angles, b.angles);
  EXPECT_TRUE(b.warnings.empty());
  q26[5 * nc + index_of(a.names, "RHipYawPitch")] += 0.1;  // breaks the coupling in the input
  q26[7 * nc + index_of(a.names, "HeadYaw")] = 0.3;
  const ControllerClip c = ex.make_from_controller(q26.data(), T);
  EXPECT_EQ(a.angles, c.angles);  // the clip keeps the coupling and the head at its default
  ASSERT_EQ(c.warnings.size(), 2u);  // in the controller's order: HeadYaw, then RHipYawPitch
  EXPECT_EQ(c.warnings[0].rfind("HeadYaw is not at its controller default", 0), 0u) << c.warnings[0];
  EXPECT_EQ(c.warnings[1].rfind("RHipYawPitch differs from the joint it mimics", 0), 0u)
      << c.warnings[1];
}

TEST(ExportClip, ADefaultPoseOutsideTheLimitsIsRefused) {
  mapper::JointMap map = mapper::JointMap::nao();
  const std::size_t k = index_of(map.joints, "LElbowRoll");
  map.default_pose[k] = 0.5;  // LElbowRoll's limits are [-1.54462, -0.0349066]
  mapper::LoadOptions lo;
  lo.load_meshes = false;
  try {
    const auto model = mapper::RobotModel::from_urdf_file(nao().source(), map, lo);
    EXPECT_THROW(ClipExporter(model, ExportOptions{}), Error);
  } catch (const Error&) {
    SUCCEED() << "the loader refuses it already";
  }
}

// --- formats
// -------------------------------------------------------------------------------------------

namespace {

ControllerClip sample_clip(ExportInterp interp = ExportInterp::kPchip) {
  std::mt19937 rng(11);
  const auto q = random_clip(rng, 25, 1.0, false);
  ExportOptions o;
  o.interp = interp;
  o.blend_in_s = 0.5;
  o.blend_out_s = 0.25;
  return ClipExporter(nao(), o).make(q.data(), 25);
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : s) {
    if (c == sep) {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}

std::vector<std::string> lines(const std::string& s) {
  auto v = split(s, '\n');
  if (!v.empty() && v.back().empty()) v.pop_back();
  return v;
}

// "[a, b, c]" -> {"a", "b", "c"}
std::vector<std::string> flow_list(std::string s) {
  const auto a = s.find('['), b = s.rfind(']');
  if (a == std::string::npos || b == std::string::npos || b < a) return {};
  s = s.substr(a + 1, b - a - 1);
  std::vector<std::string> out;
  if (s.find_first_not_of(' ') == std::string::npos) return out;
  for (auto& x : split(s, ',')) {
    const auto i = x.find_first_not_of(' '), j = x.find_last_not_of(' ');
    out.push_back(x.substr(i, j - i + 1));
  }
  return out;
}

float to_f(const std::string& s) { return static_cast<float>(std::strtod(s.c_str(), nullptr)); }

}  // namespace

TEST(ExportFormats, NpyAndSidecarReadBack) {
  const ControllerClip c = sample_clip();
  const std::string bytes = clip_npy(c);
  npy::Array<float> a;
  npy::decode(bytes.data(), bytes.size(), "clip.npy", a);
  ASSERT_EQ(a.shape, (std::vector<std::size_t>{c.rows, 26}));
  EXPECT_EQ(a.data, c.angles);
  EXPECT_EQ(npy::parse_header(bytes.data(), bytes.size(), "clip.npy").dtype.str(), "<f4");
  ExportOptions o;
  o.blend_in_s = 0.5;
  o.blend_out_s = 0.25;
  const auto j = nlohmann::json::parse(clip_sidecar_json(c, o, "in/clip.npy"));
  EXPECT_EQ(j["names"].get<std::vector<std::string>>(), c.names);
  EXPECT_EQ(j["rate_ms"].get<double>(), 12.0);
  EXPECT_EQ(j["dt"].get<double>(), 0.012);
  EXPECT_EQ(j["frames"].get<std::size_t>(), c.rows);
  EXPECT_EQ(j["source"].get<std::string>(), "in/clip.npy");
  EXPECT_EQ(j["input_frames"].get<std::size_t>(), 25u);
  EXPECT_EQ(j["rows"]["clip"].get<std::size_t>(), c.clip_rows);
  EXPECT_EQ(j["blend"]["in_s_requested"].get<double>(), 0.5);
  EXPECT_EQ(j["options"]["interp"].get<std::string>(), "pchip");
  EXPECT_EQ(j["speed_limited"].get<std::size_t>(), c.speed_limited);
  EXPECT_EQ(j["clamped"].get<std::size_t>(), c.clamped);
  const auto dp = j["default_pose"].get<std::vector<double>>();
  for (std::size_t i = 0; i < 26; ++i) EXPECT_EQ(static_cast<float>(dp[i]), c.at(0, i));
}

TEST(ExportFormats, CsvReadsBack) {
  const ControllerClip c = sample_clip();
  const auto ls = lines(clip_csv(c));
  ASSERT_EQ(ls.size(), c.rows + 1);
  const auto head = split(ls[0], ',');
  ASSERT_EQ(head.size(), 27u);
  EXPECT_EQ(head[0], "time_s");
  EXPECT_EQ(std::vector<std::string>(head.begin() + 1, head.end()), c.names);
  for (std::size_t k = 0; k < c.rows; ++k) {
    const auto f = split(ls[k + 1], ',');
    ASSERT_EQ(f.size(), 27u);
    EXPECT_NEAR(std::strtod(f[0].c_str(), nullptr), static_cast<double>(k) * 0.012, 1e-12);
    for (std::size_t j = 0; j < 26; ++j) ASSERT_EQ(to_f(f[j + 1]), c.at(k, j)) << k << " " << j;
  }
}

TEST(ExportFormats, JsonReadsBack) {
  const ControllerClip c = sample_clip();
  const auto j = nlohmann::json::parse(clip_json(c));
  EXPECT_EQ(j["names"].get<std::vector<std::string>>(), c.names);
  const auto t = j["times"].get<std::vector<double>>();
  const auto a = j["angles"].get<std::vector<std::vector<double>>>();
  ASSERT_EQ(t.size(), c.rows);
  ASSERT_EQ(a.size(), c.rows);
  for (std::size_t k = 0; k < c.rows; ++k) {
    EXPECT_EQ(t[k], c.time(k));
    ASSERT_EQ(a[k].size(), 26u);
    for (std::size_t i = 0; i < 26; ++i) ASSERT_EQ(static_cast<float>(a[k][i]), c.at(k, i));
  }
}

TEST(ExportFormats, NaoqiListsAreWhatAngleInterpolationTakes) {
  const ControllerClip c = sample_clip();
  const auto j = nlohmann::json::parse(clip_naoqi_json(c));
  EXPECT_EQ(j["names"].get<std::vector<std::string>>(), c.names);
  EXPECT_EQ(j["isAbsolute"].get<bool>(), true);
  const auto a = j["angleLists"].get<std::vector<std::vector<double>>>();
  const auto t = j["timeLists"].get<std::vector<std::vector<double>>>();
  ASSERT_EQ(a.size(), 26u);
  ASSERT_EQ(t.size(), 26u);
  for (std::size_t i = 0; i < 26; ++i) {
    ASSERT_EQ(a[i].size(), c.rows);
    ASSERT_EQ(t[i].size(), c.rows);
    EXPECT_GT(t[i][0], 0.0);
    for (std::size_t k = 0; k < c.rows; ++k) {
      ASSERT_EQ(static_cast<float>(a[i][k]), c.at(k, i));
      if (k > 0) {
        ASSERT_GT(t[i][k], t[i][k - 1]);
      }
      EXPECT_NEAR(t[i][k] - (k > 0 ? t[i][k - 1] : 0.0), 0.012, 1e-12);
    }
  }
}

TEST(ExportFormats, Ros2YamlIsAJointTrajectory) {
  const ControllerClip c = sample_clip();
  const auto ls = lines(clip_ros2_yaml(c));
  std::vector<std::string> names;
  std::vector<std::vector<std::string>> pos, vel;
  std::vector<long long> sec, nsec;
  bool header = false, frame = false;
  for (std::size_t i = 0; i < ls.size(); ++i) {
    const std::string& l = ls[i];
    if (l.rfind("header:", 0) == 0) header = true;
    if (l.rfind("  frame_id:", 0) == 0) frame = true;
    if (l.rfind("joint_names:", 0) == 0) names = flow_list(l);
    if (l.rfind("  - positions:", 0) == 0) pos.push_back(flow_list(l));
    if (l.rfind("    velocities:", 0) == 0) vel.push_back(flow_list(l));
    if (l.rfind("      sec:", 0) == 0) sec.push_back(std::atoll(l.c_str() + 10));
    if (l.rfind("      nanosec:", 0) == 0) nsec.push_back(std::atoll(l.c_str() + 14));
  }
  EXPECT_TRUE(header && frame);
  EXPECT_EQ(names, c.names);
  ASSERT_EQ(pos.size(), c.rows);
  ASSERT_EQ(vel.size(), c.rows);
  ASSERT_EQ(sec.size(), c.rows);
  ASSERT_EQ(nsec.size(), c.rows);
  for (std::size_t k = 0; k < c.rows; ++k) {
    ASSERT_EQ(pos[k].size(), 26u);
    ASSERT_EQ(vel[k].size(), 26u);
    EXPECT_EQ(sec[k] * 1000000000LL + nsec[k], static_cast<long long>(k) * 12000000LL);
    EXPECT_LT(nsec[k], 1000000000LL);
    for (std::size_t j = 0; j < 26; ++j) {
      ASSERT_EQ(to_f(pos[k][j]), c.at(k, j));
      const double v = std::strtod(vel[k][j].c_str(), nullptr);
      EXPECT_LE(std::abs(v), c.velocity[j] + 1e-6) << c.names[j];
      if (k == 0 || k + 1 == c.rows) {
        EXPECT_EQ(v, 0.0);
      } else {
        EXPECT_NEAR(v, (static_cast<double>(c.at(k + 1, j)) - c.at(k - 1, j)) / 0.024, 1e-4);
      }
    }
  }
}

TEST(ExportFormats, BytesAreDeterministic) {
  for (ExportFormat f : {ExportFormat::kNpy, ExportFormat::kCsv, ExportFormat::kJson,
                         ExportFormat::kNaoqi, ExportFormat::kRos2})
    EXPECT_EQ(clip_bytes(sample_clip(), f), clip_bytes(sample_clip(), f));
}

// --- the seed's export
// ---------------------------------------------------------------------------------

TEST(ExportReference, SeedStyleReproducesTheSeedsCommands) {
  H3D_REQUIRE_REFERENCE();
  const std::string dir = test::reference_dir() + "/text2motion-nao/";
  const auto in = npy::load<double>(dir + "001_joint_angles_26.npy");
  const auto want = npy::load<double>(dir + "001_joint_commands_12ms_26.npy");
  ASSERT_EQ(want.shape, (std::vector<std::size_t>{471, 26}));
  ExportOptions o;
  o.interp = ExportInterp::kSeed;
  const ControllerClip c = ClipExporter(nao(), o).make_from_controller(in.data.data(), 53);
  expect_guarantees(c, o, "seed");
  EXPECT_EQ(c.blend_in_rows, 250u);
  EXPECT_EQ(c.clip_rows, 221u);
  EXPECT_EQ(c.blend_out_rows, 250u);  // the seed has none; ours ends at the default pose
  EXPECT_EQ(c.speed_limited, 0u);
  EXPECT_EQ(c.clamped, 0u);
  double blend = 0, clip = 0, sum = 0;
  for (std::size_t k = 0; k < 471; ++k)
    for (std::size_t j = 0; j < 26; ++j) {
      const double e = std::abs(c.at(k, j) - want.data[k * 26 + j]);
      if (k < 250) {
        blend = std::max(blend, e);
      } else {
        clip = std::max(clip, e);
        sum += e;
      }
    }
  // The blend: np.linspace(default, frame 0, 250), float32 rounding apart.
  EXPECT_LT(blend, 1e-6);
  // The clip: the seed's 160 Hz curve rounds the corners at the frames where np.interp does not
  // (see docs/export.md): 0.0105 rad at most, 1.1e-4 rad on average.
  EXPECT_LT(clip, 0.011);
  EXPECT_LT(sum / (221 * 26), 2e-4);
  std::printf("seed style vs 001_joint_commands_12ms_26.npy: blend %.3g rad, clip max %.4g rad, "
              "mean %.3g rad\n",
              blend, clip, sum / (221 * 26));
}
