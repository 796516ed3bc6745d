#include "mapper/limb_spec.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#include "formats/error.hpp"
#include "mapper/kinematics.hpp"

namespace h3d::mapper {

namespace {

using Vec = Eigen::Vector3d;
using Mat = Eigen::Matrix3d;

// Below this (m, or m^2 for the forward cross product) the seed's normalisations divide by zero.
constexpr double kPaperDegenerate = 1e-12;

const Vec kX{1, 0, 0}, kZ{0, 0, 1};

struct LimbJoints {
  const char* name;
  int base, middle, end;  // shoulder/hip, elbow/knee, wrist/ankle
  int foot;               // -1 for arms
};
constexpr std::array<LimbJoints, 4> kLimbs{{
    {"left arm", hml::kLShoulder, hml::kLElbow, hml::kLWrist, -1},
    {"right arm", hml::kRShoulder, hml::kRElbow, hml::kRWrist, -1},
    {"left leg", hml::kLHip, hml::kLKnee, hml::kLAnkle, hml::kLFoot},
    {"right leg", hml::kRHip, hml::kRKnee, hml::kRAnkle, hml::kRFoot},
}};

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

// Joint j of frame t, robot axes.
struct Clip {
  const double* p;
  Vec operator()(std::size_t t, int j) const {
    return to_robot_axes(p + (t * hml::kJoints + static_cast<std::size_t>(j)) * 3);
  }
};

void put(double* o, const Vec& p, const double* wxyz) {
  o[0] = p.x(), o[1] = p.y(), o[2] = p.z();
  for (int i = 0; i < 4; ++i) o[3 + i] = wxyz[i];
}

void put(double* o, const Vec& p, const Eigen::Quaterniond& q) {
  const double wxyz[4] = {q.w(), q.x(), q.y(), q.z()};
  put(o, p, wxyz);
}

std::string frame_str(std::size_t t) {
  return "frame " + std::to_string(t);
}

// --- paper mode: pipeline.md section 2 exactly -------------------------------------------------

void paper_spec(const Clip& J, std::size_t T, double* spec, SpecReport& rep) {
  std::vector<Mat> R(T);
  Vec f0 = Vec::Zero();
  for (std::size_t t = 0; t < T; ++t) {
    const Vec root = J(t, hml::kRoot);
    Vec f = (J(t, hml::kRHip) - root).cross(J(t, hml::kLHip) - root);
    const double n = f.norm();
    if (!(n >= kPaperDegenerate))
      throw Error(frame_str(t) +
                  ": the root forward vector (J_rhip - J_root) x (J_lhip - J_root) is zero (hips "
                  "level with the root); paper mode cannot handle it, use --mode heading (the "
                  "default) or robust");
    f /= n;
    if (t == 0) {
      f0 = f;
      // Robot axes: x forward (HumanML3D +Z), y left, z up.
      rep.frame0_heading_deg = std::abs(std::atan2(f.y(), f.x())) * 180 / M_PI;
    }
    R[t] = procedure1(f, f0);
  }
  // Per-clip limb lengths: max over frames of upper + lower, floored.
  std::array<double, 4> len{};
  for (std::size_t k = 0; k < 4; ++k) {
    double m = 0;
    for (std::size_t t = 0; t < T; ++t) {
      const LimbJoints& L = kLimbs[k];
      m = std::max(m,
                   (J(t, L.middle) - J(t, L.base)).norm() + (J(t, L.end) - J(t, L.middle)).norm());
    }
    len[k] = std::max(kPaperMinLimbLength, m);
  }
  for (std::size_t t = 0; t < T; ++t) {
    for (std::size_t k = 0; k < 4; ++k) {
      const LimbJoints& L = kLimbs[k];
      const Vec p = R[t] * (J(t, L.end) - J(t, L.base)) / len[k];
      Vec d;
      if (L.foot < 0) {
        d = R[t] * (J(t, L.end) - J(t, L.middle));
        if (!(d.norm() >= kPaperDegenerate))
          throw Error(frame_str(t) + ": the " + L.name +
                      "'s forearm (elbow -> wrist) has zero length; paper mode cannot handle it, "
                      "use --mode heading (the default) or robust");
      } else {
        d = R[t] * (J(t, L.foot) - J(t, L.end));
        d.z() = 0;  // the seed keeps the foot's heading only
        const double n = d.norm();
        if (!(n >= kPaperDegenerate))
          throw Error(
              frame_str(t) + ": the " + L.name +
              "'s foot (ankle -> foot) points straight up or down, its heading is "
              "undefined; paper mode cannot handle it, use --mode heading (the default) or robust");
        d /= n;
      }
      double q[4];
      paper_matrix_to_quaternion(procedure1(kX, d), q);
      put(spec + (t * 4 + k) * 7, p, q);
    }
  }
}

// --- the heading (heading and robust modes) ---------------------------------------------------

// Horizontal forward evidence of frame t, |h| in [0, 1]: the across vector's horizontal part turned
// to forward, topped up by the horizontal part of the chest normal (across x spine) when the across
// vector is near vertical.
// Heading mode takes the across vector of the hips alone (the root's facing: the pelvis, which
// the robot's legs and torso follow; paper mode's root forward is its normal), and the hips alone
// while their horizontal part is strong (>= heading_hi), the chest normal filling in smoothly below;
// robust mode takes the hips + shoulders, topped up by the chest normal by 1 - strength.
Vec heading_evidence(const Clip& J, std::size_t t, const SpecOptions& opt, bool hips_only) {
  const double min_segment = opt.min_segment;
  Vec a = J(t, hml::kLHip) - J(t, hml::kRHip);
  if (!hips_only) a += J(t, hml::kLShoulder) - J(t, hml::kRShoulder);
  const double an = a.norm();
  if (!(an > min_segment)) return Vec::Zero();
  const Vec ah = a / an;
  const Vec g1(ah.y(), -ah.x(), 0);  // (ah_x, ah_y, 0) x z: left -> forward
  Vec g2 = Vec::Zero();
  const Vec s = J(t, hml::kNeck) - J(t, hml::kRoot);
  const double sn = s.norm();
  if (sn > min_segment) {
    const Vec n = ah.cross(s / sn);
    g2 = Vec(n.x(), n.y(), 0);
  }
  const double top_up =
      hips_only ? 1 - smoothstep((g1.norm() - opt.heading_lo) / (opt.heading_hi - opt.heading_lo))
                : 1 - g1.norm();
  return g1 + top_up * g2;
}

// Per frame, the rotation about z that takes the body's heading onto +x: the evidence per frame,
// its confidence, and a smooth hand-over to the previous frame's heading where it is weak.
std::vector<Mat> heading_rotations(const Clip& J, std::size_t T, const SpecOptions& opt,
                                   bool hips_only, SpecReport& rep) {
  std::vector<Vec> ev(T);
  std::vector<double> conf(T);
  std::size_t first_sure = T, strongest = T;
  double best = 0;
  for (std::size_t t = 0; t < T; ++t) {
    ev[t] = heading_evidence(J, t, opt, hips_only);
    const double s = ev[t].norm();
    conf[t] = smoothstep((s - opt.heading_lo) / (opt.heading_hi - opt.heading_lo));
    if (conf[t] >= 1 && first_sure == T) first_sure = t;
    if (s > best) best = s, strongest = t;
  }
  // Before frame 0 "the previous heading" is the first confident one (else the strongest).
  Vec h_prev = kX;
  if (first_sure < T) {
    h_prev = ev[first_sure].normalized();
  } else if (strongest < T && best > 1e-12) {
    h_prev = ev[strongest].normalized();
  } else {
    rep.heading_none = T;
  }
  std::vector<Mat> R(T);
  for (std::size_t t = 0; t < T; ++t) {
    Vec h = h_prev;
    if (conf[t] >= 1) {
      h = ev[t].normalized();
    } else if (conf[t] > 0) {
      const Vec m = conf[t] * ev[t].normalized() + (1 - conf[t]) * h_prev;
      if (m.norm() > 1e-9) h = m.normalized();
    }
    if (conf[t] < 1) ++rep.heading_held;
    h_prev = h;
    // psi = atan2(h_y, h_x); Rz(-psi) written with cos psi = h_x, sin psi = h_y (|h| = 1).
    R[t] << h.x(), h.y(), 0, -h.y(), h.x(), 0, 0, 0, 1;
  }
  return R;
}

// --- heading mode: paper mode in the frame's own heading, exact rotations ----------------------

void heading_spec(const Clip& J, std::size_t T, const SpecOptions& opt, double* spec,
                  SpecReport& rep) {
  const double eps = opt.min_segment;
  const std::vector<Mat> R = heading_rotations(J, T, opt, true, rep);
  std::array<double, 4> len{};  // paper mode's per-clip lengths
  for (std::size_t k = 0; k < 4; ++k) {
    double m = 0;
    for (std::size_t t = 0; t < T; ++t) {
      const LimbJoints& L = kLimbs[k];
      m = std::max(m,
                   (J(t, L.middle) - J(t, L.base)).norm() + (J(t, L.end) - J(t, L.middle)).norm());
    }
    len[k] = std::max(kPaperMinLimbLength, m);
  }
  std::array<Eigen::Quaterniond, 4> q_prev;
  q_prev.fill(Eigen::Quaterniond::Identity());
  for (std::size_t t = 0; t < T; ++t) {
    for (std::size_t k = 0; k < 4; ++k) {
      const LimbJoints& L = kLimbs[k];
      const Vec p = R[t] * (J(t, L.end) - J(t, L.base)) / len[k];
      Vec d = L.foot < 0 ? Vec(R[t] * (J(t, L.end) - J(t, L.middle)))
                         : Vec(R[t] * (J(t, L.foot) - J(t, L.end)));
      if (L.foot >= 0) d.z() = 0;  // the foot's heading only, as in paper mode
      Eigen::Quaterniond q = q_prev[k];
      if (d.norm() > eps) {
        q = rotation_between(kX, d, kZ);
      } else {
        ++rep.rotations_held;
      }
      q_prev[k] = q;
      put(spec + (t * 4 + k) * 7, p, q);
    }
  }
}

// --- robust mode ---------------------------------------------------------------------------------

void robust_spec(const Clip& J, std::size_t T, const SpecOptions& opt, double* spec,
                 SpecReport& rep) {
  const double eps = opt.min_segment;
  const std::vector<Mat> R_head = heading_rotations(J, T, opt, false, rep);
  // Ry(-rest pitch): the ankle->foot vector of a flat foot points down by the rest pitch.
  const Mat R_rest = Eigen::AngleAxisd(-opt.foot_rest_pitch, Vec::UnitY()).toRotationMatrix();
  std::array<Eigen::Quaterniond, 4> q_prev;
  q_prev.fill(Eigen::Quaterniond::Identity());
  for (std::size_t t = 0; t < T; ++t) {
    const Mat& R_t = R_head[t];  // about z, takes the heading onto +x

    for (std::size_t k = 0; k < 4; ++k) {
      const LimbJoints& L = kLimbs[k];
      const Vec upper = J(t, L.middle) - J(t, L.base), lower = J(t, L.end) - J(t, L.middle);
      const double len = upper.norm() + lower.norm();
      const Vec p = len > eps ? Vec(R_t * (J(t, L.end) - J(t, L.base)) / len) : Vec::Zero();
      Eigen::Quaterniond q = q_prev[k];
      bool held = true;
      if (L.foot < 0) {
        const Vec d = R_t * lower;
        if (d.norm() > eps) {
          q = rotation_between(kX, d.normalized(), kZ);
          held = false;
        }
      } else {
        const Vec d = R_t * (J(t, L.foot) - J(t, L.end));
        const Vec shin = R_t * lower;
        if (d.norm() > eps) {
          const Vec x = d.normalized();
          const Vec y1 = kZ.cross(x);  // horizontal left, |y1| = cos(pitch)
          Vec y2 = shin.norm() > eps ? Vec(x.cross(shin.normalized())) : Vec::Zero();
          Vec y;
          if (y2.norm() > 1e-9) {
            y2.normalize();
            const double y1n = y1.norm();
            // Horizontal y while the sole faces down (the shin-foot normal within 60 degrees of
            // the horizontal left); the shin-foot plane's normal otherwise (pointing, kneeling).
            const double w = y1n > 1e-12 ? smoothstep(y1.dot(y2) / y1n / 0.5) : 0.0;
            y = w * y1 + (1 - w * y1n) * y2;
          } else {
            y = y1;
          }
          y -= y.dot(x) * x;
          if (y.norm() > 1e-9) {
            y.normalize();
            Mat R;
            R.col(0) = x;
            R.col(1) = y;
            R.col(2) = x.cross(y);
            R = R * R_rest;  // the sole: the ankle->foot frame pitched up by the rest pitch
            double wxyz[4];
            matrix_to_quaternion<double>(R, wxyz);
            q = Eigen::Quaterniond(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
            held = false;
          }
        }
      }
      if (held) ++rep.rotations_held;
      q_prev[k] = q;
      put(spec + (t * 4 + k) * 7, p, q);
    }
  }
}

}  // namespace

const char* spec_mode_name(SpecMode m) {
  switch (m) {
    case SpecMode::kPaper:
      return "paper";
    case SpecMode::kRobust:
      return "robust";
    case SpecMode::kHeading:
      break;
  }
  return "heading";
}

bool parse_spec_mode(const std::string& s, SpecMode* m) {
  if (s == "paper") {
    *m = SpecMode::kPaper;
    return true;
  }
  if (s == "robust") {
    *m = SpecMode::kRobust;
    return true;
  }
  if (s == "heading") {
    *m = SpecMode::kHeading;
    return true;
  }
  return false;
}

bool SpecOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (mode != SpecMode::kPaper && mode != SpecMode::kRobust && mode != SpecMode::kHeading)
    return fail("unknown spec mode");
  if (!(heading_lo >= 0 && heading_lo < heading_hi && heading_hi <= 1))
    return fail("heading_lo and heading_hi must satisfy 0 <= lo < hi <= 1, got " +
                std::to_string(heading_lo) + " and " + std::to_string(heading_hi));
  if (!(std::abs(foot_rest_pitch) < 1.5))
    return fail("foot_rest_pitch must be within +-1.5 rad, got " + std::to_string(foot_rest_pitch));
  if (!(min_segment > 0 && min_segment < 0.01))
    return fail("min_segment must be in (0, 0.01) m, got " + std::to_string(min_segment));
  return true;
}

std::vector<std::string> SpecReport::warnings() const {
  std::vector<std::string> w;
  if (heading_none)
    w.push_back(
        "no frame has a measurable heading (across and chest vectors vertical or zero): "
        "+x assumed");
  else if (heading_held)
    w.push_back("heading partly carried over from earlier frames in " +
                std::to_string(heading_held) + " frames (body lying on its side or degenerate)");
  if (frame0_heading_deg > 15) {
    char b[48];
    std::snprintf(b, sizeof b, "%.0f", frame0_heading_deg);
    w.push_back(std::string("frame 0 faces ") + b +
                " degrees away from +Z (HumanML3D's canonical facing); paper mode keeps that "
                "heading in every frame's spec (the seed's quirk), which maps worse: use --mode "
                "heading (the default), or re-encode the clip (h3d convert --to features) to "
                "canonicalise it");
  }
  if (rotations_held)
    w.push_back(std::to_string(rotations_held) +
                " limb rotations kept from the previous frame (zero-length forearm or foot)");
  return w;
}

Mat procedure1(const Vec& v1, const Vec& v2) {
  const Vec a = v1 / v1.norm(), b = v2 / v2.norm();
  const Vec k = a.cross(b);
  const double theta = std::acos(std::clamp(a.dot(b), -1.0, 1.0));
  const double kn = k.norm();
  if (kn < kProcedure1Threshold) return Mat::Identity();
  const Vec u = k / kn;
  Mat K;
  K << 0, -u.z(), u.y(), u.z(), 0, -u.x(), -u.y(), u.x(), 0;
  return Mat::Identity() + std::sin(theta) * K + (1 - std::cos(theta)) * K * K;
}

void paper_matrix_to_quaternion(const Mat& R, double* q) {
  const double r00 = R(0, 0), r11 = R(1, 1), r22 = R(2, 2);
  q[0] = std::sqrt(std::max(0.0, 1 + r00 + r11 + r22)) / 2;
  q[1] = std::copysign(std::sqrt(std::max(0.0, 1 + r00 - r11 - r22)) / 2, R(2, 1) - R(1, 2));
  q[2] = std::copysign(std::sqrt(std::max(0.0, 1 - r00 + r11 - r22)) / 2, R(0, 2) - R(2, 0));
  q[3] = std::copysign(std::sqrt(std::max(0.0, 1 - r00 - r11 + r22)) / 2, R(1, 0) - R(0, 1));
}

Eigen::Quaterniond rotation_between(const Vec& u_in, const Vec& v_in, const Vec& preferred_axis) {
  const Vec u = u_in.normalized(), v = v_in.normalized();
  const double c = u.dot(v);
  const Vec k = u.cross(v);
  // (1 + c, k) has norm sqrt(2 (1 + c)): well away from zero unless v is (nearly) opposite to u.
  if (1 + c > 1e-12) {
    Eigen::Quaterniond q(1 + c, k.x(), k.y(), k.z());
    q.normalize();
    return q;
  }
  Vec axis = preferred_axis - preferred_axis.dot(u) * u;
  if (axis.norm() < 1e-6) {
    // The preferred axis is along u: take the coordinate axis least aligned with u.
    Eigen::Index i;
    u.cwiseAbs().minCoeff(&i);
    Vec e = Vec::Zero();
    e[i] = 1;
    axis = e - e.dot(u) * u;
  }
  axis.normalize();
  return Eigen::Quaterniond(0, axis.x(), axis.y(), axis.z());
}

void limb_spec(const double* joints_W, std::size_t frames, const SpecOptions& opt, double* spec,
               SpecReport* report) {
  std::string why;
  if (!opt.IsValid(&why)) throw Error("invalid limb-spec options: " + why);
  if (frames == 0) throw Error("empty clip (0 frames)");
  const std::size_t n = frames * hml::kJoints * 3;
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(joints_W[i]))
      throw Error(std::string(std::isnan(joints_W[i]) ? "contains NaN" : "contains infinity") +
                  " (first at frame " + std::to_string(i / (hml::kJoints * 3)) + ")");
  SpecReport rep;
  const Clip J{joints_W};
  if (opt.mode == SpecMode::kPaper)
    paper_spec(J, frames, spec, rep);
  else if (opt.mode == SpecMode::kHeading)
    heading_spec(J, frames, opt, spec, rep);
  else
    robust_spec(J, frames, opt, spec, rep);
  if (report) *report = rep;
}

std::vector<double> limb_spec(const std::vector<double>& joints_W, std::size_t frames,
                              const SpecOptions& opt, SpecReport* report) {
  if (joints_W.size() != frames * hml::kJoints * 3)
    throw Error("limb_spec: expected " + std::to_string(frames) + " x 22 x 3 values, got " +
                std::to_string(joints_W.size()));
  std::vector<double> out(frames * kLimbSpecSize);
  limb_spec(joints_W.data(), frames, opt, out.data(), report);
  return out;
}

}  // namespace h3d::mapper
