#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

#include "converters/skeleton.hpp"
#include "formats/error.hpp"
#include "mapper/kinematics.hpp"
#include "validate/plot.hpp"
#include "validate/report_figures.hpp"
#include "validate/src/canvas.hpp"

namespace h3d::validate {
namespace {

using draw::Canvas;
using draw::Point;
using draw::Rgb;

const Rgb kInk{40, 40, 40};
const char* const kLimbLabels[4] = {"left arm", "right arm", "left leg", "right leg"};

std::string fmt(const char* f, double v) {
  char b[48];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::vector<double> frame_axis(std::size_t T) {
  std::vector<double> x(T);
  for (std::size_t t = 0; t < T; ++t) x[t] = static_cast<double>(t);
  return x;
}

// "Nice" step for about `target` ticks over `range`.
double nice_step(double range, int target) {
  const double raw = range / std::max(1, target);
  const double p = std::pow(10.0, std::floor(std::log10(std::max(raw, 1e-12))));
  for (double k : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (k * p >= raw) return k * p;
  return 10 * p;
}

// --- Heatmap ---------------------------------------------------------------------------------

void heat_panel(Canvas& img, int x0, int y0, int pw, int row_h, const std::string& title,
                const std::vector<std::array<double, 4>>& v, const char* unit, std::size_t worst) {
  const std::size_t T = v.size();
  double vmax = 0;
  for (const auto& r : v)
    for (double e : r)
      if (std::isfinite(e)) vmax = std::max(vmax, e);
  if (!(vmax > 0)) vmax = 1;
  std::vector<std::uint8_t> grey(static_cast<std::size_t>(4 * row_h * pw));
  for (int x = 0; x < pw; ++x) {
    const std::size_t t =
        std::min(T - 1, static_cast<std::size_t>(x) * T / static_cast<std::size_t>(pw));
    for (int k = 0; k < 4; ++k) {
      const double e = v[t][static_cast<std::size_t>(k)];
      const int g = std::isfinite(e)
                        ? static_cast<int>(std::lround(255 * std::clamp(e / vmax, 0.0, 1.0)))
                        : 0;
      for (int y = 0; y < row_h; ++y)
        grey[static_cast<std::size_t>((k * row_h + y) * pw + x)] = static_cast<std::uint8_t>(g);
    }
  }
  img.paste(*draw::viridis(grey.data(), pw, 4 * row_h), Point(x0, y0));
  img.text(title, Point(x0, y0 - 10), 0.55, kInk, 1, true);
  for (int k = 0; k < 4; ++k)
    img.text(kLimbLabels[k], Point(8, y0 + k * row_h + row_h / 2 + 5), 0.45, kInk, 1, true);
  img.rectangle(Point(x0, y0), Point(x0 + pw - 1, y0 + 4 * row_h - 1), kInk, 1);
  // Frame ticks.
  const double step = nice_step(static_cast<double>(T), 10);
  for (double f = 0; f < static_cast<double>(T); f += step) {
    const int x = x0 + static_cast<int>(std::lround(f * pw / static_cast<double>(T)));
    img.line(Point(x, y0 + 4 * row_h), Point(x, y0 + 4 * row_h + 5), kInk, 1, false);
    img.text(fmt("%.0f", f), Point(x - 8, y0 + 4 * row_h + 18), 0.38, kInk, 1, true);
  }
  // The worst frame.
  const int wx = x0 + static_cast<int>(std::lround((static_cast<double>(worst) + 0.5) * pw /
                                                   static_cast<double>(T)));
  img.fill_convex({{wx, y0 - 2}, {wx - 5, y0 - 9}, {wx + 5, y0 - 9}}, Rgb{220, 40, 40}, true);
  // Colour bar.
  const int bx = x0 + pw + 20, bw = 16, bh = 4 * row_h;
  std::vector<std::uint8_t> ramp(static_cast<std::size_t>(bh));
  for (int y = 0; y < bh; ++y)
    ramp[static_cast<std::size_t>(y)] =
        static_cast<std::uint8_t>(255 - y * 255 / std::max(1, bh - 1));
  img.paste(*draw::viridis(ramp.data(), 1, bh)->resized(bw, bh, draw::Interp::kNearest),
            Point(bx, y0));
  img.rectangle(Point(bx, y0), Point(bx + bw - 1, y0 + bh - 1), kInk, 1);
  for (int i = 0; i <= 2; ++i) {
    const double val = vmax * (2 - i) / 2.0;
    img.text(fmt(vmax < 10 ? "%.3g" : "%.1f", val) + (i == 0 ? std::string(" ") + unit : ""),
             Point(bx + bw + 5, y0 + i * bh / 2 + 5), 0.38, kInk, 1, true);
  }
}

// --- Stick figures ------------------------------------------------------------------------------

constexpr int kPanelW = 230, kPanelH = 280, kLabelW = 150;

struct View {
  double cx, cy, scale;  // world point (cx, cy) at the panel centre; px per metre
  Point at(int ox, int oy, double u, double v) const {
    return {ox + kPanelW / 2 + static_cast<int>(std::lround((u - cx) * scale)),
            oy + kPanelH / 2 - static_cast<int>(std::lround((v - cy) * scale))};
  }
};

Rgb side_colour(const std::string& name, bool light) {
  const bool left = !name.empty() && (name[0] == 'L' || name[0] == 'l');
  const bool right = !name.empty() && (name[0] == 'R' || name[0] == 'r');
  if (left) return light ? Rgb{170, 205, 235} : Rgb{30, 100, 180};
  if (right) return light ? Rgb{240, 180, 175} : Rgb{200, 40, 40};
  return light ? Rgb{210, 210, 210} : Rgb{60, 60, 60};
}

// The human joints of frame t turned about the vertical to face the viewer, root at the origin
// (horizontally): x = the person's left, y = up, z = forward.
std::vector<Eigen::Vector3d> facing_joints(const ClipInput& clip, std::size_t t) {
  std::vector<Eigen::Vector3d> J(22);
  for (std::size_t j = 0; j < 22; ++j)
    J[j] = Eigen::Map<const Eigen::Vector3d>(clip.joints.data() + (t * 22 + j) * 3);
  const Eigen::Vector3d across = (J[1] - J[2]) + (J[16] - J[17]);
  // forward = across x up = (-across.z, 0, across.x); turn it onto +z.
  const double fx = -across.z(), fz = across.x();
  const double ang = std::hypot(fx, fz) > 1e-9 ? std::atan2(fx, fz) : 0.0;
  const double c = std::cos(-ang), s = std::sin(-ang);
  const Eigen::Vector3d root = J[0];
  for (auto& p : J) {
    const double x = p.x() - root.x(), z = p.z() - root.z();
    p = {c * x + s * z, p.y(), -s * x + c * z};
  }
  return J;
}

struct StickContext {
  const ClipInput& clip;
  const ClipMetrics& m;
  const mapper::RobotModel& model;
  SelfCollision collision;
  View human_front{0, 0, 1}, human_side{0, 0, 1};
  View robot{0, -0.02, 1};
  bool human = false;
  StickContext(const ClipInput& c, const ClipMetrics& mm, const mapper::RobotModel& mo)
      : clip(c), m(mm), model(mo), collision(mo, 0.001) {
    human = c.joints.size() == c.frames * 66 && c.frames > 0;
    if (human) {
      double ymin = 1e9, ymax = -1e9, hx = 0.3, hz = 0.3;
      for (std::size_t t = 0; t < c.frames; ++t)
        for (const auto& p : facing_joints(c, t)) {
          ymin = std::min(ymin, p.y()), ymax = std::max(ymax, p.y());
          hx = std::max(hx, std::fabs(p.x())), hz = std::max(hz, std::fabs(p.z()));
        }
      const double h = std::max(0.5, ymax - ymin) + 0.1;
      const double sc = std::min((kPanelH - 30) / h, (kPanelW - 20) / (2 * std::max(hx, hz) + 0.1));
      human_front = {0, (ymin + ymax) / 2, sc};
      human_side = human_front;
    }
    robot.scale = (kPanelH - 30) / 0.74;
  }
};

void draw_human(Canvas& img, int ox, int oy, const std::vector<Eigen::Vector3d>& J, bool side,
                const View& v) {
  const converters::Skeleton& sk = converters::Skeleton::humanml3d();
  auto P = [&](std::size_t j) {
    return side ? v.at(ox, oy, J[j].z(), J[j].y()) : v.at(ox, oy, J[j].x(), J[j].y());
  };
  // Floor line at the lowest joint.
  double ymin = 1e9;
  for (const auto& p : J) ymin = std::min(ymin, p.y());
  const int fy = v.at(ox, oy, 0, ymin).y + 3;
  img.line(Point(ox + 10, fy), Point(ox + kPanelW - 10, fy), Rgb{200, 200, 200}, 1, false);
  // Far side first (side view: the left side is the far one from a viewer on the right).
  std::vector<std::size_t> order;
  for (std::size_t j = 1; j < 22; ++j) order.push_back(j);
  if (side)
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      return (sk.names[a].rfind("left", 0) == 0) > (sk.names[b].rfind("left", 0) == 0);
    });
  for (std::size_t j : order) {
    const std::size_t p = static_cast<std::size_t>(sk.parents[j]);
    const std::string& n = sk.names[j];
    const Rgb c = n.rfind("left", 0) == 0    ? Rgb{30, 100, 180}
                  : n.rfind("right", 0) == 0 ? Rgb{200, 40, 40}
                                             : Rgb{60, 60, 60};
    img.line(P(p), P(j), c, 3, true);
  }
  for (std::size_t j = 0; j < 22; ++j) img.circle(P(j), 3, kInk, draw::kFilled, true);
  img.circle(P(15), 9, Rgb{60, 60, 60}, 2, true);
}

void draw_robot(Canvas& img, int ox, int oy, const StickContext& ctx,
                const mapper::FkData<double>& fk, const std::set<int>& hot, bool side) {
  const mapper::RobotModel& model = ctx.model;
  const View& v = ctx.robot;
  auto P = [&](const Eigen::Vector3d& p) {
    return side ? v.at(ox, oy, p.x(), p.z()) : v.at(ox, oy, p.y(), p.z());
  };
  // Capsules, shaded, blended over the panel; far side first.
  const std::unique_ptr<Canvas> over = img.clone();
  std::vector<std::size_t> caps(ctx.collision.capsules().size());
  for (std::size_t i = 0; i < caps.size(); ++i) caps[i] = i;
  auto depth = [&](std::size_t i) {
    const Capsule& c = ctx.collision.capsules()[i];
    const auto& X = fk.X_BL[static_cast<std::size_t>(c.link)];
    const Eigen::Vector3d mid = X.R * ((c.a + c.b) / 2) + X.p;
    return side ? mid.y() : -mid.x();  // larger = farther from the viewer
  };
  std::stable_sort(caps.begin(), caps.end(),
                   [&](std::size_t a, std::size_t b) { return depth(a) > depth(b); });
  for (std::size_t i : caps) {
    const Capsule& c = ctx.collision.capsules()[i];
    const auto& X = fk.X_BL[static_cast<std::size_t>(c.link)];
    const Point a = P(X.R * c.a + X.p), b = P(X.R * c.b + X.p);
    const int r = std::max(1, static_cast<int>(std::lround(c.radius * v.scale)));
    const std::string& name = model.links()[static_cast<std::size_t>(c.link)].name;
    const Rgb col = hot.count(c.link) ? Rgb{255, 90, 90} : side_colour(name, true);
    over->line(a, b, col, 2 * r, true);
    over->circle(a, r, col, draw::kFilled, true);
    over->circle(b, r, col, draw::kFilled, true);
  }
  img.blend(*over, 0.7, 0.3);
  // Links: joint to joint; the base link's children (shoulders, hips, neck) by way of its
  // vertical axis, so that the torso reads as a spine with a shoulder and a hip bar.
  const int base = model.base_link();
  for (const mapper::Joint& j : model.joints()) {
    if (j.parent < 0 || j.child < 0) continue;
    const Eigen::Vector3d a = fk.X_BL[static_cast<std::size_t>(j.parent)].p;
    const Eigen::Vector3d b = fk.X_BL[static_cast<std::size_t>(j.child)].p;
    if ((a - b).norm() < 1e-6) continue;
    const Rgb col = side_colour(model.links()[static_cast<std::size_t>(j.child)].name, false);
    if (j.parent == base) {
      const Eigen::Vector3d knee(a.x(), a.y(), b.z());
      img.line(P(a), P(knee), side_colour("", false), 2, true);
      img.line(P(knee), P(b), col, 2, true);
    } else {
      img.line(P(a), P(b), col, 2, true);
    }
  }
  // End points of the limbs (hand point, sole).
  for (std::size_t k = 0; k < model.limb_links().size(); ++k) {
    const auto& X = fk.X_BL[static_cast<std::size_t>(model.limb_links()[k])];
    const Eigen::Vector3d e = X.R * model.map().limbs[k].offset + X.p;
    img.line(P(X.p), P(e), kInk, 1, true);
    img.circle(P(e), 4, k < 2 ? Rgb{0, 140, 0} : Rgb{160, 100, 0}, draw::kFilled, true);
  }
}

// One row: label, human front, human side, robot front, robot side.
std::unique_ptr<Canvas> stick_row(const StickContext& ctx, std::size_t t,
                                  mapper::FkData<double>& fk) {
  std::unique_ptr<Canvas> canvas =
      draw::make_canvas(kLabelW + 4 * kPanelW, kPanelH, {255, 255, 255});
  Canvas& row = *canvas;
  const ClipMetrics& m = ctx.m;
  row.text("frame " + std::to_string(t), Point(8, 30), 0.6, kInk, 1, true);
  row.text(fmt("t = %.2f s", static_cast<double>(t) / ctx.clip.fps), Point(8, 55), 0.45, kInk, 1,
           true);
  row.text(fmt("NPR %.3g", m.npr[t].total), Point(8, 80), 0.45, kInk, 1, true);
  std::set<int> hot;
  if (t < m.contact_pairs.size())
    for (int i : m.contact_pairs[t]) {
      const ContactPair& p = m.summary.collision.pairs[static_cast<std::size_t>(i)];
      hot.insert(p.link_a), hot.insert(p.link_b);
    }
  if (!hot.empty())
    row.text(std::to_string(m.contacts[t]) + " contact(s)", Point(8, 105), 0.45, Rgb{200, 30, 30},
             1, true);
  const char* titles[4] = {"human, front", "human, side", "robot, front", "robot, side"};
  for (int p = 0; p < 4; ++p) {
    const int ox = kLabelW + p * kPanelW;
    row.rectangle(Point(ox + 2, 2), Point(ox + kPanelW - 3, kPanelH - 3), Rgb{225, 225, 225}, 1);
    row.text(titles[p], Point(ox + 8, 18), 0.42, kInk, 1, true);
  }
  if (ctx.human) {
    const auto J = facing_joints(ctx.clip, t);
    draw_human(row, kLabelW, 0, J, false, ctx.human_front);
    draw_human(row, kLabelW + kPanelW, 0, J, true, ctx.human_side);
  } else {
    for (int p = 0; p < 2; ++p)
      row.text("no human joints", Point(kLabelW + p * kPanelW + 50, kPanelH / 2), 0.45,
               Rgb{150, 150, 150}, 1, true);
  }
  mapper::forward_kinematics(ctx.model, m.angles.data() + t * m.dof, fk);
  draw_robot(row, kLabelW + 2 * kPanelW, 0, ctx, fk, hot, false);
  draw_robot(row, kLabelW + 3 * kPanelW, 0, ctx, fk, hot, true);
  return canvas;
}

// --- GIF -----------------------------------------------------------------------------------

class BitWriter {
 public:
  explicit BitWriter(std::string& out) : out_(out) {}
  void put(unsigned code, int bits) {
    acc_ |= static_cast<std::uint32_t>(code) << n_;
    n_ += bits;
    while (n_ >= 8) {
      byte(static_cast<std::uint8_t>(acc_ & 0xff));
      acc_ >>= 8;
      n_ -= 8;
    }
  }
  void finish() {
    if (n_ > 0) byte(static_cast<std::uint8_t>(acc_ & 0xff));
    acc_ = 0, n_ = 0;
    flush();
    out_.push_back('\0');  // block terminator
  }

 private:
  void byte(std::uint8_t b) {
    block_.push_back(static_cast<char>(b));
    if (block_.size() == 255) flush();
  }
  void flush() {
    if (block_.empty()) return;
    out_.push_back(static_cast<char>(block_.size()));
    out_ += block_;
    block_.clear();
  }
  std::string& out_;
  std::string block_;
  std::uint32_t acc_ = 0;
  int n_ = 0;
};

void lzw(const std::vector<std::uint8_t>& px, std::string& out) {
  constexpr unsigned kClear = 256, kEnd = 257, kFirst = 258, kMax = 4095;
  out.push_back(8);  // minimum code size
  BitWriter w(out);
  std::vector<std::int32_t> next(4096 * 256, -1);  // (prefix, byte) -> code
  std::vector<unsigned> used;
  int bits = 9;
  unsigned free_code = kFirst;
  w.put(kClear, bits);
  if (px.empty()) {
    w.put(kEnd, bits);
    w.finish();
    return;
  }
  unsigned prefix = px[0];
  for (std::size_t i = 1; i < px.size(); ++i) {
    const unsigned c = px[i];
    const std::size_t key = static_cast<std::size_t>(prefix) * 256 + c;
    if (next[key] >= 0) {
      prefix = static_cast<unsigned>(next[key]);
      continue;
    }
    w.put(prefix, bits);
    if (free_code < kMax) {
      next[key] = static_cast<std::int32_t>(free_code);
      used.push_back(static_cast<unsigned>(key));
      ++free_code;
      if (free_code > (1u << bits) && bits < 12) ++bits;
    } else {
      w.put(kClear, bits);
      for (unsigned k : used) next[k] = -1;
      used.clear();
      free_code = kFirst;
      bits = 9;
    }
    prefix = c;
  }
  w.put(prefix, bits);
  w.put(kEnd, bits);
  w.finish();
}

void put16(std::string& o, int v) {
  o.push_back(static_cast<char>(v & 0xff));
  o.push_back(static_cast<char>((v >> 8) & 0xff));
}

RgbImage to_rgb(const Canvas& c) {
  RgbImage im;
  im.width = c.width(), im.height = c.height();
  const std::size_t row = 3 * static_cast<std::size_t>(im.width);
  im.rgb.resize(row * static_cast<std::size_t>(im.height));
  for (std::size_t y = 0; y < static_cast<std::size_t>(im.height); ++y)
    std::copy(c.rgb() + y * c.stride(), c.rgb() + y * c.stride() + row, im.rgb.begin() + y * row);
  return im;
}

}  // namespace

std::string npr_heatmap_png(const ClipMetrics& m) {
  const std::size_t T = m.summary.frames;
  if (T == 0 || m.npr.size() != T) throw Error("npr_heatmap_png: no frames");
  const int pw = 820, row_h = 26, left = 110;
  const int panel_h = 4 * row_h;
  const int H = 30 + 40 + panel_h + 40 + 40 + panel_h + 40;
  std::unique_ptr<Canvas> canvas = draw::make_canvas(left + pw + 110, H, {255, 255, 255});
  Canvas& img = *canvas;
  std::vector<std::array<double, 4>> pos(T), rot(T);
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t k = 0; k < 4; ++k)
      pos[t][k] = m.npr[t].limbs[k].position, rot[t][k] = m.npr[t].limbs[k].rotation_deg;
  img.text("Per-limb error over time (frames; marker: worst frame)", Point(10, 22), 0.6, kInk, 1,
           true);
  heat_panel(img, left, 70, pw, row_h, "position error (normalised by the limb length)", pos, "",
             m.summary.worst_frame);
  heat_panel(img, left, 70 + panel_h + 80, pw, row_h, "rotation error (degrees)", rot, "deg",
             m.summary.worst_frame);
  return draw::to_png(img);
}

std::string trajectories_png(const ClipMetrics& m) {
  const std::size_t T = m.summary.frames;
  const std::vector<double> x = frame_axis(T);
  const std::array<std::array<unsigned char, 3>, 3> rgb{
      {{214, 39, 40}, {44, 160, 44}, {31, 119, 180}}};
  const char* axis[3] = {"x", "y", "z"};
  std::vector<Panel> panels;
  for (std::size_t k = 0; k < 4; ++k) {
    Panel p;
    p.options.title = std::string(kLimbLabels[k]) + " end point: human (dashed) vs robot";
    p.options.x_label = "frame";
    p.options.y_label = "norm.";
    p.options.width = 600, p.options.height = 300;
    for (int pass = 0; pass < 2; ++pass)
      for (std::size_t i = 0; i < 3; ++i) {
        Series s;
        s.name = std::string(pass == 0 ? "human " : "robot ") + axis[i];
        s.x = x;
        s.y.resize(T);
        const std::vector<double>& src = pass == 0 ? m.target_spec : m.robot_spec;
        for (std::size_t t = 0; t < T; ++t) s.y[t] = src[t * 28 + 7 * k + i];
        s.rgb = rgb[i];
        s.dashed = pass == 0;
        p.series.push_back(std::move(s));
      }
    panels.push_back(std::move(p));
  }
  return grid_plot_png_bytes(panels, 2, "End-effector trajectories (spec positions, robot axes)");
}

namespace {
std::string joint_grid(const ClipMetrics& m, bool velocity) {
  const std::size_t T = m.summary.frames, dof = m.dof;
  const std::vector<double> x = frame_axis(T);
  std::vector<Panel> panels;
  for (std::size_t i = 0; i < dof; ++i) {
    const JointSummary& j = m.summary.joints[i];
    Panel p;
    p.options.width = 420, p.options.height = 200;
    p.options.legend = false;
    p.options.x_label = "frame";
    Series s;
    s.name = j.name;
    s.x = x;
    s.y.resize(T);
    const std::vector<double>& src = velocity ? m.velocity : m.angles;
    for (std::size_t t = 0; t < T; ++t) s.y[t] = src[t * dof + i];
    if (velocity) {
      p.options.title = j.name + fmt(" (limit %.2f rad/s)", j.velocity_limit);
      p.options.y_label = "rad/s";
      if (j.velocity_limit > 0) {
        p.options.hlines.push_back({j.velocity_limit});
        p.options.hlines.push_back({-j.velocity_limit});
      }
      if (j.over_velocity_frames) s.rgb = {214, 39, 40};
    } else {
      p.options.title = j.name + fmt(" [%.2f, ", j.lower) + fmt("%.2f] rad", j.upper);
      p.options.y_label = "rad";
      p.options.hlines.push_back({j.lower});
      p.options.hlines.push_back({j.upper});
      if (j.violation_frames) s.rgb = {214, 39, 40};
    }
    p.series.push_back(std::move(s));
    panels.push_back(std::move(p));
  }
  return grid_plot_png_bytes(panels, 3,
                             velocity ? "Joint velocities against the velocity limits (dashed)"
                                      : "Joint angles against the joint limits (dashed)");
}
}  // namespace

std::string joint_angles_png(const ClipMetrics& m) {
  return joint_grid(m, false);
}

std::string joint_velocities_png(const ClipMetrics& m) {
  return joint_grid(m, true);
}

std::string timeline_png(const ClipMetrics& m) {
  const std::size_t T = m.summary.frames;
  const std::vector<double> x = frame_axis(T);
  std::vector<Panel> panels;
  auto panel = [&](const std::string& title, const std::string& unit) {
    Panel p;
    p.options.title = title;
    p.options.y_label = unit;
    p.options.x_label = "frame";
    p.options.width = 620, p.options.height = 260;
    p.options.vlines.push_back({static_cast<double>(m.summary.worst_frame), {120, 120, 120}, true});
    return p;
  };
  auto series = [&](const std::string& name, std::vector<double> y,
                    std::array<unsigned char, 3> rgb = {31, 119, 180}, bool dashed = false) {
    Series s;
    s.name = name;
    s.x = x;
    s.y = std::move(y);
    s.rgb = rgb;
    s.dashed = dashed;
    return s;
  };
  {
    Panel p = panel("NPR per frame (grey: worst frame)", "NPR");
    std::vector<double> y(T);
    for (std::size_t t = 0; t < T; ++t) y[t] = m.npr[t].total;
    p.series.push_back(series("NPR", y));
    panels.push_back(p);
  }
  {
    Panel p = panel("max |velocity| / limit over joints", "ratio");
    p.options.hlines.push_back({1.0});
    p.series.push_back(series("velocity ratio", m.velocity_ratio));
    panels.push_back(p);
  }
  {
    Panel p = panel("min joint-limit margin over joints", "rad");
    p.options.hlines.push_back({0.0});
    p.series.push_back(series("margin", m.min_margin));
    panels.push_back(p);
  }
  {
    Panel p = panel("self-collision: deepest penetration", "mm");
    std::vector<double> y(T);
    for (std::size_t t = 0; t < T; ++t) y[t] = m.penetration[t] * 1e3;
    p.series.push_back(series("depth", y, {214, 39, 40}));
    panels.push_back(p);
  }
  {
    Panel p = panel("hip coupling: common foot heading", "deg");
    p.series.push_back(series("human", m.human_common_yaw_deg, {31, 119, 180}, true));
    p.series.push_back(series("robot", m.robot_common_yaw_deg, {255, 127, 14}));
    panels.push_back(p);
  }
  if (m.summary.human.available) {
    Panel p = panel("human foot sliding (horizontal speed on the floor)", "m/s");
    for (std::size_t f = 0; f < 2; ++f) {
      std::vector<double> y(T);
      for (std::size_t t = 0; t < T; ++t)
        y[t] = m.foot_contact[2 * t + f] ? m.foot_speed[2 * t + f] : NAN;
      p.series.push_back(series(f == 0 ? "left foot" : "right foot", y,
                                f == 0 ? std::array<unsigned char, 3>{31, 119, 180}
                                       : std::array<unsigned char, 3>{214, 39, 40}));
    }
    panels.push_back(p);
  }
  return grid_plot_png_bytes(panels, 2, "Metrics over time");
}

std::vector<std::size_t> default_stick_frames(const ClipMetrics& m) {
  const std::size_t T = m.summary.frames;
  if (T == 0) return {};
  std::set<std::size_t> s{0, m.summary.worst_frame, T / 2, T - 1};
  return {s.begin(), s.end()};
}

std::string stick_figures_png(const ClipInput& clip, const ClipMetrics& m,
                              const mapper::RobotModel& model,
                              const std::vector<std::size_t>& frames) {
  const std::size_t T = m.summary.frames;
  for (std::size_t t : frames)
    if (t >= T)
      throw Error("stick figure frame " + std::to_string(t) + " is out of range (the clip has " +
                  std::to_string(T) + " frames)");
  StickContext ctx(clip, m, model);
  mapper::FkData<double> fk;
  std::vector<std::unique_ptr<Canvas>> rows;
  for (std::size_t t : frames) rows.push_back(stick_row(ctx, t, fk));
  if (rows.empty()) return {};
  // The rows one below the other (cv::vconcat).
  int H = 0;
  for (const auto& r : rows) H += r->height();
  std::unique_ptr<Canvas> out = draw::make_canvas(rows[0]->width(), H, {255, 255, 255});
  int y = 0;
  for (const auto& r : rows) {
    out->paste(*r, Point(0, y));
    y += r->height();
  }
  return draw::to_png(*out);
}

std::string stick_animation_gif(const ClipInput& clip, const ClipMetrics& m,
                                const mapper::RobotModel& model, std::size_t step,
                                std::size_t max_frames) {
  const std::size_t T = m.summary.frames;
  if (T == 0) throw Error("stick_animation_gif: no frames");
  if (step == 0)
    step = std::max<std::size_t>(
        1, (T + std::max<std::size_t>(1, max_frames) - 1) / std::max<std::size_t>(1, max_frames));
  StickContext ctx(clip, m, model);
  mapper::FkData<double> fk;
  std::vector<RgbImage> frames;
  for (std::size_t t = 0; t < T; t += step) {
    const std::unique_ptr<Canvas> row = stick_row(ctx, t, fk);
    frames.push_back(
        to_rgb(*row->resized(row->width() * 3 / 4, row->height() * 3 / 4, draw::Interp::kArea)));
  }
  const int delay =
      std::max(2, static_cast<int>(std::lround(100.0 * static_cast<double>(step) / clip.fps)));
  return encode_gif(frames, delay);
}

const std::vector<std::uint8_t>& gif_palette() {
  static const std::vector<std::uint8_t> p = [] {
    std::vector<std::uint8_t> v;
    for (int r = 0; r < 6; ++r)
      for (int g = 0; g < 6; ++g)
        for (int b = 0; b < 6; ++b)
          for (int c : {r, g, b}) v.push_back(static_cast<std::uint8_t>(c * 51));
    for (int i = 0; i < 40; ++i) {
      const auto g = static_cast<std::uint8_t>(std::lround(255.0 * (i + 1) / 41.0));
      v.insert(v.end(), {g, g, g});
    }
    return v;
  }();
  return p;
}

std::uint8_t gif_palette_index(std::uint8_t r, std::uint8_t g, std::uint8_t b) {
  const std::vector<std::uint8_t>& p = gif_palette();
  auto q = [](int c) { return (c + 25) / 51; };
  int best = q(r) * 36 + q(g) * 6 + q(b);
  auto d2 = [&](int i) {
    const int dr = p[3 * i] - r, dg = p[3 * i + 1] - g, db = p[3 * i + 2] - b;
    return dr * dr + dg * dg + db * db;
  };
  int bd = d2(best);
  // The nearest grey, for the neutral tones of the figures.
  const int mean = (r + g + b) / 3;
  const int gi = 216 + std::clamp(static_cast<int>(std::lround(mean * 41.0 / 255.0)) - 1, 0, 39);
  for (int i : {gi - 1, gi, gi + 1})
    if (i >= 216 && i < 256 && d2(i) < bd) best = i, bd = d2(i);
  return static_cast<std::uint8_t>(best);
}

std::string encode_gif(const std::vector<RgbImage>& frames, int delay_cs) {
  if (frames.empty()) throw Error("encode_gif: no frames");
  const int W = frames[0].width, H = frames[0].height;
  if (W <= 0 || H <= 0 || W > 65535 || H > 65535) throw Error("encode_gif: bad frame size");
  for (const RgbImage& f : frames)
    if (f.width != W || f.height != H ||
        f.rgb.size() != static_cast<std::size_t>(W) * static_cast<std::size_t>(H) * 3)
      throw Error("encode_gif: frames differ in size");
  std::string o = "GIF89a";
  put16(o, W);
  put16(o, H);
  o.push_back(static_cast<char>(0xF7));  // global colour table, 8 bits, 256 entries
  o.push_back(0);                        // background
  o.push_back(0);                        // aspect
  for (std::uint8_t c : gif_palette()) o.push_back(static_cast<char>(c));
  // Loop forever (NETSCAPE2.0).
  o += std::string("\x21\xFF\x0BNETSCAPE2.0\x03\x01\x00\x00\x00", 19);
  std::vector<std::uint8_t> idx(static_cast<std::size_t>(W) * static_cast<std::size_t>(H));
  for (const RgbImage& f : frames) {
    o += std::string("\x21\xF9\x04\x00", 4);  // graphic control: no transparency
    put16(o, std::clamp(delay_cs, 0, 65535));
    o += std::string("\x00\x00", 2);
    o.push_back(0x2C);  // image descriptor
    put16(o, 0);
    put16(o, 0);
    put16(o, W);
    put16(o, H);
    o.push_back(0);
    // Exact nearest palette colours; figures have long runs of one colour, so remember the last.
    std::uint32_t last = 0xFFFFFFFF;
    std::uint8_t last_idx = 0;
    for (std::size_t i = 0; i < idx.size(); ++i) {
      const std::uint8_t r = f.rgb[3 * i], g = f.rgb[3 * i + 1], b = f.rgb[3 * i + 2];
      const std::uint32_t key = (static_cast<std::uint32_t>(r) << 16) | (g << 8) | b;
      if (key != last) last = key, last_idx = gif_palette_index(r, g, b);
      idx[i] = last_idx;
    }
    lzw(idx, o);
  }
  o.push_back(0x3B);
  return o;
}

}  // namespace h3d::validate
