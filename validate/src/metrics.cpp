#include "validate/metrics.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <numeric>

#include <nlohmann/json.hpp>

#include "converters/skeleton.hpp"
#include "formats/error.hpp"
#include "mapper/ik.hpp"

namespace h3d::validate {

const std::array<const char*, 4> kLimbNames{"left_arm", "right_arm", "left_leg", "right_leg"};

namespace {

using json = nlohmann::ordered_json;
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = 180 / kPi;

// numpy.gradient along time of one column: central differences inside, one-sided at the ends.
void gradient(const double* x, std::size_t T, std::size_t stride, double dt, double* out) {
  if (T < 2) {
    if (T == 1) out[0] = 0;
    return;
  }
  out[0] = (x[stride] - x[0]) / dt;
  out[(T - 1) * stride] = (x[(T - 1) * stride] - x[(T - 2) * stride]) / dt;
  for (std::size_t t = 1; t + 1 < T; ++t)
    out[t * stride] = (x[(t + 1) * stride] - x[(t - 1) * stride]) / (2 * dt);
}

void gradient_columns(const std::vector<double>& x, std::size_t T, std::size_t cols, double dt,
                      std::vector<double>& out) {
  out.assign(T * cols, 0.0);
  for (std::size_t c = 0; c < cols; ++c) gradient(x.data() + c, T, cols, dt, out.data() + c);
}

// Heading (rad) of a unit quaternion (w,x,y,z): the yaw of its rotated x axis about z.
double yaw_of(const double* q) {
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(n > 0)) return 0;
  const double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  return std::atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
}

double wrap_pi(double a) {
  a = std::fmod(a + kPi, 2 * kPi);
  if (a < 0) a += 2 * kPi;
  return a - kPi;
}

bool all_finite(const std::vector<double>& v) {
  return std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); });
}

json limb_error_json(const mapper::LimbError& e) {
  json j;
  j["position"] = e.position;
  j["position_m"] = e.position_m;
  j["rotation_deg"] = e.rotation_deg;
  return j;
}

json npr_json(const mapper::NprReport& r) {
  json j;
  j["total"] = r.total;
  j["trans"] = r.trans;
  j["quat_deg"] = r.quat;
  json limbs;
  for (std::size_t k = 0; k < 4; ++k) limbs[kLimbNames[k]] = limb_error_json(r.limbs[k]);
  j["limbs"] = limbs;
  return j;
}

// nlohmann's dump(1) text written as it goes, without a tree of nodes (a clip's summary has about
// 600 of them): the same bytes, from the library's own number formatting (detail::to_chars,
// what its serializer calls), its escaping (strings that need it go through it), its layout ("{"
// and newline, one space of indent a level, `"key": value`, ",\n" between, "{}" and "[]" when
// empty) and its types (C++ integers as integers, floating-point values as doubles, NaN and
// infinity as null).
class PrettyJson {
 public:
  explicit PrettyJson(std::string& o) : o_(o) {}
  PrettyJson& open(char c) {
    item();
    o_ += c;
    open_.push_back(0);
    return *this;
  }
  PrettyJson& close(char c) {
    const std::size_t items = open_.back();
    open_.pop_back();
    if (items > 0) {
      o_ += '\n';
      o_.append(open_.size(), ' ');
    }
    o_ += c;
    return *this;
  }
  PrettyJson& key(const char* k) {
    item();
    string(k);
    o_ += ": ";
    keyed_ = true;
    return *this;
  }
  template <class T>
  PrettyJson& value(const T& v) {
    if constexpr (std::is_same_v<T, std::vector<std::string>>) {
      open('[');  // (open() places itself)
      for (const std::string& e : v) value(e);
      close(']');
      return *this;
    }
    item();
    if constexpr (std::is_same_v<T, bool>) {
      o_ += v ? "true" : "false";
    } else if constexpr (std::is_integral_v<T>) {
      o_ += std::to_string(v);
    } else if constexpr (std::is_floating_point_v<T>) {
      const double d = static_cast<double>(v);
      if (!std::isfinite(d)) {
        o_ += "null";
      } else {
        char b[64];
        o_.append(b, nlohmann::detail::to_chars(b, b + sizeof b, d));
      }
    } else if constexpr (!std::is_same_v<T, std::vector<std::string>>) {
      string(std::string_view(v));
    }
    return *this;
  }
  template <class T>
  PrettyJson& field(const char* k, const T& v) {
    return key(k).value(v);
  }

 private:
  // Before an object's key or an array's element: the separator and the indent; a value after a
  // key needs neither.
  void item() {
    if (keyed_) {
      keyed_ = false;
      return;
    }
    if (open_.empty()) return;
    o_ += open_.back()++ ? ",\n" : "\n";
    o_.append(open_.size(), ' ');
  }
  void string(std::string_view v) {
    const bool plain = std::all_of(v.begin(), v.end(), [](char c) {
      return static_cast<unsigned char>(c) >= 0x20 && static_cast<unsigned char>(c) < 0x7F &&
             c != '"' && c != '\\';
    });
    if (plain) {
      o_ += '"';
      o_ += v;
      o_ += '"';
    } else {
      o_ += json(std::string(v)).dump();  // nlohmann's escaping (and its error on bad UTF-8)
    }
  }

  std::string& o_;
  std::vector<std::size_t> open_;  // items so far in each open object or array
  bool keyed_ = false;
};

void limb_error_text(PrettyJson& w, const mapper::LimbError& e) {
  w.open('{').field("position", e.position).field("position_m", e.position_m);
  w.field("rotation_deg", e.rotation_deg).close('}');
}

// The summary's indented text (dump(1) of the tree nlohmann would build of it, key for key).
std::string summary_indented(const ClipSummary& s) {
  std::string o;
  o.reserve(20000);
  PrettyJson w(o);
  w.open('{').field("name", s.name).field("frames", s.frames).field("fps", s.fps);
  w.key("npr").open('{').field("total", s.npr.total).field("trans", s.npr.trans);
  w.field("quat_deg", s.npr.quat).key("limbs").open('{');
  for (std::size_t k = 0; k < 4; ++k) limb_error_text(w.key(kLimbNames[k]), s.npr.limbs[k]);
  w.close('}').close('}');
  w.field("npr_max", s.npr_max).field("worst_frame", s.worst_frame);
  w.key("limbs").open('{');
  for (std::size_t k = 0; k < 4; ++k) {
    const LimbSummary& l = s.limbs[k];
    w.key(kLimbNames[k]).open('{');
    limb_error_text(w.key("mean"), l.mean);
    limb_error_text(w.key("max"), l.max);
    w.field("worst_frame", l.worst_frame).key("trajectory").open('{');
    w.field("rms", l.path_rms).field("mean", l.mean.position).field("max", l.max.position);
    w.field("velocity_error", l.velocity_error).field("path_length_human", l.path_length_human);
    w.field("path_length_robot", l.path_length_robot).close('}').close('}');
  }
  w.close('}').key("joints").open('[');
  for (const JointSummary& q : s.joints) {
    w.open('{').field("name", q.name).field("lower", q.lower).field("upper", q.upper);
    w.field("velocity_limit", q.velocity_limit).field("min", q.min).field("max", q.max);
    w.field("min_margin", q.min_margin).field("violation_frames", q.violation_frames);
    w.field("near_limit_frames", q.near_limit_frames).field("peak_velocity", q.peak_velocity);
    w.field("peak_velocity_ratio", q.peak_velocity_ratio);
    w.field("over_velocity_frames", q.over_velocity_frames).field("rms_velocity", q.rms_velocity);
    w.field("peak_acceleration", q.peak_acceleration).field("peak_jerk", q.peak_jerk).close('}');
  }
  w.close(']');
  w.field("limit_violation_frames", s.limit_violation_frames);
  w.field("over_velocity_frames", s.over_velocity_frames);
  w.field("peak_velocity_ratio", s.peak_velocity_ratio);
  w.field("peak_velocity_joint", s.peak_velocity_joint);
  w.key("hip_coupling").open('{');
  w.field("human_common_yaw_mean_deg", s.hip.human_common_mean_deg);
  w.field("human_common_yaw_max_deg", s.hip.human_common_max_deg);
  w.field("robot_common_yaw_mean_deg", s.hip.robot_common_mean_deg);
  w.field("common_yaw_error_mean_deg", s.hip.common_error_mean_deg);
  w.field("differential_yaw_error_mean_deg", s.hip.differential_error_mean_deg);
  w.field("hip_yaw_pitch_min", s.hip.hip_yaw_pitch_min);
  w.field("hip_yaw_pitch_max", s.hip.hip_yaw_pitch_max).close('}');
  w.key("self_collision").open('{').field("checked", s.collision.checked);
  w.field("pairs_checked", s.collision.pairs_checked);
  w.field("frames_affected", s.collision.frames_affected);
  w.field("max_depth_m", s.collision.max_depth).key("pairs").open('[');
  for (const ContactPair& p : s.collision.pairs) {
    w.open('{').field("pair", p.name).field("frames", p.frames);
    w.field("first_frame", p.first_frame).field("worst_frame", p.worst_frame);
    w.field("max_depth_m", p.max_depth).close('}');
  }
  w.close(']').field("excluded", s.collision.excluded).close('}');
  w.key("human").open('{').field("available", s.human.available);
  if (s.human.available) {
    w.key("bones").open('[');
    for (const BoneSummary& b : s.human.bones) {
      w.open('{').field("bone", b.name).field("mean_m", b.mean).field("cv", b.cv);
      w.field("target_m", b.target).field("ratio", b.ratio).close('}');
    }
    w.close(']').field("bone_cv_max", s.human.max_cv);
    w.field("bone_cv_max_bone", s.human.max_cv_bone);
    w.field("bone_ratio_min", s.human.ratio_min).field("bone_ratio_max", s.human.ratio_max);
    w.key("foot_sliding").open('{');
    const char* side[2] = {"left", "right"};
    for (std::size_t f = 0; f < 2; ++f) {
      w.key(side[f]).open('{').field("contact_frames", s.human.feet[f].contact_frames);
      w.field("mean_speed", s.human.feet[f].mean_speed);
      w.field("max_speed", s.human.feet[f].max_speed);
      w.field("distance_m", s.human.feet[f].distance).close('}');
    }
    w.close('}');
  }
  w.close('}').field("warnings", s.warnings).close('}');
  return o;
}

}  // namespace

bool MetricsOptions::IsValid(std::string* why) const {
  auto bad = [&](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (!(near_limit_rad >= 0) || !std::isfinite(near_limit_rad))
    return bad("near_limit_rad must be >= 0");
  if (!(collision_exclude_m >= 0) || !std::isfinite(collision_exclude_m))
    return bad("collision_exclude_m must be >= 0");
  if (!(collision_tolerance_m >= 0) || !std::isfinite(collision_tolerance_m))
    return bad("collision_tolerance_m must be >= 0");
  if (!(foot_height_m > 0) || !std::isfinite(foot_height_m))
    return bad("foot_height_m must be > 0");
  return spec.IsValid(why);
}

// --- One clip
// ------------------------------------------------------------------------------------------

ClipMetrics compute_clip_metrics(const ClipInput& clip, const MetricsOptions& opt) {
  const std::string who = clip.name.empty() ? std::string("clip") : clip.name;
  auto fail = [&](const std::string& m) { return Error(who + ": " + m); };
  std::string why;
  if (!opt.IsValid(&why)) throw fail("invalid metrics options: " + why);
  const mapper::RobotModel& model = opt.model ? *opt.model : mapper::RobotModel::nao();
  const std::size_t T = clip.frames, dof = model.dof();
  if (T == 0) throw fail("empty clip (0 frames)");
  if (!(clip.fps > 0) || !std::isfinite(clip.fps)) throw fail("fps must be > 0");
  if (clip.angles.size() != T * dof)
    throw fail("expected " + std::to_string(T) + " x " + std::to_string(dof) +
               " joint angles, got " + std::to_string(clip.angles.size()) + " values");
  if (!all_finite(clip.angles)) throw fail("the joint angles hold NaN or infinite values");
  const bool have_joints = !clip.joints.empty();
  if (have_joints) {
    if (clip.joints.size() != T * 66)
      throw fail("expected " + std::to_string(T) +
                 " x 22 x 3 human joints (as many frames as the "
                 "angles), got " +
                 std::to_string(clip.joints.size()) + " values");
    if (!all_finite(clip.joints)) throw fail("the human joints hold NaN or infinite values");
  }
  ClipMetrics m;
  ClipSummary& s = m.summary;
  s.name = clip.name;
  s.frames = T;
  s.fps = clip.fps;
  s.warnings = clip.warnings;
  m.dof = dof;
  m.angles = clip.angles;
  if (!clip.spec.empty()) {
    if (clip.spec.size() != T * 28)
      throw fail("expected " + std::to_string(T) +
                 " x 28 limb specification values (as many "
                 "frames as the angles), got " +
                 std::to_string(clip.spec.size()));
    if (!all_finite(clip.spec)) throw fail("the limb specification holds NaN or infinite values");
    m.target_spec = clip.spec;
  } else if (have_joints) {
    mapper::SpecReport rep;
    try {
      m.target_spec = mapper::limb_spec(clip.joints, T, opt.spec, &rep);
    } catch (const Error& e) {
      throw fail(std::string("human limb specification: ") + e.what());
    }
    for (const auto& w : rep.warnings()) s.warnings.push_back(w);
  } else {
    throw fail("neither a human limb specification nor human joints were given");
  }

  // Forward kinematics, NPR, self-collision.
  const std::array<double, 4> lengths = mapper::limb_lengths(model);
  std::unique_ptr<SelfCollision> own;
  const SelfCollision* sc = nullptr;
  if (opt.collisions) {
    if (opt.collision != nullptr && &opt.collision->model() == &model) {
      sc = opt.collision;
    } else {
      own = std::make_unique<SelfCollision>(model, opt.collision_exclude_m);
      sc = own.get();
    }
  }
  const std::size_t P = sc ? sc->pairs().size() : 0;
  std::vector<double> dist(P);
  std::vector<ContactPair> pair_stats(P);
  for (std::size_t i = 0; i < P; ++i) {
    pair_stats[i].name = sc->pairs()[i].name;
    pair_stats[i].link_a = sc->pairs()[i].link_a;
    pair_stats[i].link_b = sc->pairs()[i].link_b;
  }
  std::vector<std::vector<int>> contact_raw(T);
  m.npr.resize(T);
  m.robot_spec.resize(T * 28);
  m.contacts.assign(T, 0);
  m.penetration.assign(T, 0.0);
  mapper::FkData<double> fk;
  mapper::NprMean mean;
  for (std::size_t t = 0; t < T; ++t) {
    const double* q = clip.angles.data() + t * dof;
    double* pred = m.robot_spec.data() + t * 28;
    mapper::forward_kinematics(model, q, fk);
    mapper::robot_spec(model, fk, pred);
    m.npr[t] = mapper::npr_report(pred, m.target_spec.data() + t * 28, lengths);
    mean.add(m.npr[t]);
    if (m.npr[t].total > s.npr_max || t == 0) s.npr_max = m.npr[t].total, s.worst_frame = t;
    if (sc) {
      sc->distances(fk, dist.data(), -opt.collision_tolerance_m);  // contacts are what counts
      for (std::size_t i = 0; i < P; ++i) {
        if (!(dist[i] < -opt.collision_tolerance_m)) continue;
        const double depth = -dist[i];
        ContactPair& c = pair_stats[i];
        if (c.frames == 0) c.first_frame = t;
        if (depth > c.max_depth) c.max_depth = depth, c.worst_frame = t;
        ++c.frames;
        ++m.contacts[t];
        m.penetration[t] = std::max(m.penetration[t], depth);
        contact_raw[t].push_back(static_cast<int>(i));
      }
    }
  }
  s.npr = mean.mean();

  // Per-limb and end-effector summaries.
  const double dt = 1 / clip.fps;
  for (std::size_t k = 0; k < 4; ++k) {
    LimbSummary& l = s.limbs[k];
    l.mean = s.npr.limbs[k];
    double sq = 0;
    for (std::size_t t = 0; t < T; ++t) {
      const mapper::LimbError& e = m.npr[t].limbs[k];
      if (e.position > l.max.position || t == 0) l.max.position = e.position, l.worst_frame = t;
      l.max.position_m = std::max(l.max.position_m, e.position_m);
      l.max.rotation_deg = std::max(l.max.rotation_deg, e.rotation_deg);
      sq += e.position * e.position;
    }
    l.path_rms = std::sqrt(sq / static_cast<double>(T));
    std::vector<double> ph(T * 3), pr(T * 3), vh, vr;
    for (std::size_t t = 0; t < T; ++t)
      for (std::size_t i = 0; i < 3; ++i) {
        ph[t * 3 + i] = m.target_spec[t * 28 + 7 * k + i];
        pr[t * 3 + i] = m.robot_spec[t * 28 + 7 * k + i];
      }
    gradient_columns(ph, T, 3, dt, vh);
    gradient_columns(pr, T, 3, dt, vr);
    double ve = 0;
    for (std::size_t t = 0; t < T; ++t) {
      ve += (Eigen::Map<const Eigen::Vector3d>(vh.data() + 3 * t) -
             Eigen::Map<const Eigen::Vector3d>(vr.data() + 3 * t))
                .norm();
      if (t + 1 < T) {
        l.path_length_human += (Eigen::Map<const Eigen::Vector3d>(ph.data() + 3 * t + 3) -
                                Eigen::Map<const Eigen::Vector3d>(ph.data() + 3 * t))
                                   .norm();
        l.path_length_robot += (Eigen::Map<const Eigen::Vector3d>(pr.data() + 3 * t + 3) -
                                Eigen::Map<const Eigen::Vector3d>(pr.data() + 3 * t))
                                   .norm();
      }
    }
    l.velocity_error = ve / static_cast<double>(T);
  }

  // Joints: limits, velocity, acceleration, jerk.
  gradient_columns(clip.angles, T, dof, dt, m.velocity);
  gradient_columns(m.velocity, T, dof, dt, m.acceleration);
  gradient_columns(m.acceleration, T, dof, dt, m.jerk);
  m.min_margin.assign(T, std::numeric_limits<double>::infinity());
  m.velocity_ratio.assign(T, 0.0);
  std::vector<unsigned char> violated(T, 0), over(T, 0);
  s.joints.resize(dof);
  for (std::size_t i = 0; i < dof; ++i) {
    const Eigen::Index ki = static_cast<Eigen::Index>(i);
    JointSummary& j = s.joints[i];
    j.name = model.joints()[static_cast<std::size_t>(model.dof_joint(i))].name;
    j.lower = model.lower()[ki];
    j.upper = model.upper()[ki];
    j.velocity_limit = model.velocity_limits()[ki];
    j.min = std::numeric_limits<double>::infinity();
    j.max = -j.min;
    j.min_margin = j.min;
    double v2 = 0;
    for (std::size_t t = 0; t < T; ++t) {
      const double q = clip.angles[t * dof + i];
      const double margin = std::min(q - j.lower, j.upper - q);
      j.min = std::min(j.min, q), j.max = std::max(j.max, q);
      j.min_margin = std::min(j.min_margin, margin);
      m.min_margin[t] = std::min(m.min_margin[t], margin);
      if (margin < 0) {
        ++j.violation_frames;
        violated[t] = 1;
      } else if (margin < opt.near_limit_rad) {
        ++j.near_limit_frames;
      }
      const double v = std::fabs(m.velocity[t * dof + i]);
      v2 += v * v;
      j.peak_velocity = std::max(j.peak_velocity, v);
      if (j.velocity_limit > 0) {
        m.velocity_ratio[t] = std::max(m.velocity_ratio[t], v / j.velocity_limit);
        if (v > j.velocity_limit) ++j.over_velocity_frames, over[t] = 1;
      }
      j.peak_acceleration = std::max(j.peak_acceleration, std::fabs(m.acceleration[t * dof + i]));
      j.peak_jerk = std::max(j.peak_jerk, std::fabs(m.jerk[t * dof + i]));
    }
    j.rms_velocity = std::sqrt(v2 / static_cast<double>(T));
    j.peak_velocity_ratio = j.velocity_limit > 0 ? j.peak_velocity / j.velocity_limit : 0;
    if (j.peak_velocity_ratio > s.peak_velocity_ratio || i == 0)
      s.peak_velocity_ratio = j.peak_velocity_ratio, s.peak_velocity_joint = j.name;
  }
  s.limit_violation_frames =
      static_cast<std::size_t>(std::count(violated.begin(), violated.end(), 1));
  s.over_velocity_frames = static_cast<std::size_t>(std::count(over.begin(), over.end(), 1));

  // Hip coupling: foot headings of the leg rows (2 left, 3 right).
  m.human_common_yaw_deg.resize(T);
  m.robot_common_yaw_deg.resize(T);
  {
    HipCouplingSummary& h = s.hip;
    for (std::size_t t = 0; t < T; ++t) {
      const double* th = m.target_spec.data() + t * 28;
      const double* tr = m.robot_spec.data() + t * 28;
      const double hl = yaw_of(th + 7 * 2 + 3), hr = yaw_of(th + 7 * 3 + 3);
      const double rl = yaw_of(tr + 7 * 2 + 3), rr = yaw_of(tr + 7 * 3 + 3);
      // Half-angle means stay meaningful across the +-180 degree seam.
      const double hc = wrap_pi(hr + wrap_pi(hl - hr) / 2), hd = wrap_pi(hl - hr) / 2;
      const double rc = wrap_pi(rr + wrap_pi(rl - rr) / 2), rd = wrap_pi(rl - rr) / 2;
      m.human_common_yaw_deg[t] = hc * kDeg;
      m.robot_common_yaw_deg[t] = rc * kDeg;
      h.human_common_mean_deg += std::fabs(hc) * kDeg;
      h.human_common_max_deg = std::max(h.human_common_max_deg, std::fabs(hc) * kDeg);
      h.robot_common_mean_deg += std::fabs(rc) * kDeg;
      h.common_error_mean_deg += std::fabs(wrap_pi(hc - rc)) * kDeg;
      h.differential_error_mean_deg += std::fabs(wrap_pi(hd - rd)) * kDeg;
    }
    const double n = static_cast<double>(T);
    h.human_common_mean_deg /= n, h.robot_common_mean_deg /= n;
    h.common_error_mean_deg /= n, h.differential_error_mean_deg /= n;
    const int hyp = model.find_joint("LHipYawPitch");
    for (std::size_t i = 0; i < dof; ++i)
      if (model.dof_joint(i) == hyp) {
        h.hip_yaw_pitch_min = s.joints[i].min;
        h.hip_yaw_pitch_max = s.joints[i].max;
      }
  }

  // Self-collision summary: pairs in contact, deepest first; per frame, indices into that list.
  CollisionSummary& c = s.collision;
  c.checked = static_cast<bool>(sc);
  if (sc) {
    c.pairs_checked = P;
    for (const auto& p : sc->excluded()) c.excluded.push_back(p.name + ": " + p.reason);
    std::vector<int> order;
    for (std::size_t i = 0; i < P; ++i)
      if (pair_stats[i].frames > 0) order.push_back(static_cast<int>(i));
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return pair_stats[static_cast<std::size_t>(a)].max_depth >
             pair_stats[static_cast<std::size_t>(b)].max_depth;
    });
    std::vector<int> rank(P, -1);
    for (std::size_t r = 0; r < order.size(); ++r) {
      rank[static_cast<std::size_t>(order[r])] = static_cast<int>(r);
      c.pairs.push_back(pair_stats[static_cast<std::size_t>(order[r])]);
    }
    m.contact_pairs.resize(T);
    for (std::size_t t = 0; t < T; ++t) {
      for (int i : contact_raw[t]) m.contact_pairs[t].push_back(rank[static_cast<std::size_t>(i)]);
      if (m.contacts[t] > 0) ++c.frames_affected;
      c.max_depth = std::max(c.max_depth, m.penetration[t]);
    }
  } else {
    m.contact_pairs.assign(T, {});
  }

  // Human: bone lengths and foot sliding.
  HumanSummary& hu = s.human;
  hu.available = have_joints;
  if (have_joints) {
    const converters::Skeleton& sk = converters::Skeleton::humanml3d();
    const std::size_t J = 22;
    auto P3 = [&](std::size_t t, std::size_t j) {
      return Eigen::Map<const Eigen::Vector3d>(clip.joints.data() + (t * J + j) * 3);
    };
    m.bone_deviation.assign(T, 0.0);
    std::vector<double> len(T);
    hu.ratio_min = std::numeric_limits<double>::infinity();
    hu.ratio_max = -hu.ratio_min;
    for (std::size_t j = 1; j < J; ++j) {
      const std::size_t p = static_cast<std::size_t>(sk.parents[j]);
      double sum = 0;
      for (std::size_t t = 0; t < T; ++t) sum += len[t] = (P3(t, j) - P3(t, p)).norm();
      BoneSummary b;
      b.name = sk.names[j];
      b.mean = sum / static_cast<double>(T);
      double var = 0;
      for (std::size_t t = 0; t < T; ++t) var += (len[t] - b.mean) * (len[t] - b.mean);
      const double sd = std::sqrt(var / static_cast<double>(T));
      b.cv = b.mean > 0 ? sd / b.mean : 0;
      b.target = sk.target_lengths[j];
      b.ratio = b.target > 0 ? b.mean / b.target : 0;
      if (b.mean > 0)
        for (std::size_t t = 0; t < T; ++t)
          m.bone_deviation[t] = std::max(m.bone_deviation[t], std::fabs(len[t] / b.mean - 1));
      if (b.cv > hu.max_cv || hu.max_cv_bone.empty()) hu.max_cv = b.cv, hu.max_cv_bone = b.name;
      hu.ratio_min = std::min(hu.ratio_min, b.ratio);
      hu.ratio_max = std::max(hu.ratio_max, b.ratio);
      hu.bones.push_back(b);
    }
    // Feet: ankle and toe joints; each joint type's floor is its lowest height over the clip.
    const std::size_t ankles[2] = {7, 8}, toes[2] = {10, 11};
    double floor_ankle = std::numeric_limits<double>::infinity(), floor_toe = floor_ankle;
    for (std::size_t t = 0; t < T; ++t)
      for (std::size_t f = 0; f < 2; ++f) {
        floor_ankle = std::min(floor_ankle, P3(t, ankles[f]).y());
        floor_toe = std::min(floor_toe, P3(t, toes[f]).y());
      }
    m.foot_speed.assign(T * 2, 0.0);
    m.foot_contact.assign(T * 2, 0);
    for (std::size_t f = 0; f < 2; ++f) {
      const std::size_t js[2] = {ankles[f], toes[f]};
      const double floors[2] = {floor_ankle, floor_toe};
      std::vector<double> speed[2];
      for (std::size_t a = 0; a < 2; ++a) {
        std::vector<double> xz(T * 2), v;
        for (std::size_t t = 0; t < T; ++t)
          xz[2 * t] = P3(t, js[a]).x(), xz[2 * t + 1] = P3(t, js[a]).z();
        gradient_columns(xz, T, 2, dt, v);
        speed[a].resize(T);
        for (std::size_t t = 0; t < T; ++t) speed[a][t] = std::hypot(v[2 * t], v[2 * t + 1]);
      }
      FootSummary& fs = hu.feet[f];
      double sum = 0;
      for (std::size_t t = 0; t < T; ++t) {
        bool on = false;
        double sp = 0;
        for (std::size_t a = 0; a < 2; ++a)
          if (P3(t, js[a]).y() - floors[a] < opt.foot_height_m)
            on = true, sp = std::max(sp, speed[a][t]);
        if (!on) continue;
        m.foot_contact[2 * t + f] = 1;
        m.foot_speed[2 * t + f] = sp;
        ++fs.contact_frames;
        sum += sp;
        fs.max_speed = std::max(fs.max_speed, sp);
        fs.distance += sp * dt;
      }
      fs.mean_speed = fs.contact_frames ? sum / static_cast<double>(fs.contact_frames) : 0;
    }
  }
  return m;
}

std::string summary_json(const ClipSummary& s) {
  return summary_indented(s);
}

namespace {

// The per-frame series are written directly (nlohmann's tree of one node per number cost more than
// the mapping): numbers as float32 in their shortest round-trip form.
struct SeriesWriter {
  std::string& o;
  void num(double v) {
    const float f = static_cast<float>(v);
    if (!std::isfinite(f)) {
      o += "null";
      return;
    }
    char b[32];
    const auto r = std::to_chars(b, b + sizeof b, f);
    o.append(b, r.ptr);
  }
  void key(const char* k) {
    if (o.back() != '{') o += ',';
    o += '"';
    o += k;
    o += "\":";
  }
  template <class V>
  void array(const V& v) {
    o += '[';
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (i) o += ',';
      num(static_cast<double>(v[i]));
    }
    o += ']';
  }
  void rows(const double* v, std::size_t T, std::size_t cols) {
    o += '[';
    for (std::size_t t = 0; t < T; ++t) {
      if (t) o += ',';
      o += '[';
      for (std::size_t c = 0; c < cols; ++c) {
        if (c) o += ',';
        num(v[t * cols + c]);
      }
      o += ']';
    }
    o += ']';
  }
  void ints(const std::vector<int>& v) {
    o += '[';
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (i) o += ',';
      o += std::to_string(v[i]);
    }
    o += ']';
  }
};

}  // namespace

namespace {

// nlohmann's compact text of the value whose indented text (dump(n)) is `indented`: the same
// text without the whitespace outside strings (the indentation and the space after each colon are
// all dump(n) adds).
std::string compact_of_indented(const std::string& indented) {
  std::string o;
  o.reserve(indented.size());
  bool in_string = false;
  for (std::size_t i = 0; i < indented.size(); ++i) {
    const char c = indented[i];
    if (in_string) {
      o += c;
      if (c == '\\' && i + 1 < indented.size()) {
        o += indented[++i];
      } else if (c == '"') {
        in_string = false;
      }
    } else if (c != ' ' && c != '\n') {
      o += c;
      in_string = c == '"';
    }
  }
  return o;
}

}  // namespace

std::string ClipMetrics::to_json(bool per_frame, std::string* summary_text) const {
  // The summary's text is made once (indented, for the corpus's metrics.json), its compact text
  // for this file taken from that: j.dump() of {"limbs": ..., "summary": ...}, byte for byte.
  std::string indented = summary_indented(summary);
  std::string o = "{\"limbs\":" + json(kLimbNames).dump() + ",\"summary\":";
  o += compact_of_indented(indented);
  o += '}';
  if (summary_text) *summary_text = std::move(indented);
  if (!per_frame) return o + "\n";
  o.pop_back();  // the closing brace: the per-frame block follows
  const std::size_t T = summary.frames;
  o.reserve(o.size() + T * (dof * 4 + 80) * 12);
  o += ",\"per_frame\":{";
  SeriesWriter w{o};
  std::vector<double> total(T), trans(T), quat(T), pos(T * 4), pos_m(T * 4), rot(T * 4);
  for (std::size_t t = 0; t < T; ++t) {
    total[t] = npr[t].total, trans[t] = npr[t].trans, quat[t] = npr[t].quat;
    for (std::size_t k = 0; k < 4; ++k) {
      pos[t * 4 + k] = npr[t].limbs[k].position;
      pos_m[t * 4 + k] = npr[t].limbs[k].position_m;
      rot[t * 4 + k] = npr[t].limbs[k].rotation_deg;
    }
  }
  w.key("npr_total"), w.array(total);
  w.key("npr_trans"), w.array(trans);
  w.key("npr_quat_deg"), w.array(quat);
  w.key("position_error"), w.rows(pos.data(), T, 4);
  w.key("position_error_m"), w.rows(pos_m.data(), T, 4);
  w.key("rotation_error_deg"), w.rows(rot.data(), T, 4);
  w.key("angles"), w.rows(angles.data(), T, dof);
  w.key("velocity"), w.rows(velocity.data(), T, dof);
  w.key("acceleration"), w.rows(acceleration.data(), T, dof);
  w.key("jerk"), w.rows(jerk.data(), T, dof);
  w.key("human_spec"), w.rows(target_spec.data(), T, 28);
  w.key("robot_spec"), w.rows(robot_spec.data(), T, 28);
  w.key("min_limit_margin"), w.array(min_margin);
  w.key("max_velocity_ratio"), w.array(velocity_ratio);
  w.key("human_common_yaw_deg"), w.array(human_common_yaw_deg);
  w.key("robot_common_yaw_deg"), w.array(robot_common_yaw_deg);
  w.key("contacts"), w.ints(contacts);
  w.key("penetration_m"), w.array(penetration);
  w.key("contact_pairs");
  o += '[';
  for (std::size_t t = 0; t < contact_pairs.size(); ++t) {
    if (t) o += ',';
    w.ints(contact_pairs[t]);
  }
  o += ']';
  if (summary.human.available) {
    w.key("bone_deviation"), w.array(bone_deviation);
    w.key("foot_sliding_speed"), w.rows(foot_speed.data(), T, 2);
    w.key("foot_contact");
    o += '[';
    for (std::size_t t = 0; t < T; ++t) {
      if (t) o += ',';
      o += foot_contact[2 * t] ? "[true," : "[false,";
      o += foot_contact[2 * t + 1] ? "true]" : "false]";
    }
    o += ']';
  }
  o += "}}\n";
  return o;
}

// --- Corpus
// --------------------------------------------------------------------------------------------

ClipEntry failed_entry(const std::string& name, const std::string& error) {
  ClipEntry e;
  e.name = name;
  e.ok = false;
  e.error = error;
  return e;
}

CorpusMetrics CorpusMetrics::from(const std::vector<ClipEntry>& entries) {
  CorpusMetrics c;
  c.clips = entries.size();
  double slide_sum = 0, slide_frames = 0;
  for (const ClipEntry& e : entries) {
    if (!e.ok) {
      ++c.failed;
      continue;
    }
    ++c.ok;
    const ClipSummary& s = e.summary;
    const double f = static_cast<double>(s.frames);
    c.frames += s.frames;
    c.npr.total += f * s.npr.total, c.npr.trans += f * s.npr.trans, c.npr.quat += f * s.npr.quat;
    for (std::size_t k = 0; k < 4; ++k) {
      c.npr.limbs[k].position += f * s.npr.limbs[k].position;
      c.npr.limbs[k].position_m += f * s.npr.limbs[k].position_m;
      c.npr.limbs[k].rotation_deg += f * s.npr.limbs[k].rotation_deg;
    }
    c.npr_clip_mean += s.npr.total;
    if (s.npr.total > c.npr_clip_max || c.worst_clip.empty())
      c.npr_clip_max = s.npr.total, c.worst_clip = s.name;
    if (s.limit_violation_frames) ++c.clips_with_limit_violations;
    if (s.over_velocity_frames) ++c.clips_over_velocity;
    if (s.collision.frames_affected) ++c.clips_with_collisions;
    c.collision_frames += s.collision.frames_affected;
    c.max_penetration = std::max(c.max_penetration, s.collision.max_depth);
    if (s.human.available) {
      for (const FootSummary& fs : s.human.feet) {
        slide_sum += fs.mean_speed * static_cast<double>(fs.contact_frames);
        slide_frames += static_cast<double>(fs.contact_frames);
      }
      c.bone_cv_max = std::max(c.bone_cv_max, s.human.max_cv);
    }
  }
  if (c.frames > 0) {
    const double n = static_cast<double>(c.frames);
    c.npr.total /= n, c.npr.trans /= n, c.npr.quat /= n;
    for (auto& l : c.npr.limbs) l.position /= n, l.position_m /= n, l.rotation_deg /= n;
  }
  if (c.ok > 0) c.npr_clip_mean /= static_cast<double>(c.ok);
  c.foot_sliding_mean = slide_frames > 0 ? slide_sum / slide_frames : 0;
  return c;
}

namespace {
json corpus_to_json(const CorpusMetrics& c) {
  json j;
  j["clips"] = c.clips;
  j["ok"] = c.ok;
  j["failed"] = c.failed;
  j["frames"] = c.frames;
  j["npr"] = npr_json(c.npr);
  j["npr_clip_mean"] = c.npr_clip_mean;
  j["npr_clip_max"] = c.npr_clip_max;
  j["worst_clip"] = c.worst_clip;
  j["clips_with_limit_violations"] = c.clips_with_limit_violations;
  j["clips_over_velocity"] = c.clips_over_velocity;
  j["clips_with_collisions"] = c.clips_with_collisions;
  j["collision_frames"] = c.collision_frames;
  j["max_penetration_m"] = c.max_penetration;
  j["foot_sliding_mean_speed"] = c.foot_sliding_mean;
  j["bone_cv_max"] = c.bone_cv_max;
  return j;
}
}  // namespace

std::string CorpusMetrics::to_json() const {
  return corpus_to_json(*this).dump(1);
}

std::vector<std::size_t> worst_first(const std::vector<ClipEntry>& entries) {
  std::vector<std::size_t> idx(entries.size());
  std::iota(idx.begin(), idx.end(), std::size_t{0});
  std::stable_sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) {
    const ClipEntry &x = entries[a], &y = entries[b];
    if (x.ok != y.ok) return !x.ok;  // failed first
    if (!x.ok) return false;
    return x.summary.npr.total > y.summary.npr.total;
  });
  return idx;
}

namespace {

// Text with every line after the first indented by n more spaces: a value dumped on its own
// (nlohmann's dump(1)) as it is dumped n levels deeper. JSON strings hold no raw newline.
void append_indented(std::string& out, const std::string& text, std::size_t n) {
  std::size_t from = 0;
  for (std::size_t nl; (nl = text.find('\n', from)) != std::string::npos; from = nl + 1) {
    out.append(text, from, nl + 1 - from);
    out.append(n, ' ');
  }
  out.append(text, from, std::string::npos);
}

}  // namespace

std::string corpus_json(const std::vector<ClipEntry>& entries, const CorpusMetrics& totals) {
  // The text nlohmann's dump(1) gives for {tool, format, limbs, corpus, clips: [...]}, put
  // together from each clip's summary text (made in the workers; ClipEntry::summary_text).
  json head;
  head["tool"] = "h3d report";
  head["format"] = 1;
  head["limbs"] = kLimbNames;
  head["corpus"] = corpus_to_json(totals);
  std::string out = head.dump(1);
  out.resize(out.size() - 2);  // the closing "\n}"
  const std::vector<std::size_t> order = worst_first(entries);
  if (order.empty()) return out + ",\n \"clips\": []\n}\n";
  out += ",\n \"clips\": [";
  std::string clip, made;
  for (std::size_t n = 0; n < order.size(); ++n) {
    const ClipEntry& e = entries[order[n]];
    if (e.ok) {
      const std::string& text = e.summary_text.empty() ? (made = summary_json(e.summary)) : e.summary_text;
      clip.assign(text, 0, text.size() - 2);  // the summary's members, without "\n}"
      clip += ",\n \"status\": \"ok\"";
    } else {
      clip = "{\n \"name\": " + json(e.name).dump() + ",\n \"status\": \"failed\",\n \"error\": " +
             json(e.error).dump();
    }
    clip += ",\n \"page\": " + json(e.page).dump();
    if (!e.warnings.empty()) {
      clip += ",\n \"report_warnings\": ";
      append_indented(clip, json(e.warnings).dump(1), 1);
    }
    clip += "\n}";
    out += n == 0 ? "\n  " : ",\n  ";
    append_indented(out, clip, 2);
  }
  return out + "\n ]\n}\n";
}

}  // namespace h3d::validate
