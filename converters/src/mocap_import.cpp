// import_motion: joint map resolution, units, up axis, reference pose, resampling to 20 fps.

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "converters/mocap.hpp"
#include "converters/skeleton.hpp"
#include "converters/src/quat.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"

namespace fs = std::filesystem;

namespace h3d::converters {

using detail::V3;

namespace {

constexpr std::size_t kJ = 22;
// HumanML3D's mean leg length (hip -> knee -> ankle), m: the yardstick of the units guess.
constexpr double kLegLength = 0.5 * (0.3936232 + 0.4324330 + 0.3901882 + 0.4256434);

struct Unit {
  const char* name;
  double metres;
};
constexpr Unit kUnits[] = {{"m", 1.0},     {"cm", 0.01},   {"mm", 0.001},
                           {"in", 0.0254}, {"ft", 0.3048}, {"cmu", 0.0254 / 0.45}};

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

// A map term bound to node indices.
struct Bound {
  JointMapTerm::Kind kind = JointMapTerm::Kind::kNode;
  int a = -1, b = -1;
  double w = 0;
  std::vector<int> path;  // kAlong: nodes from a to b
};

V3 node_pos(const std::vector<double>& pos, int i) {
  const std::size_t k = 3 * static_cast<std::size_t>(i);
  return {pos[k], pos[k + 1], pos[k + 2]};
}

V3 eval(const Bound& t, const std::vector<double>& pos) {
  switch (t.kind) {
    case JointMapTerm::Kind::kNode:
      return node_pos(pos, t.a);
    case JointMapTerm::Kind::kMix:
      return (1 - t.w) * node_pos(pos, t.a) + t.w * node_pos(pos, t.b);
    default: {
      double total = 0;
      for (std::size_t k = 1; k < t.path.size(); ++k)
        total += detail::norm(node_pos(pos, t.path[k]) - node_pos(pos, t.path[k - 1]));
      double s = t.w * total;
      for (std::size_t k = 1; k < t.path.size(); ++k) {
        const V3 p0 = node_pos(pos, t.path[k - 1]), p1 = node_pos(pos, t.path[k]);
        const double len = detail::norm(p1 - p0);
        if (s <= len || k + 1 == t.path.size())
          return len > 0 ? p0 + (std::min(s, len) / len) * (p1 - p0) : p0;
        s -= len;
      }
      return node_pos(pos, t.path.front());
    }
  }
}

std::vector<int> tree_path(const SourceAnimation& anim, int a, int b) {
  std::vector<int> up_a, up_b;
  for (int i = a; i >= 0; i = anim.nodes[static_cast<std::size_t>(i)].parent) up_a.push_back(i);
  for (int i = b; i >= 0; i = anim.nodes[static_cast<std::size_t>(i)].parent) up_b.push_back(i);
  // Strip the common ancestors but the lowest.
  while (up_a.size() >= 2 && up_b.size() >= 2 && up_a[up_a.size() - 2] == up_b[up_b.size() - 2]) {
    up_a.pop_back();
    up_b.pop_back();
  }
  if (up_a.empty() || up_b.empty() || up_a.back() != up_b.back()) return {};
  std::vector<int> path(up_a.begin(), up_a.end());
  for (std::size_t k = up_b.size() - 1; k-- > 0;) path.push_back(up_b[k]);
  return path;
}

struct Fit {
  bool ok = false;
  std::array<Bound, kJ> bound;
  std::array<std::string, kJ> used;
  int score = 0;
  std::size_t resolved = 0;
  std::string failure;  // the first joint that could not be placed, and why
};

Fit fit_map(const JointMap& m, const SourceAnimation& anim, const std::vector<double>& probe,
            double body_size) {
  const Skeleton& sk = Skeleton::humanml3d();
  Fit f;
  std::array<V3, kJ> placed{};
  for (std::size_t j = 0; j < kJ; ++j) {
    std::string why;
    bool done = false;
    const auto& alts = m.rules[j];
    for (std::size_t k = 0; k < alts.size() && !done; ++k) {
      const JointMapTerm& t = alts[k];
      Bound b;
      b.kind = t.kind;
      b.w = t.w;
      auto bind = [&](const std::string& n, int& idx) {
        idx = anim.find(n);
        if (idx == -1) why += (why.empty() ? "" : "; ") + std::string("no node '") + n + "'";
        if (idx == -2)
          why += (why.empty() ? "" : "; ") + std::string("several nodes match '") + n + "'";
        return idx >= 0;
      };
      if (!bind(t.a, b.a)) continue;
      if (t.kind != JointMapTerm::Kind::kNode && !bind(t.b, b.b)) continue;
      if (t.kind == JointMapTerm::Kind::kAlong) {
        b.path = tree_path(anim, b.a, b.b);
        if (b.path.size() < 2) {
          why += (why.empty() ? "" : "; ") + ("'" + t.str() + "': the two nodes are not connected");
          continue;
        }
      }
      const V3 p = eval(b, probe);
      if (j > 0) {
        const std::size_t par = static_cast<std::size_t>(sk.parents[j]);
        if (detail::norm(p - placed[par]) <= 1e-3 * body_size) {
          why += (why.empty() ? "" : "; ") +
                 ("'" + t.str() + "' is where " + sk.names[par] + " is (a zero-length bone)");
          continue;
        }
      }
      placed[j] = p;
      f.bound[j] = std::move(b);
      f.used[j] = t.str();
      f.score += static_cast<int>(alts.size() - k);
      done = true;
    }
    if (!done) {
      f.failure = sk.names[j] + " (" + why + ")";
      return f;
    }
    ++f.resolved;
  }
  f.ok = true;
  return f;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

double leg_length(const double* J) {
  auto d = [&](int a, int b) {
    return detail::norm(detail::load3(J + 3 * a) - detail::load3(J + 3 * b));
  };
  return 0.5 * (d(1, 4) + d(4, 7) + d(2, 5) + d(5, 8));
}

}  // namespace

double parse_units(const std::string& s) {
  for (const Unit& u : kUnits)
    if (s == u.name) return u.metres;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (!s.empty() && *end == '\0' && std::isfinite(v) && v > 0) return v;
  throw Error("unknown units '" + s +
              "' (expected m, cm, mm, in, ft, cmu or a positive number of metres per unit)");
}

bool ImportOptions::IsValid(std::string* why) const {
  auto bad = [why](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (maps.empty()) return bad("no joint map");
  if (!(units >= 0) || !std::isfinite(units)) return bad("units must be positive");
  if (up != 0 && up != 'y' && up != 'z') return bad("the up axis must be y or z");
  if (!(fps > 0) || !std::isfinite(fps) || fps > 10000) return bad("fps must be positive");
  return true;
}

std::string ImportReport::mapping() const {
  const Skeleton& sk = Skeleton::humanml3d();
  std::string s;
  for (std::size_t j = 0; j < kJ; ++j) s += (j ? ", " : "") + sk.names[j] + "=" + matched[j];
  return s;
}

ImportedMotion import_motion(const SourceAnimation& anim, const ImportOptions& opt,
                             const std::string& name, const BvhInfo* bvh) {
  std::string why;
  if (!opt.IsValid(&why)) throw Error(name, "invalid import options: " + why);
  if (anim.nodes.empty()) throw Error(name, "the scene has no nodes");
  ImportedMotion out;
  ImportReport& rep = out.report;
  rep.warnings = anim.warnings;
  rep.source_fps = anim.frame_rate;

  // 1. The joint map, on the first frame.
  std::vector<double> pos;
  anim.positions(anim.start, pos);
  V3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (std::size_t i = 0; i < anim.nodes.size(); ++i) {
    if (anim.nodes[i].helper) continue;
    const V3 p = node_pos(pos, static_cast<int>(i));
    lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
    hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
  }
  const double body = detail::norm(hi - lo);
  if (!(body > 0) || !std::isfinite(body))
    throw Error(name,
                "the skeleton has no extent (all nodes at one point) or non-finite positions");
  Fit fit;
  const JointMap* chosen = nullptr;
  if (!opt.auto_select) {
    chosen = &opt.maps.front();
    fit = fit_map(*chosen, anim, pos, body);
    if (!fit.ok) throw Error(name, "joint map '" + chosen->name + "' cannot place " + fit.failure);
  } else {
    Fit best_partial;
    const JointMap* partial_map = nullptr;
    for (const JointMap& m : opt.maps) {
      bool has_required = true;
      for (const std::string& r : m.required) has_required = has_required && anim.find(r) >= 0;
      Fit f = fit_map(m, anim, pos, body);
      if (f.ok && has_required && (!chosen || f.score > fit.score)) {
        chosen = &m;
        fit = f;
      }
      if (!f.ok && (!partial_map || f.resolved > best_partial.resolved)) {
        partial_map = &m;
        best_partial = f;
      }
    }
    if (!chosen) {
      std::string nodes;
      std::size_t listed = 0;
      for (const SourceNode& n : anim.nodes)
        if (!n.helper && n.name.rfind("EndSite_", 0) != 0 && listed++ < 16)
          nodes += (nodes.empty() ? "" : ", ") + n.name;
      throw Error(name, "no built-in joint map fits this skeleton (nodes: " + nodes +
                            (listed > 16 ? ", ..." : "") + ")" +
                            (partial_map ? "; the closest, '" + partial_map->name +
                                               "', cannot place " + best_partial.failure
                                         : std::string()) +
                            "; write a joint map file and pass --map FILE");
    }
  }
  rep.map = chosen->name;
  rep.matched = fit.used;
  if (opt.auto_select)
    rep.notes.push_back("joint map auto: '" + chosen->name + "' (" + rep.mapping() + ")");

  const double src_fps = anim.frame_rate;
  auto grid = [&](double t0) {
    std::vector<double> times;
    const double span = std::max(0.0, anim.end - t0);
    if (opt.decimate) {
      if (!(src_fps > 0))
        throw Error(name, "decimation needs a source frame rate, and this animation has none");
      const double step = std::floor(src_fps / opt.fps + 1e-9);
      if (step < 1)
        throw Error(name, "decimation keeps every int(" + fmt("%g", src_fps) + " / " +
                              fmt("%g", opt.fps) + ")-th frame, which is 0: the source rate is " +
                              "below the output rate (resample by interpolation instead)");
      const auto n = static_cast<std::size_t>(std::floor(span * src_fps / step + 1e-6));
      for (std::size_t k = 0; k <= n; ++k)
        times.push_back(t0 + static_cast<double>(k) * step / src_fps);
    } else {
      const auto n = static_cast<std::size_t>(std::floor(span * opt.fps + 1e-6));
      for (std::size_t k = 0; k <= n; ++k) times.push_back(t0 + static_cast<double>(k) / opt.fps);
    }
    return times;
  };
  auto sample = [&](const std::vector<double>& times, std::vector<double>& J) {
    J.resize(times.size() * kJ * 3);
    for (std::size_t f = 0; f < times.size(); ++f) {
      anim.positions(times[f], pos);
      for (std::size_t j = 0; j < kJ; ++j)
        detail::store3(&J[(f * kJ + j) * 3], eval(fit.bound[j], pos));
    }
  };

  std::vector<double> times = grid(anim.start), J;
  sample(times, J);
  for (double v : J)
    if (!std::isfinite(v)) throw Error(name, "the animation gives NaN or infinite positions");

  // 2. Units, from the median leg length.
  std::vector<double> legs;
  for (std::size_t f = 0; f < times.size(); ++f) legs.push_back(leg_length(&J[f * kJ * 3]));
  const double leg = median(legs);
  if (!(leg > 0)) throw Error(name, "the mapped legs have zero length");
  if (opt.units > 0) {
    rep.units = opt.units;
    rep.units_name = fmt("%g m", opt.units);
    const double m = leg * opt.units;
    if (m < 0.4 || m > 1.4)
      rep.warnings.push_back("with the given units the legs are " + fmt("%.3g", m) +
                             " m long (hip to ankle): are the units right?");
  } else {
    const Unit* best = nullptr;
    double best_err = INFINITY;
    for (const Unit& u : kUnits) {
      const double e = std::fabs(std::log(leg * u.metres / kLegLength));
      if (e < best_err) {
        best_err = e;
        best = &u;
      }
    }
    const double ratio = leg * best->metres / kLegLength;
    if (ratio >= 0.55 && ratio <= 1.6) {
      rep.units = best->metres;
      rep.units_name = best->name;
      rep.notes.push_back(std::string("units guessed: ") + best->name + " (legs " +
                          fmt("%.3g", leg * best->metres) + " m)");
    } else {
      rep.units = kLegLength / leg;
      rep.units_name = "fitted";
      rep.warnings.push_back("units not recognised (legs " + fmt("%.4g", leg) +
                             " file units long): scaled to HumanML3D's leg length, " +
                             fmt("%.6g", rep.units) + " m per unit; pass --units to set them");
    }
  }

  // 3. Up axis, from the feet-to-head direction.
  char up = opt.up;
  {
    std::vector<double> cx, cy, cz;
    for (std::size_t f = 0; f < times.size(); ++f) {
      const double* p = &J[f * kJ * 3];
      const V3 v =
          detail::load3(p + 3 * 15) - 0.5 * (detail::load3(p + 3 * 7) + detail::load3(p + 3 * 8));
      cx.push_back(v.x);
      cy.push_back(v.y);
      cz.push_back(v.z);
    }
    const double mx = median(cx), my = median(cy), mz = median(cz);
    if (up == 0) {
      up = std::fabs(mz) > std::fabs(my) ? 'z' : 'y';
      if (up == 'z') rep.notes.push_back("up axis guessed: Z (turned to Y up)");
      if (std::fabs(mx) > std::max(std::fabs(my), std::fabs(mz)))
        rep.warnings.push_back("the body's feet-to-head direction is along X: up axis taken as " +
                               std::string(1, static_cast<char>(up - 32)));
    }
    const double along = up == 'z' ? mz : my;
    if (along < 0)
      rep.warnings.push_back(
          "the head is below the feet in most frames: upside down, or the wrong "
          "up axis?");
  }
  rep.up = up;
  auto to_metres_y_up = [&](std::vector<double>& P) {
    for (std::size_t k = 0; k < P.size(); k += 3) {
      const double x = P[k] * rep.units, y = P[k + 1] * rep.units, z = P[k + 2] * rep.units;
      if (up == 'z') {  // the reference's Z-up -> Y-up: swap Y and Z, then negate X
        P[k] = -x;
        P[k + 1] = z;
        P[k + 2] = y;
      } else {
        P[k] = x;
        P[k + 1] = y;
        P[k + 2] = z;
      }
    }
  };

  // 4. An added reference pose in frame 0.
  const bool enough = src_fps > 0 && anim.end - anim.start >= 2.0 / src_fps - 1e-9;
  bool drop = false;
  if (opt.first_frame == ImportOptions::FirstFrame::kDrop) {
    drop = src_fps > 0 && anim.end - anim.start >= 1.0 / src_fps - 1e-9;
    if (!drop) rep.warnings.push_back("frame 0 not dropped: the animation has one frame");
  } else if (opt.first_frame == ImportOptions::FirstFrame::kAuto && enough &&
             (bvh == nullptr || bvh->integral_first_frame)) {
    const std::vector<double> t3{anim.start, anim.start + 1 / src_fps, anim.start + 2 / src_fps};
    std::vector<double> P;
    sample(t3, P);
    to_metres_y_up(P);
    double d01 = 0, d12 = 0;
    for (std::size_t j = 0; j < kJ; ++j) {
      d01 += detail::norm(detail::load3(&P[(kJ + j) * 3]) - detail::load3(&P[j * 3])) / kJ;
      d12 +=
          detail::norm(detail::load3(&P[(2 * kJ + j) * 3]) - detail::load3(&P[(kJ + j) * 3])) / kJ;
    }
    const double min_jump = bvh ? 0.05 : 0.10, factor = bvh ? 8.0 : 15.0;
    if (d01 > min_jump && d01 > factor * std::max(d12, 1e-4)) {
      drop = true;
      rep.notes.push_back("frame 0 dropped: an added reference pose (joints " + fmt("%.2g", d01) +
                          " m from frame 1's on average, then " + fmt("%.2g", d12) +
                          " m per frame); --first-frame keep keeps it");
    }
  }
  double t0 = anim.start;
  if (drop) {
    t0 += 1 / src_fps;
    rep.dropped_first = true;
    times = grid(t0);
    sample(times, J);
  }
  rep.source_frames =
      src_fps > 0 ? static_cast<std::size_t>(std::llround((anim.end - t0) * src_fps)) + 1 : 0;
  if (opt.decimate && src_fps > 0 &&
      std::fabs(src_fps / opt.fps - std::round(src_fps / opt.fps)) > 1e-6)
    rep.warnings.push_back("decimation of " + fmt("%g", src_fps) + " fps keeps every " +
                           fmt("%g", std::floor(src_fps / opt.fps + 1e-9)) +
                           "-th frame (the reference's rule): the clip plays " +
                           fmt("%.3g", src_fps / (opt.fps * std::floor(src_fps / opt.fps + 1e-9))) +
                           "x slower at " + fmt("%g", opt.fps) + " fps");
  to_metres_y_up(J);
  out.frames = times.size();
  out.joints = std::move(J);

  // 5. Left and right: the toes should point the way the hips and shoulders face.
  {
    std::size_t backwards = 0;
    for (std::size_t f = 0; f < out.frames; ++f) {
      const double* p = &out.joints[f * kJ * 3];
      auto P = [&](int j) { return detail::load3(p + 3 * j); };
      const V3 across = (P(1) - P(2)) + (P(16) - P(17));
      const V3 fwd = detail::cross(across, V3{0, 1, 0});
      const V3 toes = (P(10) - P(7)) + (P(11) - P(8));
      if (fwd.x * toes.x + fwd.z * toes.z < 0) ++backwards;
    }
    if (out.frames > 0 && backwards * 10 > out.frames * 7)
      rep.warnings.push_back("the toes point backwards relative to the hips and shoulders in " +
                             std::to_string(backwards) + " of " + std::to_string(out.frames) +
                             " frames: are left and right swapped in the joint map?");
  }
  return out;
}

ImportedMotion import_motion(const std::string& path, const ImportOptions& opt) {
  std::string ext = fs::path(path).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  BvhInfo info;
  const bool is_bvh = ext == ".bvh";
  if (is_bvh) info = inspect_bvh(files::read_text(path), path);
  const SourceAnimation anim = SourceAnimation::load(path);
  return import_motion(anim, opt, path, is_bvh ? &info : nullptr);
}

}  // namespace h3d::converters
