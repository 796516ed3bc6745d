#include "converters/synth.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "converters/skeleton.hpp"
#include "converters/src/quat.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"


namespace fs = std::filesystem;

namespace h3d::converters {

using detail::Q;
using detail::V3;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Rest directions of the synthetic body's bones (Y up, facing +Z, left = +X): standing, arms
// hanging. Chosen by hand for this project; the lengths are the HumanML3D target lengths.
const std::array<std::array<double, 3>, 22> kRestDir = {{
    {0, 0, 0},              // pelvis
    {0.55, -0.83, -0.05},   // left_hip
    {-0.55, -0.83, -0.05},  // right_hip
    {0, 0.98, -0.2},        // spine1
    {0.02, -1, 0.03},       // left_knee
    {-0.02, -1, 0.03},      // right_knee
    {0, 1, 0.05},           // spine2
    {0, -1, -0.06},         // left_ankle
    {0, -1, -0.06},         // right_ankle
    {0, 1, 0.1},            // spine3
    {0.05, -0.45, 0.9},     // left_foot
    {-0.05, -0.45, 0.9},    // right_foot
    {0, 1, 0.15},           // neck
    {1, 0.35, -0.1},        // left_collar
    {-1, 0.35, -0.1},       // right_collar
    {0, 0.9, 0.45},         // head
    {1, -0.15, -0.05},      // left_shoulder
    {-1, -0.15, -0.05},     // right_shoulder
    {0.12, -1, -0.02},      // left_elbow
    {-0.12, -1, -0.02},     // right_elbow
    {0.05, -1, 0.12},       // left_wrist
    {-0.05, -1, 0.12},      // right_wrist
}};

Q axis_angle(double ax, double ay, double az, double deg) {
  const double h = 0.5 * deg * kPi / 180.0;
  return {std::cos(h), ax * std::sin(h), ay * std::sin(h), az * std::sin(h)};
}

Q euler_xyz(const std::array<double, 3>& e) {  // R = Rz Ry Rx
  return detail::qmul(detail::qmul(axis_angle(0, 0, 1, e[2]), axis_angle(0, 1, 0, e[1])),
                      axis_angle(1, 0, 0, e[0]));
}

Q slerp(Q a, Q b, double s) {
  double d = a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z;
  if (d < 0) {
    b = {-b.w, -b.x, -b.y, -b.z};
    d = -d;
  }
  double wa, wb;
  if (d > 0.9995) {
    wa = 1 - s;
    wb = s;
  } else {
    const double th = std::acos(d);
    wa = std::sin((1 - s) * th) / std::sin(th);
    wb = std::sin(s * th) / std::sin(th);
  }
  Q q{wa * a.w + wb * b.w, wa * a.x + wb * b.x, wa * a.y + wb * b.y, wa * a.z + wb * b.z};
  const double n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  return {q.w / n, q.x / n, q.y / n, q.z / n};
}

std::array<V3, 22> rest_offsets() {
  const Skeleton& sk = Skeleton::humanml3d();
  std::array<V3, 22> off{};
  for (std::size_t j = 1; j < 22; ++j) {
    const V3 d{kRestDir[j][0], kRestDir[j][1], kRestDir[j][2]};
    off[j] = (sk.target_lengths[j] / detail::norm(d)) * d;
  }
  return off;
}

// Forward kinematics: the bone ending at joint c turns with its parent's global rotation.
// Every frame is put on the floor (lowest joint at y = lift).
void fk(const std::array<Q, 22>& local, V3 root, double yaw_deg, double* out, double lift = 0) {
  const Skeleton& sk = Skeleton::humanml3d();
  static const std::array<V3, 22> off = rest_offsets();
  std::array<Q, 22> g{};
  std::array<V3, 22> p{};
  g[0] = detail::qmul(axis_angle(0, 1, 0, yaw_deg), local[0]);
  p[0] = root;
  for (std::size_t j = 1; j < 22; ++j) {
    const std::size_t par = static_cast<std::size_t>(sk.parents[j]);
    p[j] = p[par] + detail::qrot(g[par], off[j]);
    g[j] = detail::qmul(g[par], local[j]);
  }
  double min_y = p[0].y;
  for (const V3& v : p) min_y = std::min(min_y, v.y);
  min_y -= lift;
  for (std::size_t j = 0; j < 22; ++j)
    detail::store3(out + 3 * j, V3{p[j].x, p[j].y - min_y, p[j].z});
}

std::array<double, 3> vec3(const nlohmann::json& j, const std::string& name,
                           const std::string& what) {
  if (!j.is_array() || j.size() != 3 || !j[0].is_number() || !j[1].is_number() || !j[2].is_number())
    throw Error(name, what + " must be a list of 3 numbers");
  return {j[0].get<double>(), j[1].get<double>(), j[2].get<double>()};
}

// One caption of a motion file: HumanML3D's `text#tokens#0.0#0.0` with every token a word/POS pair.
corpus::Caption make_caption(const nlohmann::json& text, const nlohmann::json& tokens,
                             const std::string& name, const std::string& where) {
  if (!text.is_string() || !tokens.is_string())
    throw Error(name, where + ": the text and the tokens must be strings");
  const std::string t = text.get<std::string>(), k = tokens.get<std::string>();
  if (t.find_first_of("\r\n") != std::string::npos || k.find_first_of("#\r\n") != std::string::npos)
    throw Error(name, where + ": line breaks (or '#' in the tokens) are not allowed");
  if (t.find_first_not_of(" \t") == std::string::npos)
    throw Error(name, where + ": the text is empty");
  const std::vector<corpus::Caption> c = corpus::parse_captions(t + "#" + k + "#0.0#0.0", name);
  if (c.size() != 1) throw Error(name, where + ": the text is empty");
  if (c[0].tokens.empty()) throw Error(name, where + ": no tokens");
  for (const corpus::Token& tok : c[0].tokens)
    if (tok.word.empty() || tok.pos.empty() || tok.word.find('/') != std::string::npos)
      throw Error(name, where + ": token '" + tok.word + (tok.pos.empty() ? "" : "/" + tok.pos) +
                            "' is not a word/POS pair");
  return c[0];
}

}  // namespace

SynthMotion parse_motion(const std::string& text, const std::string& name) {
  const Skeleton& sk = Skeleton::humanml3d();
  SynthMotion m;
  try {
    const auto j = nlohmann::json::parse(text);
    if (!j.is_object()) throw Error(name, "not a motion file: expected a JSON object");
    m.id = j.at("id").get<std::string>();
    if (m.id.empty() || m.id.find_first_of("/\\ ") != std::string::npos)
      throw Error(name, "id '" + m.id + "' is not a clip id");
    const bool one = j.contains("caption") || j.contains("tokens"), many = j.contains("captions");
    if (one && many)
      throw Error(name, "has both 'caption'/'tokens' and 'captions'; use one of the two forms");
    if (!one && !many)
      throw Error(name, "has no caption: give 'captions' (a list of {text, tokens}) or "
                        "'caption' and 'tokens'");
    if (one) {
      if (!j.contains("caption") || !j.contains("tokens"))
        throw Error(name, "'caption' and 'tokens' go together");
      m.captions.push_back(make_caption(j["caption"], j["tokens"], name, "caption"));
    } else {
      const auto& cs = j["captions"];
      if (!cs.is_array() || cs.empty())
        throw Error(name, "'captions' must be a non-empty list of {\"text\", \"tokens\"}");
      for (std::size_t i = 0; i < cs.size(); ++i) {
        const std::string where = "caption " + std::to_string(i + 1);
        if (!cs[i].is_object() || !cs[i].contains("text") || !cs[i].contains("tokens"))
          throw Error(name, where + ": expected {\"text\": ..., \"tokens\": ...}");
        m.captions.push_back(make_caption(cs[i]["text"], cs[i]["tokens"], name, where));
      }
    }
    m.fps = j.value("fps", 20.0);
    m.duration = j.at("duration").get<double>();
    if (!(m.fps > 0) || !(m.duration > 0)) throw Error(name, "fps and duration must be > 0");
    double last = -1;
    for (const auto& k : j.at("keys")) {
      SynthKey key;
      key.t = k.at("t").get<double>();
      if (!(key.t > last) || key.t > m.duration)
        throw Error(name, "key times must increase and lie within the duration");
      last = key.t;
      if (k.contains("pose")) {
        for (const auto& [joint, rot] : k["pose"].items()) {
          const int idx = sk.find(joint);
          if (idx < 0) throw Error(name, "unknown joint '" + joint + "' (use the HumanML3D names)");
          key.pose.emplace_back(idx, vec3(rot, name, "rotation of " + joint));
        }
      }
      if (k.contains("root")) {
        const auto& r = k["root"];
        if (r.contains("offset")) key.root_offset = vec3(r["offset"], name, "root offset");
        key.root_yaw = r.value("yaw", 0.0);
        key.root_lift = r.value("lift", 0.0);
        if (!std::isfinite(key.root_lift) || key.root_lift < 0 || key.root_lift > 1.5)
          throw Error(name, "root lift must lie in [0, 1.5] m");
      }
      m.keys.push_back(std::move(key));
    }
    if (m.keys.empty() || m.keys.front().t != 0.0)
      throw Error(name, "the first key must be at t = 0");
  } catch (const nlohmann::json::exception& e) {
    throw Error(name, std::string("not a motion file: ") + e.what());
  }
  return m;
}

std::vector<SynthMotion> load_motions(const std::string& dir) {
  std::vector<SynthMotion> out;
  for (const std::string& f : files::find_below(dir, ".json"))
    out.push_back(parse_motion(files::read_text(f), f));
  if (out.empty()) throw Error(dir, "holds no motion files (*.json)");
  return out;
}

std::vector<double> rest_pose() {
  std::array<Q, 22> id;
  id.fill(Q{1, 0, 0, 0});
  std::vector<double> out(66);
  fk(id, V3{0, 1, 0}, 0, out.data());
  return out;
}

std::vector<double> synthesize(const SynthMotion& m, std::size_t& frames) {
  frames = static_cast<std::size_t>(std::llround(m.duration * m.fps)) + 1;
  std::vector<double> out(frames * 66);
  // Per key: a full set of local rotations (joints not named are at rest).
  std::vector<std::array<Q, 22>> key_rot(m.keys.size());
  for (std::size_t k = 0; k < m.keys.size(); ++k) {
    key_rot[k].fill(Q{1, 0, 0, 0});
    for (const auto& [j, e] : m.keys[k].pose)
      key_rot[k][static_cast<std::size_t>(j)] = euler_xyz(e);
  }
  for (std::size_t t = 0; t < frames; ++t) {
    const double time = static_cast<double>(t) / m.fps;
    std::size_t k = 0;
    while (k + 1 < m.keys.size() && m.keys[k + 1].t <= time) ++k;
    const std::size_t k1 = std::min(k + 1, m.keys.size() - 1);
    double s = 0;
    if (k1 != k) {
      s = (time - m.keys[k].t) / (m.keys[k1].t - m.keys[k].t);
      s = s * s * (3 - 2 * s);  // smoothstep easing
    }
    std::array<Q, 22> local;
    for (std::size_t j = 0; j < 22; ++j) local[j] = slerp(key_rot[k][j], key_rot[k1][j], s);
    const auto& a = m.keys[k].root_offset;
    const auto& b = m.keys[k1].root_offset;
    const V3 root{a[0] + s * (b[0] - a[0]), 1.0 + a[1] + s * (b[1] - a[1]),
                  a[2] + s * (b[2] - a[2])};
    const double yaw = m.keys[k].root_yaw + s * (m.keys[k1].root_yaw - m.keys[k].root_yaw);
    const double lift = m.keys[k].root_lift + s * (m.keys[k1].root_lift - m.keys[k].root_lift);
    fk(local, root, yaw, out.data() + t * 66, lift);
  }
  return out;
}

std::vector<std::string> write_synth_corpus(const std::vector<SynthMotion>& motions,
                                            const std::string& dir) {
  std::vector<std::string> ids;
  std::string all;
  for (const SynthMotion& m : motions) {
    std::size_t frames = 0;
    const std::vector<double> pos = synthesize(m, frames);
    const std::vector<float> f(pos.begin(), pos.end());
    npy::save((fs::path(dir) / corpus::kJointDir / (m.id + ".npy")).string(), {frames, 22, 3},
              f.data());
    std::string lines;
    for (const corpus::Caption& c : m.captions) lines += corpus::format_caption(c) + "\n";
    files::write_atomic((fs::path(dir) / corpus::kTextDir / (m.id + ".txt")).string(), lines);
    ids.push_back(m.id);
    all += m.id + "\n";
  }
  files::write_atomic((fs::path(dir) / "all.txt").string(), all);
  return ids;
}

namespace {
// splitmix64: reproducible on every platform.
struct PoseRng {
  std::uint64_t s;
  double uniform(double lo, double hi) {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return lo + (hi - lo) * static_cast<double>(z >> 11) * (1.0 / 9007199254740992.0);
  }
};

// Ranges (deg) of each joint's Euler XYZ rotation in its parent's frame, for the rest pose of
// kRestDir (arms hanging, legs straight): x pitches forward (-) / backward (+), z swings sideways.
struct Range {
  const char* joint;
  double x0, x1, y0, y1, z0, z1;
  int group;  // 0 spine, 1 arm, 2 leg
};
const Range kRanges[] = {
    {"spine1", -10, 40, -30, 30, -20, 20, 0},
    {"spine2", -5, 15, -10, 10, -10, 10, 0},
    {"spine3", -5, 15, -10, 10, -10, 10, 0},
    {"neck", -30, 40, -50, 50, -20, 20, 0},
    {"left_collar", -10, 10, -15, 15, -5, 20, 0},
    {"right_collar", -10, 10, -15, 15, -20, 5, 0},
    {"left_shoulder", -180, 50, -90, 60, -20, 170, 1},
    {"right_shoulder", -180, 50, -60, 90, -170, 20, 1},
    {"left_elbow", -145, 0, -90, 90, -10, 10, 1},
    {"right_elbow", -145, 0, -90, 90, -10, 10, 1},
    {"left_wrist", -40, 40, -60, 60, -40, 40, 1},
    {"right_wrist", -40, 40, -60, 60, -40, 40, 1},
    {"left_hip", -110, 30, -40, 40, -15, 45, 2},
    {"right_hip", -110, 30, -40, 40, -45, 15, 2},
    {"left_knee", 0, 140, -5, 5, -5, 5, 2},
    {"right_knee", 0, 140, -5, 5, -5, 5, 2},
    {"left_ankle", -40, 30, -15, 15, -15, 15, 2},
    {"right_ankle", -40, 30, -15, 15, -15, 15, 2},
};
}  // namespace

std::vector<double> random_poses(std::size_t n, std::uint64_t seed, const RandomPoseOptions& opt) {
  const Skeleton& sk = Skeleton::humanml3d();
  PoseRng rng{seed};
  std::vector<double> out(n * 66);
  for (std::size_t i = 0; i < n; ++i) {
    std::array<Q, 22> local;
    local.fill(Q{1, 0, 0, 0});
    // Each pose draws how far from the rest pose its groups may go (0.25..1 of the full range), so
    // that the poses cover the whole range but gather near the everyday ones.
    const double g[3] = {rng.uniform(0.25, 1.0), rng.uniform(0.25, 1.0), rng.uniform(0.25, 1.0)};
    for (const Range& r : kRanges) {
      const double k = g[r.group] * (r.group == 0 ? opt.spine : r.group == 1 ? opt.arm : opt.leg);
      const std::array<double, 3> e{k * rng.uniform(r.x0, r.x1), k * rng.uniform(r.y0, r.y1),
                                    k * rng.uniform(r.z0, r.z1)};
      local[static_cast<std::size_t>(sk.find(r.joint))] = euler_xyz(e);
    }
    local[0] = euler_xyz({rng.uniform(-opt.body_tilt, opt.body_tilt), 0,
                          rng.uniform(-opt.body_tilt, opt.body_tilt)});
    fk(local, V3{0, 1, 0}, rng.uniform(-opt.body_yaw, opt.body_yaw), out.data() + i * 66);
  }
  return out;
}

std::string default_motion_dir() {
  return (fs::path(files::data_dir()) / "motions").string();
}

}  // namespace h3d::converters
