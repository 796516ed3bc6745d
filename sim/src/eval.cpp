// Playback of joint clips on the simulated NAO (sim/eval.hpp).

#include "sim/eval.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "validate/plot.hpp"
#include "validate/report.hpp"
#include "validate/report_figures.hpp"

namespace h3d::sim {

namespace {

using validate::html_escape;

std::string num(double v, int digits = 4) {
  if (!std::isfinite(v)) return "n/a";
  std::ostringstream s;
  s.precision(digits);
  s << v;
  return s.str();
}

}  // namespace

ClipEval eval_clip(const mapper::RobotModel& robot, const TargetSet::Clip& clip,
                   const PolicyFn* policy, const EvalOptions& opt) {
  ClipEval r;
  r.name = clip.name;
  r.frames = clip.frames;
  r.fps = clip.fps;
  r.episodes = opt.episodes;
  EnvOptions eo = opt.env;
  eo.target_mode = TargetMode::kSequence;
  eo.randomization.enabled = opt.randomize;
  // The blend in from the crouch to the first frame is the environment's (minimum jerk; the
  // clip's clock starts after it).
  eo.target_blend_s = std::max(0.0, opt.blend_s);
  r.seconds = eo.target_blend_s + static_cast<double>(clip.frames) / clip.fps + opt.hold_s;
  eo.episode_seconds = r.seconds;
  TargetSet ts;
  ts.add(clip.name, clip.frames, clip.angles.data(), clip.fps);
  const std::size_t N = static_cast<std::size_t>(opt.episodes);
  VecEnv env(robot, ts, N, opt.threads, eo);
  std::vector<float> obs(N * kObsSize), act(N * kActionSize), rew(N);
  std::vector<std::uint8_t> done(N), tout(N);
  env.reset(opt.seed, obs.data());
  const int steps = env.episode_steps();
  std::vector<char> alive(N, 1);
  std::vector<int> snap_steps;
  for (int k = 0; k < opt.snapshots; ++k)
    snap_steps.push_back(opt.snapshots == 1 ? steps - 1 : k * (steps - 1) / (opt.snapshots - 1));
  auto snapshot = [&](int s) {
    if (std::find(snap_steps.begin(), snap_steps.end(), s) == snap_steps.end()) return;
    std::vector<float> xyz;
    env.body_positions(0, &xyz, r.body_parents.empty() ? &r.body_parents : nullptr);
    r.snapshots.emplace_back(s * env.dt(), std::move(xyz));
  };
  snapshot(0);
  auto animate = [&](int s) {
    if (opt.animation_every <= 0 || s % opt.animation_every != 0) return;
    std::vector<float> xyz;
    env.body_positions(0, &xyz, r.body_parents.empty() ? &r.body_parents : nullptr);
    r.animation.push_back(std::move(xyz));
  };
  r.animation_dt = opt.animation_every * env.dt();
  animate(0);
  double err_sum = 0, flat_sum = 0, contact_steps = 0, stood_steps = 0;
  for (int s = 0; s < steps; ++s) {
    if (policy || opt.zero_actions) {
      if (policy) (*policy)(obs.data(), static_cast<int>(N), act.data());
      env.step(act.data(), obs.data(), rew.data(), done.data(), tout.data());
    } else {
      env.step_open_loop(nullptr, obs.data(), rew.data(), done.data(), tout.data());
    }
    bool any = false;
    for (std::size_t i = 0; i < N; ++i) {
      if (!alive[i]) continue;
      const StepInfo& in = env.info(i);
      if (in.fallen) {
        ++r.falls;
        alive[i] = 0;
        const double t = (s + 1) * env.dt();
        if (r.first_fall_s < 0 || t < r.first_fall_s) r.first_fall_s = t;
        continue;
      }
      any = true;
      stood_steps += 1;
      err_sum += in.joint_error;
      flat_sum += in.feet_flat;
      if (in.undesired_contacts > 0) contact_steps += 1;
      if (i == 0) {
        r.error_curve.push_back(in.joint_error);
        r.tilt_curve.push_back(in.tilt);
        if (!done[i] && s + 1 < steps) {
          snapshot(s + 1);
          animate(s + 1);
        }
      }
      if (done[i]) alive[i] = 0;  // the time limit: the episode is over
    }
    if (!any) break;
  }
  r.joint_error_rad = stood_steps > 0 ? err_sum / stood_steps : std::nan("");
  r.feet_flat = stood_steps > 0 ? flat_sum / stood_steps : std::nan("");
  const double stood_s = stood_steps * env.dt();
  r.undesired_contacts = static_cast<long>(contact_steps);
  r.undesired_contacts_per_s = stood_s > 0 ? contact_steps / stood_s : 0;
  r.stood_s = stood_s / static_cast<double>(N);
  return r;
}

std::string snapshot_strip_png(const ClipEval& c) {
  if (c.snapshots.empty()) return "";
  // One range for every panel, so that the views compare: the bodies' extent over the snapshots.
  double x0 = 1e9, x1 = -1e9, z1 = 0;
  for (const auto& [t, p] : c.snapshots)
    for (std::size_t b = 0; b + 2 < p.size(); b += 3) {
      x0 = std::min(x0, static_cast<double>(p[b]));
      x1 = std::max(x1, static_cast<double>(p[b]));
      z1 = std::max(z1, static_cast<double>(p[b + 2]));
    }
  const double pad = 0.1, w = std::max(x1 - x0, 0.5);
  std::vector<validate::Panel> panels;
  for (const auto& [t, p] : c.snapshots) {
    validate::Panel panel;
    validate::Series frame{"", {x0 - pad, x0 - pad + w + 2 * pad}, {-0.02, z1 + pad},
                           {255, 255, 255}, false};
    panel.series.push_back(frame);  // invisible: fixes the axes
    for (std::size_t b = 0; b < c.body_parents.size(); ++b) {
      const int q = c.body_parents[b];
      if (q < 0 || 3 * b + 2 >= p.size()) continue;
      const auto qb = static_cast<std::size_t>(q);
      validate::Series bone{"", {p[3 * qb], p[3 * b]}, {p[3 * qb + 2], p[3 * b + 2]},
                            {31, 119, 180}, false};
      panel.series.push_back(bone);
    }
    panel.options.title = "t = " + num(t, 3) + " s";
    panel.options.x_label = "x (m)";
    panel.options.width = 260;
    panel.options.height = 300;
    panel.options.legend = false;
    panel.options.hlines.push_back({0.0, {120, 120, 120}, false});
    panels.push_back(std::move(panel));
  }
  return validate::grid_plot_png_bytes(panels, static_cast<int>(std::min<std::size_t>(panels.size(), 6)),
                                       c.name + ", side view");
}

namespace {

// A thick line by Bresenham on an RGB image (h3dkit's own: no drawing library needed here).
void draw_line(validate::RgbImage& im, double x0, double y0, double x1, double y1,
               std::array<std::uint8_t, 3> c, int half) {
  const int steps = static_cast<int>(std::ceil(std::max(std::abs(x1 - x0), std::abs(y1 - y0)))) + 1;
  for (int k = 0; k <= steps; ++k) {
    const double u = static_cast<double>(k) / steps;
    const int cx = static_cast<int>(std::lround(x0 + u * (x1 - x0)));
    const int cy = static_cast<int>(std::lround(y0 + u * (y1 - y0)));
    for (int dy = -half; dy <= half; ++dy)
      for (int dx = -half; dx <= half; ++dx) {
        const int x = cx + dx, y = cy + dy;
        if (x < 0 || y < 0 || x >= im.width || y >= im.height) continue;
        std::uint8_t* p = &im.rgb[3 * (static_cast<std::size_t>(y) * im.width + x)];
        p[0] = c[0], p[1] = c[1], p[2] = c[2];
      }
  }
}

}  // namespace

std::string animation_gif(const ClipEval& c) {
  if (c.animation.empty()) return "";
  // One scale for the whole clip: the bodies' extent over every frame, around the base's path.
  double lo[3] = {1e9, 1e9, 0}, hi[3] = {-1e9, -1e9, -1e9};
  for (const auto& p : c.animation)
    for (std::size_t b = 0; b + 2 < p.size(); b += 3)
      for (int k = 0; k < 3; ++k) {
        lo[k] = std::min(lo[k], static_cast<double>(p[b + static_cast<std::size_t>(k)]));
        hi[k] = std::max(hi[k], static_cast<double>(p[b + static_cast<std::size_t>(k)]));
      }
  const int W = 240, H = 240, margin = 12;
  double span = 0.3;
  for (int k = 0; k < 3; ++k) span = std::max(span, hi[k] - lo[k]);
  const double scale = (H - 2 * margin) / (span + 0.05);
  std::vector<validate::RgbImage> frames;
  for (const auto& p : c.animation) {
    validate::RgbImage im;
    im.width = 2 * W;
    im.height = H;
    im.rgb.assign(static_cast<std::size_t>(im.width) * H * 3, 255);
    const double floor_y = H - margin;
    for (int view = 0; view < 2; ++view) {  // 0: side (x, z), 1: front (y, z)
      const int axis = view == 0 ? 0 : 1;
      const double ox = view * W + W / 2.0, mid = 0.5 * (lo[axis] + hi[axis]);
      auto px = [&](std::size_t b) { return ox + (p[3 * b + static_cast<std::size_t>(axis)] - mid) * (view == 0 ? 1 : -1) * scale; };
      auto py = [&](std::size_t b) { return floor_y - p[3 * b + 2] * scale; };
      draw_line(im, view * W + 4, floor_y + 2, view * W + W - 4, floor_y + 2, {150, 150, 150}, 0);
      for (std::size_t b = 0; b < c.body_parents.size(); ++b) {
        const int q = c.body_parents[b];
        if (q < 0 || 3 * b + 2 >= p.size()) continue;
        draw_line(im, px(static_cast<std::size_t>(q)), py(static_cast<std::size_t>(q)), px(b), py(b),
                  {31, 119, 180}, 1);
      }
    }
    draw_line(im, W, 0, W, H - 1, {220, 220, 220}, 0);  // between the views
    frames.push_back(std::move(im));
  }
  const int delay = std::max(2, static_cast<int>(std::lround(100 * c.animation_dt)));
  return validate::encode_gif(frames, delay);
}

std::string eval_json(const std::vector<ClipEval>& clips, const std::string& policy,
                      const EvalOptions& opt, const std::vector<std::string>& failures) {
  nlohmann::ordered_json j;
  j["policy"] = policy;
  j["randomize"] = opt.randomize;
  j["episodes_per_clip"] = opt.episodes;
  j["seed"] = opt.seed;
  j["hold_s"] = opt.hold_s;
  j["blend_s"] = opt.blend_s;
  int eps = 0, falls = 0;
  double err = 0;
  int with_err = 0;
  nlohmann::ordered_json arr = nlohmann::ordered_json::array();
  for (const ClipEval& c : clips) {
    nlohmann::ordered_json e;
    e["name"] = c.name;
    e["source"] = c.source;
    e["frames"] = c.frames;
    e["fps"] = c.fps;
    e["seconds"] = c.seconds;
    e["episodes"] = c.episodes;
    e["falls"] = c.falls;
    e["joint_error_rad"] = std::isfinite(c.joint_error_rad) ? nlohmann::ordered_json(c.joint_error_rad)
                                                            : nlohmann::ordered_json();
    e["undesired_contacts"] = c.undesired_contacts;
    e["undesired_contacts_per_s"] = c.undesired_contacts_per_s;
    e["feet_flat"] = std::isfinite(c.feet_flat) ? nlohmann::ordered_json(c.feet_flat)
                                                : nlohmann::ordered_json();
    e["stood_s"] = c.stood_s;
    e["first_fall_s"] = c.first_fall_s >= 0 ? nlohmann::ordered_json(c.first_fall_s)
                                            : nlohmann::ordered_json();
    arr.push_back(e);
    eps += c.episodes;
    falls += c.falls;
    if (std::isfinite(c.joint_error_rad)) {
      err += c.joint_error_rad;
      ++with_err;
    }
  }
  nlohmann::ordered_json s;
  s["clips"] = clips.size();
  s["episodes"] = eps;
  s["falls"] = falls;
  s["no_fall_fraction"] = eps > 0 ? 1.0 - static_cast<double>(falls) / eps : 0.0;
  s["mean_joint_error_rad"] = with_err > 0 ? nlohmann::ordered_json(err / with_err)
                                           : nlohmann::ordered_json();
  s["failed"] = failures.size();
  j["summary"] = s;
  j["clips"] = arr;
  j["failures"] = failures;
  return j.dump(1) + "\n";
}

std::string eval_html(const std::vector<ClipEval>& clips, const std::string& policy,
                      const EvalOptions& opt, const std::vector<std::string>& failures) {
  std::string h = validate::report_page_head("h3d sim eval");
  h += "<h1>Clips played on the simulated NAO</h1>\n<p>Policy: <b>" + html_escape(policy) +
       "</b>; randomisation " + std::string(opt.randomize ? "on" : "off") + "; " +
       std::to_string(opt.episodes) + " episode(s) per clip; seed " + std::to_string(opt.seed) +
       ". Each clip is played from the crouch at its own rate, blended in over " + num(opt.blend_s) + " s, its last frame held " +
       num(opt.hold_s) + " s. A fall: the base tilted beyond 60 degrees.</p>\n";
  h += "<table id=\"clips\" class=\"sortable\"><thead><tr><th>clip</th><th>frames</th><th>s</th>"
       "<th>episodes</th><th>falls</th><th>joint error (rad)</th><th>undesired contacts / s</th>"
       "<th>feet flat (0..2)</th><th>stood (s)</th></tr></thead><tbody>\n";
  for (const ClipEval& c : clips) {
    h += "<tr><td><a href=\"#" + html_escape(c.name) + "\">" + html_escape(c.name) + "</a></td><td>" +
         std::to_string(c.frames) + "</td><td>" + num(c.seconds, 3) + "</td><td>" +
         std::to_string(c.episodes) + "</td><td class=\"" + (c.falls ? "err" : "") + "\">" +
         std::to_string(c.falls) + "</td><td>" + num(c.joint_error_rad) + "</td><td>" +
         num(c.undesired_contacts_per_s, 3) + "</td><td>" + num(c.feet_flat, 3) + "</td><td>" +
         num(c.stood_s, 3) + "</td></tr>\n";
  }
  h += "</tbody></table>\n";
  if (!failures.empty()) {
    h += "<h2>Failed inputs</h2><ul>\n";
    for (const std::string& f : failures) h += "<li class=\"err\">" + html_escape(f) + "</li>\n";
    h += "</ul>\n";
  }
  for (const ClipEval& c : clips) {
    h += "<h2 id=\"" + html_escape(c.name) + "\">" + html_escape(c.name) + "</h2>\n";
    h += "<img src=\"figures/" + html_escape(c.name) +
         ".png\" alt=\"joint error and tilt of the first episode\">\n";
    if (!c.snapshots.empty())
      h += "<img src=\"figures/" + html_escape(c.name) +
           "_robot.png\" alt=\"side views of the simulated robot\">\n";
    if (!c.animation.empty())
      h += "<img src=\"figures/" + html_escape(c.name) +
           ".gif\" alt=\"the simulated robot, side and front view (animated)\">\n";
  }
  h += validate::report_page_tail();
  return h;
}

}  // namespace h3d::sim
