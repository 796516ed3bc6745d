// Controller clips: resampling to the control cycle, limits, speed limits, the hip coupling,
// blends from and to the default pose, and the writers (npy + sidecar, csv, json, naoqi, ros2).

#include "validate/export.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <system_error>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/npy.hpp"

namespace h3d::validate {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// Peak speed of the minimum-jerk profile s(t) = 10 t^3 - 15 t^4 + 6 t^5 relative to the mean: any
// step of a blend sampled with n intervals moves at most kMinJerkPeak * |delta| / n.
constexpr double kMinJerkPeak = 1.875;
// The limiter and the blends keep each step this far (rad) below velocity * dt, so that rounding
// the clip to float32 (at most 1.5 ulp per value, 7.2e-7 rad per step for |q| < 4) cannot push a
// step above the limit.
constexpr double kStepMargin = 1e-6;

double min_jerk(double t) { return t * t * t * (10 + t * (-15 + 6 * t)); }

// float32 of v within [lo, hi] (v itself is within them): the nearest float, moved one ulp inwards
// when rounding put it outside.
float within(double v, double lo, double hi) {
  float f = static_cast<float>(v);
  if (static_cast<double>(f) < lo) f = std::nextafter(f, HUGE_VALF);
  if (static_cast<double>(f) > hi) f = std::nextafter(f, -HUGE_VALF);
  return f;
}

// Shortest text that reads back as the same float (or double); "0" for both zeros.
void put_num(std::string& s, float v) {
  if (v == 0) {
    s += '0';
    return;
  }
  char b[32];
  const auto r = std::to_chars(b, b + sizeof b, v);
  s.append(b, r.ptr);
}
void put_num(std::string& s, double v) {
  if (v == 0) {
    s += '0';
    return;
  }
  char b[32];
  const auto r = std::to_chars(b, b + sizeof b, v);
  s.append(b, r.ptr);
}
// A float as the double its shortest text denotes (for JSON written through nlohmann: 1.5707964
// rather than 1.5707963705062866; it reads back as the same float).
double tidy(float v) {
  std::string s;
  put_num(s, v);
  double d = 0;
  std::from_chars(s.data(), s.data() + s.size(), d);
  return d;
}

std::string num_str(double v) {
  std::string s;
  put_num(s, v);
  return s;
}

// JSON string literal (names are plain ASCII; escape what JSON needs anyway).
void put_str(std::string& s, const std::string& v) {
  s += '"';
  for (char c : v) {
    if (c == '"' || c == '\\') {
      s += '\\';
      s += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char b[8];
      std::snprintf(b, sizeof b, "\\u%04x", c);
      s += b;
    } else {
      s += c;
    }
  }
  s += '"';
}

// Fritsch-Carlson PCHIP slopes for values y[0..n) at unit spacing (the frames).
void pchip_slopes(const std::vector<double>& y, std::vector<double>& m) {
  const std::size_t n = y.size();
  m.assign(n, 0.0);
  if (n < 2) return;
  if (n == 2) {
    m[0] = m[1] = y[1] - y[0];
    return;
  }
  auto sign = [](double v) { return (v > 0) - (v < 0); };
  for (std::size_t i = 1; i + 1 < n; ++i) {
    const double d0 = y[i] - y[i - 1], d1 = y[i + 1] - y[i];
    // Harmonic mean of the secants where they agree in sign, else a flat tangent (an extremum).
    m[i] = d0 * d1 > 0 ? 2 / (1 / d0 + 1 / d1) : 0.0;
  }
  // Ends: the three-point formula, kept shape-preserving.
  auto end = [&](double d0, double d1) {
    double s = (3 * d0 - d1) / 2;
    if (sign(s) != sign(d0))
      s = 0;
    else if (sign(d0) != sign(d1) && std::abs(s) > 3 * std::abs(d0))
      s = 3 * d0;
    return s;
  };
  m[0] = end(y[1] - y[0], y[2] - y[1]);
  m[n - 1] = end(y[n - 1] - y[n - 2], y[n - 2] - y[n - 3]);
}

double hermite(const std::vector<double>& y, const std::vector<double>& m, double s) {
  const std::size_t n = y.size();
  if (n == 1) return y[0];
  std::size_t i = static_cast<std::size_t>(std::floor(s));
  if (i > n - 2) i = n - 2;
  const double t = s - static_cast<double>(i), t2 = t * t, t3 = t2 * t;
  return (2 * t3 - 3 * t2 + 1) * y[i] + (t3 - 2 * t2 + t) * m[i] + (-2 * t3 + 3 * t2) * y[i + 1] +
         (t3 - t2) * m[i + 1];
}

double linear_at(const std::vector<double>& y, double s) {
  const std::size_t n = y.size();
  if (n == 1) return y[0];
  std::size_t i = static_cast<std::size_t>(std::floor(s));
  if (i > n - 2) i = n - 2;
  const double f = s - static_cast<double>(i);
  return y[i] + f * (y[i + 1] - y[i]);
}

// Controller joint i as a function of the controlled vector: value = scale * q[dof] + shift.
struct CtrlMap {
  int dof = -1;
  double scale = 0, shift = 0;
  int master = -1;  // controller index of the joint it mimics (identity map only), or -1
};

std::vector<std::string> controller_names(const mapper::RobotModel& model) {
  const auto& m = model.map();
  return m.controller_joints.empty() ? m.joints : m.controller_joints;
}

std::vector<CtrlMap> controller_maps(const mapper::RobotModel& model) {
  const std::vector<std::string> names = controller_names(model);
  std::vector<CtrlMap> out(names.size());
  for (std::size_t i = 0; i < names.size(); ++i) {
    const int ji = model.find_joint(names[i]);
    if (ji < 0) continue;
    const mapper::Joint& j = model.joints()[static_cast<std::size_t>(ji)];
    out[i].dof = j.value_dof;
    out[i].scale = j.scale;
    out[i].shift = j.shift;
  }
  // A mimic with the identity map (RHipYawPitch) gets the float of its master's column, so the two
  // are equal bit for bit.
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (out[i].dof < 0 || out[i].scale != 1 || out[i].shift != 0) continue;
    const std::string& own = model.map().joints[static_cast<std::size_t>(out[i].dof)];
    if (names[i] == own) continue;
    for (std::size_t k = 0; k < names.size(); ++k)
      if (names[k] == own) out[i].master = static_cast<int>(k);
  }
  return out;
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// Rows of `width` values in one buffer (a clip's resampled frames and its blends: a few thousand
// rows, which as separate vectors cost an allocation each).
struct RowBuffer {
  explicit RowBuffer(std::size_t w) : width(w) {}
  std::size_t width;
  std::vector<double> v;
  std::size_t size() const { return v.size() / width; }
  bool empty() const { return v.empty(); }
  double* operator[](std::size_t k) { return v.data() + k * width; }
  const double* operator[](std::size_t k) const { return v.data() + k * width; }
  double* add() {
    v.resize(v.size() + width);
    return v.data() + v.size() - width;
  }
  void push_back(const double* r) { std::copy(r, r + width, add()); }  // r not in this buffer
  void append(const RowBuffer& o) { v.insert(v.end(), o.v.begin(), o.v.end()); }
};

}  // namespace

// --- options
// ------------------------------------------------------------------------------------------

bool ExportOptions::IsValid(std::string* why) const {
  auto no = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (!(rate_ms > 0) || !std::isfinite(rate_ms) || rate_ms > 1000)
    return no("the control cycle must be in (0, 1000] ms, got " + num_str(rate_ms));
  if (!(input_fps > 0) || !std::isfinite(input_fps) || input_fps > 10000)
    return no("the input rate must be in (0, 10000] fps, got " + num_str(input_fps));
  if (!(blend_in_s >= 0) || !std::isfinite(blend_in_s) || blend_in_s > 3600)
    return no("the blend-in must be in [0, 3600] s, got " + num_str(blend_in_s));
  if (!(blend_out_s >= 0) || !std::isfinite(blend_out_s) || blend_out_s > 3600)
    return no("the blend-out must be in [0, 3600] s, got " + num_str(blend_out_s));
  if (!(velocity_scale > 0) || velocity_scale > 1)
    return no("the velocity scale must be in (0, 1], got " + num_str(velocity_scale));
  if (seed_upsample < 1 || seed_upsample > 1000)
    return no("the seed's upsampling factor must be in [1, 1000], got " +
              std::to_string(seed_upsample));
  return true;
}

ExportInterp parse_export_interp(const std::string& name) {
  if (name == "pchip") return ExportInterp::kPchip;
  if (name == "linear") return ExportInterp::kLinear;
  if (name == "seed") return ExportInterp::kSeed;
  throw Error("unknown interpolation '" + name + "' (pchip, linear, seed)");
}

const char* export_interp_name(ExportInterp interp) {
  switch (interp) {
    case ExportInterp::kPchip: return "pchip";
    case ExportInterp::kLinear: return "linear";
    case ExportInterp::kSeed: return "seed";
  }
  return "?";
}

SpeedLimits parse_speed_limits(const std::string& name) {
  if (name == "strictest") return SpeedLimits::kStrictest;
  if (name == "urdf") return SpeedLimits::kUrdf;
  if (name == "actuator") return SpeedLimits::kActuator;
  throw Error("unknown speed limits '" + name + "' (strictest, urdf, actuator)");
}

const char* speed_limits_name(SpeedLimits limits) {
  switch (limits) {
    case SpeedLimits::kStrictest: return "strictest";
    case SpeedLimits::kUrdf: return "urdf";
    case SpeedLimits::kActuator: return "actuator";
  }
  return "?";
}

double nao_actuator_speed(const std::string& j) {
  auto ends = [&](const char* s) {
    const std::size_t n = std::char_traits<char>::length(s);
    return j.size() >= n && j.compare(j.size() - n, n, s) == 0;
  };
  // nao.md, "Actuators": head and arms 7.0; leg pitch 6.4; leg roll 4.0; HipYawPitch 4.0 rad/s.
  if (j == "HeadYaw" || j == "HeadPitch") return 7.0;
  if (j.size() > 1 && (j[0] == 'L' || j[0] == 'R')) {
    if (ends("ShoulderPitch") || ends("ShoulderRoll") || ends("ElbowYaw") || ends("ElbowRoll") ||
        ends("WristYaw"))
      return 7.0;
    if (ends("HipYawPitch")) return 4.0;
    if (ends("HipPitch") || ends("KneePitch") || ends("AnklePitch")) return 6.4;
    if (ends("HipRoll") || ends("AnkleRoll")) return 4.0;
  }
  return 0;
}

double ControllerClip::time(std::size_t k) const {
  return static_cast<double>(k) * rate_ms / 1000.0;
}

// --- the exporter
// -------------------------------------------------------------------------------------

ClipExporter::ClipExporter(const mapper::RobotModel& model, const ExportOptions& opt)
    : model_(model), opt_(opt) {
  std::string why;
  if (!opt_.IsValid(&why)) throw Error(why);
  dof_ = model.dof();
  nc_ = model.controller_size();
  const double dt = opt_.rate_ms / 1000.0;
  const std::vector<std::string> names = controller_names(model);
  auto chosen = [&](double urdf, const std::string& name) {
    const double act = nao_actuator_speed(name);
    double v = urdf;
    if (opt_.speed_limits == SpeedLimits::kActuator && act > 0) v = act;
    if (opt_.speed_limits == SpeedLimits::kStrictest && act > 0) v = urdf > 0 ? std::min(urdf, act) : act;
    return v * opt_.velocity_scale;
  };
  // Per controller joint.
  c_lo_.resize(nc_), c_hi_.resize(nc_), c_vel_.resize(nc_), c_default_.resize(nc_);
  for (std::size_t i = 0; i < nc_; ++i) {
    std::tie(c_lo_[i], c_hi_[i]) = model.controller_limits(i);
    c_vel_[i] = chosen(model.controller_velocity(i), names[i]);
  }
  default_dof_.resize(dof_);
  for (std::size_t d = 0; d < dof_; ++d)
    default_dof_[d] = model.default_pose()[static_cast<Eigen::Index>(d)];
  model.to_controller(default_dof_.data(), c_default_.data());
  // Per controlled joint: its own limits and speed, narrowed by every controller joint that
  // follows it (RHipYawPitch), so that the mimic respects its own limits too.
  lo_.resize(dof_), hi_.resize(dof_), step_.resize(dof_);
  std::vector<double> vel(dof_);
  for (std::size_t d = 0; d < dof_; ++d) {
    const Eigen::Index k = static_cast<Eigen::Index>(d);
    lo_[d] = model.lower()[k];
    hi_[d] = model.upper()[k];
    const double v = chosen(model.velocity_limits()[k], model.map().joints[d]);
    vel[d] = v > 0 ? v : kInf;
  }
  const std::vector<CtrlMap> maps = controller_maps(model);
  for (std::size_t i = 0; i < nc_; ++i) {
    const CtrlMap& c = maps[i];
    if (c.dof < 0 || c.scale == 0) continue;
    const std::size_t d = static_cast<std::size_t>(c.dof);
    double a = (c_lo_[i] - c.shift) / c.scale, b = (c_hi_[i] - c.shift) / c.scale;
    if (a > b) std::swap(a, b);
    lo_[d] = std::max(lo_[d], a);
    hi_[d] = std::min(hi_[d], b);
    if (c_vel_[i] > 0) vel[d] = std::min(vel[d], c_vel_[i] / std::abs(c.scale));
  }
  for (std::size_t d = 0; d < dof_; ++d) {
    const std::string& n = model.map().joints[d];
    if (!(lo_[d] <= hi_[d]))
      throw Error(model.source(), "joint " + n + " has no admissible range (its limits and those " +
                                      "of the joints that mimic it do not overlap)");
    if (default_dof_[d] < lo_[d] || default_dof_[d] > hi_[d])
      throw Error(model.source(), "the default pose puts " + n + " at " + num_str(default_dof_[d]) +
                                      " rad, outside its limits [" + num_str(lo_[d]) + ", " +
                                      num_str(hi_[d]) + "]: clips could not start there");
    const double s = vel[d] * dt;
    step_[d] = !std::isfinite(s) ? kInf : (s > 2 * kStepMargin ? s - kStepMargin : s / 2);
  }
  for (std::size_t i = 0; i < nc_; ++i)
    if (maps[i].dof < 0 && (c_default_[i] < c_lo_[i] || c_default_[i] > c_hi_[i]))
      throw Error(model.source(), "the controller default of " + names[i] + " (" +
                                      num_str(c_default_[i]) + ") is outside its limits");
}

ControllerClip ClipExporter::make_from_controller(const double* q26, std::size_t T) const {
  const std::vector<std::string> names = controller_names(model_);
  std::vector<std::size_t> col(dof_);
  for (std::size_t d = 0; d < dof_; ++d) {
    const auto it = std::find(names.begin(), names.end(), model_.map().joints[d]);
    if (it == names.end())
      throw Error("the controller's joints lack " + model_.map().joints[d] +
                  ": give the (T, " + std::to_string(dof_) + ") controlled joints instead");
    col[d] = static_cast<std::size_t>(it - names.begin());
  }
  std::vector<double> q(T * dof_);
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t d = 0; d < dof_; ++d) q[t * dof_ + d] = q26[t * nc_ + col[d]];
  ControllerClip clip = make(q.data(), T);
  // What the controller-order input says about the columns that are not taken.
  const std::vector<CtrlMap> maps = controller_maps(model_);
  for (std::size_t i = 0; i < nc_; ++i) {
    if (maps[i].dof >= 0 && col[static_cast<std::size_t>(maps[i].dof)] == i) continue;
    double worst = 0;
    for (std::size_t t = 0; t < T; ++t) {
      const double v = q26[t * nc_ + i];
      const double want = maps[i].dof >= 0
                              ? maps[i].scale * q[t * dof_ + static_cast<std::size_t>(maps[i].dof)] +
                                    maps[i].shift
                              : c_default_[i];
      if (std::isfinite(v)) worst = std::max(worst, std::abs(v - want));
    }
    if (worst > 1e-6)
      clip.warnings.push_back(
          names[i] + (maps[i].dof >= 0 ? " differs from the joint it mimics by up to "
                                       : " is not at its controller default, by up to ") +
          fmt("%.4g", worst) + " rad in the input; the clip " +
          (maps[i].dof >= 0 ? "follows the master joint" : "holds it at the default"));
  }
  return clip;
}

ControllerClip ClipExporter::make(const double* q_in, std::size_t T) const {
  if (T == 0) throw Error("empty clip (0 frames)");
  const std::vector<std::string>& jn = model_.map().joints;
  const double dt = opt_.rate_ms / 1000.0;
  ControllerClip clip;
  clip.names = controller_names(model_);
  clip.rate_ms = opt_.rate_ms;
  clip.dt = dt;
  clip.input_frames = T;
  clip.lower = c_lo_, clip.upper = c_hi_, clip.velocity = c_vel_;

  // 1. The frames, checked and clamped to the limits, one series per joint.
  std::vector<std::vector<double>> y(dof_, std::vector<double>(T));
  std::size_t first_t = 0, first_d = 0;
  double first_v = 0;
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t d = 0; d < dof_; ++d) {
      const double v = q_in[t * dof_ + d];
      if (!std::isfinite(v))
        throw Error(std::string(std::isnan(v) ? "contains NaN" : "contains infinity") +
                    " (first at frame " + std::to_string(t) + ", joint " + jn[d] + ")");
      const double c = std::clamp(v, lo_[d], hi_[d]);
      if (c != v && clip.clamped++ == 0) first_t = t, first_d = d, first_v = v;
      y[d][t] = c;
    }
  if (clip.clamped > 0)
    clip.warnings.push_back(
        std::to_string(clip.clamped) + " of " + std::to_string(T * dof_) +
        " input angles outside the joint limits were clamped (first at frame " +
        std::to_string(first_t) + ": " + jn[first_d] + " " + fmt("%.4f", first_v) + " rad, limits [" +
        fmt("%.4f", lo_[first_d]) + ", " + fmt("%.4f", hi_[first_d]) + "])");

  // 2. Resampled to the control cycle: R[k][d].
  RowBuffer R(dof_);
  const bool seed = opt_.interp == ExportInterp::kSeed;
  if (seed) {
    // The seed's 8x linear upsampling onto linspace(0, T-1, K T), sampled at floor(r dt fps K)
    // while r dt < T / fps (integer-exact index arithmetic where rate and rate are whole).
    const std::size_t K = static_cast<std::size_t>(opt_.seed_upsample), M = K * T;
    const double step = M > 1 ? static_cast<double>(T - 1) / static_cast<double>(M - 1) : 0.0;
    for (std::size_t r = 0;; ++r) {
      const double rf = static_cast<double>(r);
      if (!(rf * opt_.rate_ms * opt_.input_fps < 1000.0 * static_cast<double>(T) - 1e-9)) break;
      std::size_t m = static_cast<std::size_t>(
          std::floor(rf * opt_.rate_ms * opt_.input_fps * static_cast<double>(K) / 1000.0 + 1e-9));
      if (m > M - 1) m = M - 1;
      const double s = m == M - 1 ? static_cast<double>(T - 1) : static_cast<double>(m) * step;
      double* row = R.add();
      for (std::size_t d = 0; d < dof_; ++d) row[d] = linear_at(y[d], s);
    }
  } else {
    // Rows at k dt until the last frame is reached (the last row holds it: at most one cycle).
    const double span = static_cast<double>(T - 1) * 1000.0 / (opt_.input_fps * opt_.rate_ms);
    const std::size_t n = static_cast<std::size_t>(std::ceil(span - 1e-9)) + 1;
    std::vector<std::vector<double>> slopes(dof_);
    if (opt_.interp == ExportInterp::kPchip)
      for (std::size_t d = 0; d < dof_; ++d) pchip_slopes(y[d], slopes[d]);
    R.v.assign(n * dof_, 0.0);
    for (std::size_t k = 0; k < n; ++k) {
      const double s = std::min(static_cast<double>(k) * opt_.rate_ms * opt_.input_fps / 1000.0,
                                static_cast<double>(T - 1));
      for (std::size_t d = 0; d < dof_; ++d) {
        const double v = opt_.interp == ExportInterp::kPchip ? hermite(y[d], slopes[d], s)
                                                             : linear_at(y[d], s);
        R[k][d] = std::clamp(v, lo_[d], hi_[d]);  // PCHIP stays between the frames; rounding aside
      }
    }
  }
  clip.clip_rows = R.size();

  // 3. Speed limits: a forward pass (no step above the limit going forwards), then a backward pass
  // (which alone guarantees |R[k+1] - R[k]| <= step for every k, as each R[k] is placed relative
  // to the final R[k+1]). The timing is kept; only values that move too fast change.
  {
    const RowBuffer before = R;
    double worst = 0;
    std::size_t worst_k = 0, worst_d = 0;
    for (std::size_t k = 1; k < R.size(); ++k)
      for (std::size_t d = 0; d < dof_; ++d) {
        const double ratio = std::abs(R[k][d] - R[k - 1][d]) / (step_[d] + kStepMargin);
        if (ratio > worst) worst = ratio, worst_k = k, worst_d = d;
      }
    // Row by row, all joints at once: each joint's chain of clamps is the same as joint by joint
    // (the same operations in the same order), but the joints' independent chains run side by side.
    const double* c = step_.data();
    for (std::size_t k = 1; k < R.size(); ++k) {
      double* r = R[k];
      const double* p = R[k - 1];
      for (std::size_t d = 0; d < dof_; ++d) r[d] = std::clamp(r[d], p[d] - c[d], p[d] + c[d]);
    }
    for (std::size_t k = R.size() - 1; k-- > 0;) {
      double* r = R[k];
      const double* n = R[k + 1];
      for (std::size_t d = 0; d < dof_; ++d) r[d] = std::clamp(r[d], n[d] - c[d], n[d] + c[d]);
    }
    for (std::size_t k = 0; k < R.size(); ++k)
      for (std::size_t d = 0; d < dof_; ++d)
        if (R[k][d] != before[k][d]) ++clip.speed_limited;
    if (clip.speed_limited > 0)
      clip.warnings.push_back(std::to_string(clip.speed_limited) +
                              " resampled values were slowed to the speed limits (worst: " +
                              jn[worst_d] + " at row " + std::to_string(worst_k) + " of the clip, " +
                              fmt("%.3g", worst) + " x its limit)");
  }

  // 4. Blends from and to the default pose, long enough for the speed limits.
  const std::vector<double>& D = default_dof_;
  const double* first = R[0];
  const double* last = R[R.size() - 1];
  // Intervals a blend from a to b needs: the largest |b - a| * peak / step over the joints.
  auto needed = [&](const double* a, const double* b, double peak) {
    std::size_t n = 0;
    bool moves = false;
    for (std::size_t d = 0; d < dof_; ++d) {
      const double delta = std::abs(b[d] - a[d]);
      if (delta == 0) continue;
      moves = true;
      if (std::isfinite(step_[d]))
        n = std::max(n, static_cast<std::size_t>(std::ceil(delta * peak / step_[d] * (1 + 1e-12))));
    }
    return moves ? std::max<std::size_t>(n, 1) : 0;
  };
  RowBuffer rows(dof_);
  const std::size_t ask_in = static_cast<std::size_t>(std::llround(opt_.blend_in_s / dt));
  const std::size_t ask_out = static_cast<std::size_t>(std::llround(opt_.blend_out_s / dt));
  std::size_t n_out = 0;
  if (seed) {
    // The seed's linear blend: n rows from the default pose to frame 0, both ends included.
    const std::size_t need = needed(D.data(), first, 1.0);
    std::size_t n = ask_in;
    if (need > 0 && (n < 2 || n - 1 < need)) n = need + 1;
    clip.blend_in_extended = n > ask_in;
    for (std::size_t i = 0; i < n; ++i) {
      if (i == 0) {
        rows.push_back(D.data());
        continue;
      }
      if (i == n - 1) {
        rows.push_back(first);
        continue;
      }
      const double f = static_cast<double>(i) / static_cast<double>(n - 1);
      double* r = rows.add();
      for (std::size_t d = 0; d < dof_; ++d) r[d] = D[d] + f * (first[d] - D[d]);
    }
    clip.blend_in_rows = rows.size();
    clip.blend_in_s = n > 1 ? static_cast<double>(n - 1) * dt : 0.0;
    rows.append(R);
    n_out = std::max(ask_out, needed(last, D.data(), 1.0));
    clip.blend_out_extended = n_out > ask_out;
    for (std::size_t i = 1; i <= n_out; ++i) {
      if (i == n_out) {
        rows.push_back(D.data());
        break;
      }
      const double f = static_cast<double>(i) / static_cast<double>(n_out);
      double* r = rows.add();
      for (std::size_t d = 0; d < dof_; ++d) r[d] = last[d] + f * (D[d] - last[d]);
    }
  } else {
    // Minimum-jerk blends (zero speed and acceleration at both ends), n intervals each.
    const std::size_t n_in = std::max(ask_in, needed(D.data(), first, kMinJerkPeak));
    clip.blend_in_extended = n_in > ask_in;
    for (std::size_t i = 0; i < n_in; ++i) {
      if (i == 0) {
        rows.push_back(D.data());
        continue;
      }
      const double s = min_jerk(static_cast<double>(i) / static_cast<double>(n_in));
      double* r = rows.add();
      for (std::size_t d = 0; d < dof_; ++d) r[d] = D[d] + s * (first[d] - D[d]);
    }
    clip.blend_in_rows = rows.size();
    clip.blend_in_s = static_cast<double>(n_in) * dt;
    rows.append(R);
    n_out = std::max(ask_out, needed(last, D.data(), kMinJerkPeak));
    clip.blend_out_extended = n_out > ask_out;
    for (std::size_t i = 1; i <= n_out; ++i) {
      if (i == n_out) {
        rows.push_back(D.data());
        break;
      }
      const double s = min_jerk(static_cast<double>(i) / static_cast<double>(n_out));
      double* r = rows.add();
      for (std::size_t d = 0; d < dof_; ++d) r[d] = last[d] + s * (D[d] - last[d]);
    }
  }
  clip.blend_out_rows = n_out;
  clip.blend_out_s = static_cast<double>(n_out) * dt;
  if (opt_.blend_in_s > 0 && clip.blend_in_extended)
    clip.warnings.push_back("blend-in extended from " + fmt("%.3g", opt_.blend_in_s) + " s to " +
                            fmt("%.3g", clip.blend_in_s) + " s to respect the speed limits");
  if (opt_.blend_out_s > 0 && clip.blend_out_extended)
    clip.warnings.push_back("blend-out extended from " + fmt("%.3g", opt_.blend_out_s) + " s to " +
                            fmt("%.3g", clip.blend_out_s) + " s to respect the speed limits");
  // A clip that is the default pose throughout and asks for no blends still has its one row.
  if (rows.empty()) rows.push_back(D.data());

  // 5. The controller's joints (mimics through to_controller), rounded to float32 within the
  // limits; identity mimics take their master's float.
  const std::vector<CtrlMap> maps = controller_maps(model_);
  clip.rows = rows.size();
  clip.angles.resize(clip.rows * nc_);
  std::vector<double> c(nc_);
  for (std::size_t k = 0; k < clip.rows; ++k) {
    model_.to_controller(rows[k], c.data());
    float* out = clip.angles.data() + k * nc_;
    for (std::size_t i = 0; i < nc_; ++i) out[i] = within(c[i], c_lo_[i], c_hi_[i]);
    for (std::size_t i = 0; i < nc_; ++i)
      if (maps[i].master >= 0) out[i] = out[maps[i].master];
  }
  // The default pose as written (float32, within the limits), computed apart from the rows.
  std::vector<float> def(nc_);
  for (std::size_t i = 0; i < nc_; ++i) def[i] = within(c_default_[i], c_lo_[i], c_hi_[i]);
  for (std::size_t i = 0; i < nc_; ++i)
    if (maps[i].master >= 0) def[i] = def[maps[i].master];
  clip.default_pose.assign(def.begin(), def.end());

  // 6. Self-check: a clip that breaks a guarantee is never written.
  const ClipCheck chk = check_clip(clip, model_);
  if (!chk.ok())
    throw Error("internal error: the exported clip breaks its guarantees (limits " +
                fmt("%.3g", chk.limit_excess) + ", speed ratio " + fmt("%.6g", chk.speed_ratio) +
                ", mimic " + fmt("%.3g", chk.mimic_error) + ", ends " +
                fmt("%.3g", std::max(chk.start_error, chk.end_error)) + ")");
  for (std::size_t i = 0; i < nc_; ++i) clip.default_pose[i] = tidy(def[i]);
  return clip;
}

ClipCheck check_clip(const ControllerClip& clip, const mapper::RobotModel& model) {
  ClipCheck r;
  const std::size_t n = clip.names.size();
  if (clip.rows == 0 || n == 0) return r;
  for (std::size_t k = 0; k < clip.rows; ++k)
    for (std::size_t j = 0; j < n; ++j) {
      const double v = clip.at(k, j);
      r.limit_excess = std::max({r.limit_excess, clip.lower[j] - v, v - clip.upper[j]});
      if (k > 0 && clip.velocity[j] > 0)
        r.speed_ratio = std::max(r.speed_ratio, std::abs(v - static_cast<double>(clip.at(k - 1, j))) /
                                                    (clip.velocity[j] * clip.dt));
    }
  for (std::size_t j = 0; j < n; ++j) {
    const int ji = model.find_joint(clip.names[j]);
    if (ji < 0) continue;
    const mapper::Joint& jt = model.joints()[static_cast<std::size_t>(ji)];
    if (jt.mimic < 0) continue;
    const mapper::Joint& master = model.joints()[static_cast<std::size_t>(jt.mimic)];
    const auto it = std::find(clip.names.begin(), clip.names.end(), master.name);
    if (it == clip.names.end()) continue;
    const std::size_t m = static_cast<std::size_t>(it - clip.names.begin());
    for (std::size_t k = 0; k < clip.rows; ++k) {
      const double want = jt.multiplier * static_cast<double>(clip.at(k, m)) + jt.offset;
      const double got = clip.at(k, j);
      const double e = jt.multiplier == 1 && jt.offset == 0 ? (got == want ? 0.0 : std::abs(got - want))
                                                            : std::max(0.0, std::abs(got - want) - 1e-6);
      r.mimic_error = std::max(r.mimic_error, e);
    }
  }
  for (std::size_t j = 0; j < n; ++j) {
    const float want = static_cast<float>(clip.default_pose[j]);
    r.start_error = std::max(r.start_error, std::abs(static_cast<double>(clip.at(0, j) - want)));
    r.end_error =
        std::max(r.end_error, std::abs(static_cast<double>(clip.at(clip.rows - 1, j) - want)));
  }
  return r;
}

// --- formats
// -------------------------------------------------------------------------------------------

ExportFormat parse_export_format(const std::string& name) {
  if (name == "npy") return ExportFormat::kNpy;
  if (name == "csv") return ExportFormat::kCsv;
  if (name == "json") return ExportFormat::kJson;
  if (name == "naoqi") return ExportFormat::kNaoqi;
  if (name == "ros2") return ExportFormat::kRos2;
  throw Error("unknown format '" + name + "' (npy, csv, json, naoqi, ros2)");
}

const char* export_extension(ExportFormat format) {
  switch (format) {
    case ExportFormat::kNpy: return ".npy";
    case ExportFormat::kCsv: return ".csv";
    case ExportFormat::kJson: return ".json";
    case ExportFormat::kNaoqi: return ".naoqi.json";
    case ExportFormat::kRos2: return ".yaml";
  }
  return "";
}

std::string clip_npy(const ControllerClip& clip) {
  std::string out;
  npy::encode<float>({clip.rows, clip.names.size()}, clip.angles.data(), out);
  return out;
}

std::string clip_sidecar_json(const ControllerClip& clip, const ExportOptions& opt,
                              const std::string& source) {
  nlohmann::ordered_json j;
  j["format"] = "h3d controller clip";
  j["names"] = clip.names;
  j["shape"] = {clip.rows, clip.names.size()};
  j["dtype"] = "float32";
  j["rate_ms"] = clip.rate_ms;
  j["dt"] = clip.dt;
  j["frames"] = clip.rows;
  j["duration_s"] = clip.rows > 0 ? clip.time(clip.rows - 1) : 0.0;
  j["source"] = source;
  j["input_frames"] = clip.input_frames;
  j["input_fps"] = opt.input_fps;
  j["rows"] = {{"blend_in", clip.blend_in_rows},
               {"clip", clip.clip_rows},
               {"blend_out", clip.blend_out_rows}};
  j["blend"] = {{"profile", opt.interp == ExportInterp::kSeed ? "linear" : "minimum-jerk"},
                {"in_s_requested", opt.blend_in_s},
                {"in_s", clip.blend_in_s},
                {"in_extended", clip.blend_in_extended},
                {"out_s_requested", opt.blend_out_s},
                {"out_s", clip.blend_out_s},
                {"out_extended", clip.blend_out_extended}};
  nlohmann::ordered_json o;
  o["interp"] = export_interp_name(opt.interp);
  o["speed_limits"] = speed_limits_name(opt.speed_limits);
  o["velocity_scale"] = opt.velocity_scale;
  if (opt.interp == ExportInterp::kSeed) o["seed_upsample"] = opt.seed_upsample;
  j["options"] = o;
  j["lower"] = clip.lower;
  j["upper"] = clip.upper;
  j["velocity_limits"] = clip.velocity;
  j["default_pose"] = clip.default_pose;
  j["clamped"] = clip.clamped;
  j["speed_limited"] = clip.speed_limited;
  j["warnings"] = clip.warnings;
  return j.dump(1) + "\n";
}

std::string clip_csv(const ControllerClip& clip) {
  const std::size_t n = clip.names.size();
  std::string s = "time_s";
  for (const auto& name : clip.names) s += "," + name;
  s += '\n';
  s.reserve(s.size() + clip.rows * (n + 1) * 12);
  for (std::size_t k = 0; k < clip.rows; ++k) {
    put_num(s, clip.time(k));
    for (std::size_t j = 0; j < n; ++j) {
      s += ',';
      put_num(s, clip.at(k, j));
    }
    s += '\n';
  }
  return s;
}

std::string clip_json(const ControllerClip& clip) {
  const std::size_t n = clip.names.size();
  std::string s = "{\n \"names\": [";
  for (std::size_t j = 0; j < n; ++j) {
    if (j) s += ", ";
    put_str(s, clip.names[j]);
  }
  s += "],\n \"rate_ms\": ";
  put_num(s, clip.rate_ms);
  s += ",\n \"dt\": ";
  put_num(s, clip.dt);
  s += ",\n \"times\": [";
  for (std::size_t k = 0; k < clip.rows; ++k) {
    if (k) s += ", ";
    put_num(s, clip.time(k));
  }
  s += "],\n \"angles\": [\n";
  for (std::size_t k = 0; k < clip.rows; ++k) {
    s += "  [";
    for (std::size_t j = 0; j < n; ++j) {
      if (j) s += ", ";
      put_num(s, clip.at(k, j));
    }
    s += k + 1 < clip.rows ? "],\n" : "]\n";
  }
  s += " ]\n}\n";
  return s;
}

std::string clip_naoqi_json(const ControllerClip& clip) {
  const std::size_t n = clip.names.size();
  std::string times = "[";
  for (std::size_t k = 0; k < clip.rows; ++k) {
    if (k) times += ", ";
    put_num(times, clip.time(k + 1));
  }
  times += "]";
  std::string s = "{\n \"names\": [";
  for (std::size_t j = 0; j < n; ++j) {
    if (j) s += ", ";
    put_str(s, clip.names[j]);
  }
  s += "],\n \"angleLists\": [\n";
  for (std::size_t j = 0; j < n; ++j) {
    s += "  [";
    for (std::size_t k = 0; k < clip.rows; ++k) {
      if (k) s += ", ";
      put_num(s, clip.at(k, j));
    }
    s += j + 1 < n ? "],\n" : "]\n";
  }
  s += " ],\n \"timeLists\": [\n";
  for (std::size_t j = 0; j < n; ++j) s += "  " + times + (j + 1 < n ? ",\n" : "\n");
  s += " ],\n \"isAbsolute\": true\n}\n";
  return s;
}

std::string clip_ros2_yaml(const ControllerClip& clip) {
  const std::size_t n = clip.names.size();
  std::string s =
      "# trajectory_msgs/msg/JointTrajectory (h3d export): positions in rad, velocities in rad/s\n"
      "header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: ''\njoint_names: [";
  for (std::size_t j = 0; j < n; ++j) {
    if (j) s += ", ";
    s += clip.names[j];
  }
  s += "]\npoints:\n";
  for (std::size_t k = 0; k < clip.rows; ++k) {
    s += "  - positions: [";
    for (std::size_t j = 0; j < n; ++j) {
      if (j) s += ", ";
      put_num(s, clip.at(k, j));
    }
    s += "]\n    velocities: [";
    for (std::size_t j = 0; j < n; ++j) {
      if (j) s += ", ";
      float v = 0;
      if (k > 0 && k + 1 < clip.rows)
        v = static_cast<float>(
            (static_cast<double>(clip.at(k + 1, j)) - static_cast<double>(clip.at(k - 1, j))) /
            (2 * clip.dt));
      put_num(s, v);
    }
    const long long ns = std::llround(static_cast<double>(k) * clip.rate_ms * 1e6);
    s += "]\n    accelerations: []\n    effort: []\n    time_from_start:\n      sec: " +
         std::to_string(ns / 1000000000LL) + "\n      nanosec: " +
         std::to_string(ns % 1000000000LL) + "\n";
  }
  return s;
}

std::string clip_bytes(const ControllerClip& clip, ExportFormat format) {
  switch (format) {
    case ExportFormat::kNpy: return clip_npy(clip);
    case ExportFormat::kCsv: return clip_csv(clip);
    case ExportFormat::kJson: return clip_json(clip);
    case ExportFormat::kNaoqi: return clip_naoqi_json(clip);
    case ExportFormat::kRos2: return clip_ros2_yaml(clip);
  }
  return {};
}

ControllerClip ClipExporter::make_from_array(const std::vector<std::size_t>& shape_in,
                                             const double* q) const {
  const std::size_t dof = dof_, nc = nc_;
  std::vector<std::size_t> s = shape_in;
  while (s.size() > 2 && s.front() == 1) s.erase(s.begin());
  if (s.size() == 1 && s[0] == dof) return make(q, 1);
  if (s.size() == 2 && s[1] == dof) return make(q, s[0]);
  if (nc != dof && s.size() == 2 && s[1] == nc) return make_from_controller(q, s[0]);
  throw Error("expected (T, " + std::to_string(dof) +
              ") joint angles in radians (h3d map's output, the order of docs/nao.md's table) or "
              "(T, " +
              std::to_string(nc) + ") in the controller's order, got shape " +
              npy::shape_str(shape_in));
}

}  // namespace h3d::validate
