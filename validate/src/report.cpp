#include "validate/report.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <new>
#include <sstream>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "validate/plot.hpp"
#include "validate/report_figures.hpp"

namespace h3d::validate {
namespace {

const char* const kLimbLabels[4] = {"left arm", "right arm", "left leg", "right leg"};

std::string num(double v, const char* f = "%.4g") {
  if (!std::isfinite(v)) return v > 0 ? "inf" : (v < 0 ? "-inf" : "n/a");
  char b[48];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// A sortable cell: data-v carries the exact value.
std::string td(double v, const char* f = "%.4g") {
  char b[40];
  std::snprintf(b, sizeof b, "%.17g", std::isfinite(v) ? v : (v > 0 ? 1e308 : -1e308));
  return "<td class=\"n\" data-v=\"" + std::string(b) + "\">" + num(v, f) + "</td>";
}
std::string td(std::size_t v) {
  return "<td class=\"n\" data-v=\"" + std::to_string(v) + "\">" + std::to_string(v) + "</td>";
}
std::string td(const std::string& text) {
  return "<td>" + html_escape(text) + "</td>";
}

const char* kStyle = R"css(
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;margin:24px;color:#222;background:#fff;max-width:1400px}
h1{font-size:1.5em;margin:0 0 .3em}h2{font-size:1.2em;margin:1.6em 0 .5em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;margin:.4em 0 1em;font-size:.9em}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#f0f0f0}td.n{text-align:right;font-variant-numeric:tabular-nums}
table.sortable th{cursor:pointer;user-select:none}table.sortable th[data-dir=desc]::after{content:" \25BC"}
table.sortable th[data-dir=asc]::after{content:" \25B2"}
tr.failed td{background:#fde8e8}tr.bad td.flag{color:#b00;font-weight:bold}
.err{color:#b00}.errbox{background:#fde8e8;border:1px solid #e0a0a0;padding:14px 18px;margin:1em 0}.warn{color:#8a5a00}.muted{color:#777}
figure{margin:1em 0}figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.9em;color:#555;margin-top:.3em}
ul.defs li{margin:.15em 0}code{background:#f4f4f4;padding:0 3px}
nav a{margin-right:1em}.wide{overflow-x:auto}
)css";

// Sorts a table.sortable by the clicked column (numbers by data-v, else text); click again to
// reverse. No external resources.
const char* kSortScript = R"js(
(function(){
  var tables=document.querySelectorAll('table.sortable');
  Array.prototype.forEach.call(tables,function(t){
    var heads=t.tHead.rows[0].cells;
    Array.prototype.forEach.call(heads,function(th,i){
      th.addEventListener('click',function(){
        var body=t.tBodies[0],rows=Array.prototype.slice.call(body.rows);
        var desc=th.getAttribute('data-dir')!=='desc';
        rows.sort(function(a,b){
          var x=a.cells[i].getAttribute('data-v'),y=b.cells[i].getAttribute('data-v'),r;
          if(x!==null&&y!==null&&!isNaN(parseFloat(x))&&!isNaN(parseFloat(y)))r=parseFloat(x)-parseFloat(y);
          else r=a.cells[i].textContent.localeCompare(b.cells[i].textContent);
          return desc?-r:r;
        });
        rows.forEach(function(r){body.appendChild(r);});
        Array.prototype.forEach.call(heads,function(h){h.removeAttribute('data-dir');});
        th.setAttribute('data-dir',desc?'desc':'asc');
      });
    });
  });
})();
)js";

std::string page_head(const std::string& title) {
  return "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
         "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
         "<link rel=\"icon\" href=\"data:,\">\n<title>" +
         html_escape(title) + "</title>\n<style>" + kStyle + "</style>\n</head>\n<body>\n";
}

std::string safe_name(const std::string& name) {
  std::string s;
  for (unsigned char c : name)
    s += (std::isalnum(c) || c == '.' || c == '_' || c == '-') ? static_cast<char>(c) : '_';
  if (s.empty()) s = "clip";
  if (s[0] == '.') s[0] = '_';  // no hidden folders, no "." or ".."
  return s;
}

std::string figure(const std::string& src, const std::string& alt, const std::string& caption) {
  return "<figure><img src=\"" + html_escape(src) + "\" alt=\"" + html_escape(alt) +
         "\"><figcaption>" + caption + "</figcaption></figure>\n";
}

// One line per metric, shown on every clip page (docs/report.md has the same list).
const char* kDefinitions = R"html(
<ul class="defs">
<li><b>NPR</b>: the seed's loss of the robot's limb specification (forward kinematics of the angles) against the human's: L_trans = 219.6 MSE(arm positions) + 248.09 MSE(leg positions), L_quat = mean over limbs of 2 acos(min(|w|, 1 - 1e-6)) in degrees; NPR = L_trans + L_quat.</li>
<li><b>Position error</b> per limb: |p_robot - p_human| of the normalised end point (hand or sole relative to the shoulder or hip base, divided by 219.6 or 248.09 mm); in metres: times the robot's limb length.</li>
<li><b>Rotation error</b> per limb: the exact angle (degrees) of q_human q_robot^-1 (no clamp).</li>
<li><b>End-effector trajectory</b>: RMS, mean and max distance between the human and robot end-point paths, mean |velocity difference| (normalised units per second), and the two path lengths.</li>
<li><b>Joint-limit margin</b>: min(q - lower, upper - q) in rad; a negative margin is a violation; "near" means within 0.05 rad.</li>
<li><b>Velocity, acceleration, jerk</b>: central finite differences at the clip rate (numpy.gradient once, twice, three times); velocities against the URDF velocity limits.</li>
<li><b>Hip coupling</b>: NAO's HipYawPitch is one motor (RHipYawPitch = LHipYawPitch); it turns the feet in opposite senses, so a common foot heading (mean of the two leg rotations' yaw) is out of its reach; listed: the heading the human asks for, the robot's, and the errors of the common and differential parts.</li>
<li><b>Self-collision</b>: signed distance between the links' collision primitives as capsules (spheres; cylinders as capsules within their length; boxes as rows of capsules); pairs one joint apart and pairs already touching at the default or zero pose are not checked.</li>
<li><b>Bone-length consistency</b> (human): per bone, the coefficient of variation of its length over the clip and its mean length / HumanML3D's target length.</li>
<li><b>Foot sliding</b> (human): horizontal speed of the ankle or toe joint while it is within 5 cm of the clip's floor (its lowest height), mean and max (m/s) and distance (m).</li>
</ul>
)html";

std::string clip_body(const ClipMetrics& m, const ReportOptions& opt,
                      const std::vector<std::string>& figs, bool animation) {
  const ClipSummary& s = m.summary;
  std::ostringstream h;
  h << page_head(s.name + " - " + opt.title);
  h << "<nav><a href=\"../../index.html\">&larr; all clips</a><a "
       "href=\"metrics.json\">metrics.json</a></nav>\n";
  h << "<h1>" << html_escape(s.name) << "</h1>\n<p class=\"muted\">" << html_escape(opt.title)
    << ": " << s.frames << " frames at " << num(s.fps) << " fps ("
    << num(static_cast<double>(s.frames) / s.fps, "%.2f") << " s).</p>\n";
  if (!s.warnings.empty()) {
    h << "<h2>Warnings</h2><ul>";
    for (const auto& w : s.warnings) h << "<li class=\"warn\">" << html_escape(w) << "</li>";
    h << "</ul>\n";
  }
  h << "<h2>Summary</h2>\n<table id=\"summary\"><tbody>\n";
  auto row = [&](const std::string& k, const std::string& v) {
    h << "<tr><th>" << k << "</th><td>" << v << "</td></tr>\n";
  };
  row("NPR (mean over frames)",
      num(s.npr.total) + " (L_trans " + num(s.npr.trans) + ", L_quat " + num(s.npr.quat) + " deg)");
  row("worst frame", std::to_string(s.worst_frame) + " (NPR " + num(s.npr_max) + ")");
  row("frames outside the joint limits", std::to_string(s.limit_violation_frames));
  row("frames over a velocity limit", std::to_string(s.over_velocity_frames) + " (peak " +
                                          num(s.peak_velocity_ratio, "%.3g") + " x the limit, " +
                                          html_escape(s.peak_velocity_joint) + ")");
  row("self-collision", s.collision.checked
                            ? std::to_string(s.collision.frames_affected) + " frames, " +
                                  std::to_string(s.collision.pairs.size()) + " pairs, deepest " +
                                  num(s.collision.max_depth * 1e3, "%.1f") + " mm"
                            : std::string("not checked"));
  row("hip coupling: common foot heading",
      "human " + num(s.hip.human_common_mean_deg, "%.2f") + " deg (max " +
          num(s.hip.human_common_max_deg, "%.2f") + "), robot " +
          num(s.hip.robot_common_mean_deg, "%.2f") + " deg");
  if (s.human.available) {
    row("human bone lengths", "worst CV " + num(s.human.max_cv, "%.3g") + " (" +
                                  html_escape(s.human.max_cv_bone) + "), mean/target " +
                                  num(s.human.ratio_min, "%.3f") + ".." +
                                  num(s.human.ratio_max, "%.3f"));
    row("human foot sliding", "left " + num(s.human.feet[0].mean_speed, "%.3f") + " m/s, right " +
                                  num(s.human.feet[1].mean_speed, "%.3f") + " m/s (in contact)");
  } else {
    row("human metrics", "no human joints given");
  }
  h << "</tbody></table>\n";

  h << "<h2>Per limb</h2>\n<table id=\"limbs\"><thead><tr><th>limb</th><th>position (norm.) "
       "mean</th><th>max</th><th>position mean (mm)</th><th>max (mm)</th><th>rotation mean "
       "(deg)</th><th>max (deg)</th><th>trajectory RMS</th><th>velocity error (/s)</th><th>path "
       "human</th><th>path robot</th><th>worst frame</th></tr></thead><tbody>\n";
  for (std::size_t k = 0; k < 4; ++k) {
    const LimbSummary& l = s.limbs[k];
    h << "<tr>" << td(std::string(kLimbLabels[k])) << td(l.mean.position) << td(l.max.position)
      << td(l.mean.position_m * 1e3, "%.1f") << td(l.max.position_m * 1e3, "%.1f")
      << td(l.mean.rotation_deg, "%.2f") << td(l.max.rotation_deg, "%.2f") << td(l.path_rms)
      << td(l.velocity_error) << td(l.path_length_human) << td(l.path_length_robot)
      << td(l.worst_frame) << "</tr>\n";
  }
  h << "</tbody></table>\n";

  if (!figs.empty()) {
    h << "<h2>Figures</h2>\n";
    auto has = [&](const std::string& f) {
      return std::find(figs.begin(), figs.end(), f) != figs.end();
    };
    if (has("npr_heatmap.png"))
      h << figure("npr_heatmap.png", "per-limb error heatmap",
                  "Per-limb position and rotation errors over time (the seed's Fig. 4 idea).");
    if (has("stick_figures.png"))
      h << figure("stick_figures.png", "stick figures",
                  "The human (turned to face the viewer) beside the robot (FK of the angles; "
                  "collision capsules shaded, pairs in contact red) at chosen frames.");
    if (animation) h << figure("animation.gif", "animation", "The whole clip (animated GIF).");
    if (has("trajectories.png"))
      h << figure("trajectories.png", "end-effector trajectories",
                  "Human (dashed) against robot (solid) end-effector positions.");
    if (has("timeline.png"))
      h << figure("timeline.png", "metrics over time",
                  "NPR, velocity / limit, limit margin, penetration, hip coupling and foot sliding "
                  "per frame.");
    if (has("joint_angles.png"))
      h << figure("joint_angles.png", "joint angles", "Joint angles against their limits.");
    if (has("joint_velocities.png"))
      h << figure("joint_velocities.png", "joint velocities",
                  "Joint velocities against the velocity limits.");
  }

  h << "<h2>Joints</h2>\n<table id=\"joints\" "
       "class=\"sortable\"><thead><tr><th>joint</th><th>lower</th>"
       "<th>upper</th><th>min</th><th>max</th><th>min margin</th><th>frames outside</th><th>frames "
       "near</th><th>peak |v| (rad/s)</th><th>limit</th><th>peak / limit</th><th>frames over</th>"
       "<th>RMS v</th><th>peak |a| (rad/s&sup2;)</th><th>peak |jerk| "
       "(rad/s&sup3;)</th></tr></thead><tbody>\n";
  for (const JointSummary& j : s.joints) {
    const bool bad = j.violation_frames || j.over_velocity_frames;
    h << "<tr" << (bad ? " class=\"bad\"" : "") << ">" << td(j.name) << td(j.lower, "%.3f")
      << td(j.upper, "%.3f") << td(j.min, "%.3f") << td(j.max, "%.3f") << td(j.min_margin, "%.3f")
      << td(j.violation_frames) << td(j.near_limit_frames) << td(j.peak_velocity, "%.3f")
      << td(j.velocity_limit, "%.3f") << td(j.peak_velocity_ratio, "%.3f")
      << td(j.over_velocity_frames) << td(j.rms_velocity, "%.3f") << td(j.peak_acceleration, "%.4g")
      << td(j.peak_jerk, "%.4g") << "</tr>\n";
  }
  h << "</tbody></table>\n";

  h << "<h2>Self-collision</h2>\n";
  if (!s.collision.checked) {
    h << "<p>Not checked.</p>\n";
  } else {
    h << "<p>" << s.collision.pairs_checked << " link pairs checked; "
      << s.collision.frames_affected << " frames with a contact.</p>\n";
    h << "<table id=\"collisions\"><thead><tr><th>pair</th><th>frames</th><th>first frame</th>"
         "<th>worst frame</th><th>max depth (mm)</th></tr></thead><tbody>\n";
    for (const ContactPair& p : s.collision.pairs)
      h << "<tr>" << td(p.name) << td(p.frames) << td(p.first_frame) << td(p.worst_frame)
        << td(p.max_depth * 1e3, "%.1f") << "</tr>\n";
    if (s.collision.pairs.empty()) h << "<tr><td colspan=\"5\">no pair in contact</td></tr>\n";
    h << "</tbody></table>\n<details><summary>" << s.collision.excluded.size()
      << " pairs not checked</summary><ul>";
    for (const auto& e : s.collision.excluded) h << "<li>" << html_escape(e) << "</li>";
    h << "</ul></details>\n";
  }

  h << "<h2>Hip coupling</h2>\n<table id=\"hip\"><tbody>\n";
  row("human common foot heading, mean |.| / max (deg)",
      num(s.hip.human_common_mean_deg, "%.2f") + " / " + num(s.hip.human_common_max_deg, "%.2f"));
  row("robot common foot heading, mean |.| (deg)", num(s.hip.robot_common_mean_deg, "%.2f"));
  row("common heading error, mean (deg)", num(s.hip.common_error_mean_deg, "%.2f"));
  row("differential heading error, mean (deg)", num(s.hip.differential_error_mean_deg, "%.2f"));
  row("HipYawPitch range (rad)",
      num(s.hip.hip_yaw_pitch_min, "%.3f") + " .. " + num(s.hip.hip_yaw_pitch_max, "%.3f"));
  h << "</tbody></table>\n";

  h << "<h2>Human input</h2>\n";
  if (!s.human.available) {
    h << "<p>No human joints were given (a limb specification only).</p>\n";
  } else {
    h << "<table id=\"feet\"><thead><tr><th>foot</th><th>frames on the floor</th><th>mean sliding "
         "speed (m/s)</th><th>max (m/s)</th><th>sliding distance (m)</th></tr></thead><tbody>\n";
    for (std::size_t f = 0; f < 2; ++f) {
      const FootSummary& fs = s.human.feet[f];
      h << "<tr>" << td(std::string(f == 0 ? "left" : "right")) << td(fs.contact_frames)
        << td(fs.mean_speed, "%.4f") << td(fs.max_speed, "%.4f") << td(fs.distance, "%.4f")
        << "</tr>\n";
    }
    h << "</tbody></table>\n<table id=\"bones\" class=\"sortable\"><thead><tr><th>bone (to "
         "joint)</th><th>mean length (m)</th><th>CV</th><th>target (m)</th><th>mean / "
         "target</th></tr></thead><tbody>\n";
    for (const BoneSummary& b : s.human.bones)
      h << "<tr>" << td(b.name) << td(b.mean, "%.4f") << td(b.cv, "%.3g") << td(b.target, "%.4f")
        << td(b.ratio, "%.3f") << "</tr>\n";
    h << "</tbody></table>\n";
  }
  h << "<h2>Definitions</h2>\n" << kDefinitions;
  h << "<script>" << kSortScript << "</script>\n</body>\n</html>\n";
  return h.str();
}

}  // namespace

std::string html_escape(const std::string& s) {
  std::string o;
  o.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&':
        o += "&amp;";
        break;
      case '<':
        o += "&lt;";
        break;
      case '>':
        o += "&gt;";
        break;
      case '"':
        o += "&quot;";
        break;
      case '\'':
        o += "&#39;";
        break;
      default:
        o += c;
    }
  }
  return o;
}

std::string clip_page_path(const std::string& name) {
  return "clips/" + safe_name(name) + "/index.html";
}

ClipReportFiles render_clip_report(const ClipInput& clip, const ClipMetrics& m,
                                   const ReportOptions& opt, const mapper::RobotModel* model) {
  const mapper::RobotModel& robot = model ? *model : mapper::RobotModel::nao();
  ClipReportFiles out;
  out.page = clip_page_path(m.summary.name);
  const std::string dir = out.page.substr(0, out.page.size() - std::string("index.html").size());
  std::vector<std::string> figs;
  auto add = [&](const std::string& f, std::string bytes) {
    out.files.emplace_back(dir + f, std::move(bytes));
    figs.push_back(f);
  };
  if (opt.figures) {
    add("npr_heatmap.png", npr_heatmap_png(m));
    std::vector<std::size_t> frames;
    for (std::size_t t : opt.stick_frames.empty() ? default_stick_frames(m) : opt.stick_frames)
      if (t < m.summary.frames) frames.push_back(t);
    if (!frames.empty()) add("stick_figures.png", stick_figures_png(clip, m, robot, frames));
    add("trajectories.png", trajectories_png(m));
    add("timeline.png", timeline_png(m));
    add("joint_angles.png", joint_angles_png(m));
    add("joint_velocities.png", joint_velocities_png(m));
  }
  if (opt.animation)
    out.files.emplace_back(dir + "animation.gif",
                           stick_animation_gif(clip, m, robot, 0, opt.animation_max_frames));
  out.files.emplace_back(dir + "metrics.json", m.to_json(opt.per_frame_json, &out.summary_text));
  out.files.emplace_back(out.page, clip_body(m, opt, figs, opt.animation));
  return out;
}

ClipReportFiles render_failed_clip_page(const ClipEntry& e, const ReportOptions& opt) {
  ClipReportFiles out;
  out.page = clip_page_path(e.name);
  std::ostringstream h;
  h << page_head(e.name + " - " + opt.title)
    << "<nav><a href=\"../../index.html\">&larr; all clips</a></nav>\n<h1>" << html_escape(e.name)
    << "</h1>\n<div class=\"errbox\"><p class=\"err\" id=\"error\"><b>This clip could not be "
       "measured.</b></p><p>"
    << html_escape(e.error)
    << "</p><p class=\"muted\">The other clips of the report are not "
       "affected.</p></div>\n";
  if (!e.warnings.empty()) {
    h << "<ul>";
    for (const auto& w : e.warnings) h << "<li class=\"warn\">" << html_escape(w) << "</li>";
    h << "</ul>\n";
  }
  h << "</body>\n</html>\n";
  out.files.emplace_back(out.page, h.str());
  return out;
}

void write_files(const std::string& dir, const ClipReportFiles& files, bool sync) {
  for (const auto& [rel, bytes] : files.files)
    files::write_atomic((std::filesystem::path(dir) / rel).string(), bytes, sync);
}

ClipEntry ok_entry(const ClipMetrics& m, const std::string& page, std::string summary_text) {
  ClipEntry e;
  e.name = m.summary.name;
  e.ok = true;
  e.page = page;
  e.summary = m.summary;
  e.summary_text = summary_text.empty() ? summary_json(m.summary) : std::move(summary_text);
  return e;
}


ClipEntry report_clip(const std::string& dir, const ClipInput& clip, const MetricsOptions& mo,
                      const ReportOptions& ro) {
  try {
    const ClipMetrics m = compute_clip_metrics(clip, mo);
    ClipReportFiles f = render_clip_report(clip, m, ro, mo.model);
    write_files(dir, f);
    return ok_entry(m, f.page, std::move(f.summary_text));
  } catch (const Error& e) {
    return failed_entry(clip.name, e.what());
  } catch (const std::bad_alloc&) {
    return failed_entry(clip.name, clip.name + ": out of memory");
  }
}

std::string render_corpus_page(const std::vector<ClipEntry>& entries, const CorpusMetrics& c,
                               const ReportOptions& opt) {
  std::ostringstream h;
  h << page_head(opt.title) << "<h1>" << html_escape(opt.title) << "</h1>\n";
  h << "<p class=\"muted\">" << c.clips << " clips: " << c.ok << " measured, " << c.failed
    << " failed; " << c.frames << " frames. <a href=\"metrics.json\">metrics.json</a></p>\n";
  h << "<h2>Corpus</h2>\n<table id=\"totals\"><tbody>\n";
  auto row = [&](const std::string& k, const std::string& v) {
    h << "<tr><th>" << k << "</th><td>" << v << "</td></tr>\n";
  };
  row("NPR, mean over frames",
      num(c.npr.total) + " (L_trans " + num(c.npr.trans) + ", L_quat " + num(c.npr.quat) + " deg)");
  row("NPR, mean over clips / worst clip",
      num(c.npr_clip_mean) + " / " + num(c.npr_clip_max) + " (" + html_escape(c.worst_clip) + ")");
  std::string pos, rot;
  for (std::size_t k = 0; k < 4; ++k) {
    pos += std::string(k ? ", " : "") + kLimbLabels[k] + " " +
           num(c.npr.limbs[k].position, "%.4f") + " (" +
           num(c.npr.limbs[k].position_m * 1e3, "%.1f") + " mm)";
    rot += std::string(k ? ", " : "") + kLimbLabels[k] + " " +
           num(c.npr.limbs[k].rotation_deg, "%.2f");
  }
  row("position error (normalised)", pos);
  row("rotation error (deg)", rot);
  row("clips with joint-limit violations", std::to_string(c.clips_with_limit_violations));
  row("clips over a velocity limit", std::to_string(c.clips_over_velocity));
  row("clips with self-collision", std::to_string(c.clips_with_collisions) + " (" +
                                       std::to_string(c.collision_frames) + " frames, deepest " +
                                       num(c.max_penetration * 1e3, "%.1f") + " mm)");
  row("human foot sliding, mean in contact", num(c.foot_sliding_mean, "%.4f") + " m/s");
  row("human bone-length CV, worst", num(c.bone_cv_max, "%.3g"));
  h << "</tbody></table>\n";
  if (c.ok > 0)
    h << figure("corpus_npr.png", "NPR of every clip",
                "Mean NPR of every measured clip, worst first.");
  h << "<h2>Clips</h2>\n<p class=\"muted\">Worst first (failed clips, then by mean NPR); click a "
       "column to sort.</p>\n";
  if (!opt.extra_note.empty()) h << "<p>" << opt.extra_note << "</p>\n";
  std::string extra_head;
  for (const std::string& x : opt.extra_headers) extra_head += "<th>" + html_escape(x) + "</th>";
  auto extra = [&](const std::string& name) {
    const auto it = opt.extra_cells.find(name);
    std::string cells;
    for (std::size_t k = 0; k < opt.extra_headers.size(); ++k) {
      const std::string v = it != opt.extra_cells.end() && k < it->second.size() ? it->second[k] : "";
      char* end = nullptr;
      const double d = v.empty() ? 0 : std::strtod(v.c_str(), &end);
      if (!v.empty() && end && *end == '\0' && std::isfinite(d))
        cells += "<td class=\"n\" data-v=\"" + v + "\">" + html_escape(v) + "</td>";
      else
        cells += "<td>" + html_escape(v) + "</td>";
    }
    return cells;
  };
  h << "<div class=\"wide\"><table id=\"clips\" "
       "class=\"sortable\"><thead><tr><th>#</th><th>clip</th><th>status</th>"
       "<th>frames</th><th>NPR</th><th>L_trans</th><th>L_quat (deg)</th><th>pos LA</th><th>pos "
       "RA</th><th>pos LL</th><th>pos RL</th><th>rot LA</th><th>rot RA</th><th>rot LL</th><th>rot "
       "RL</th><th>limit frames</th><th>velocity frames</th><th>peak v / limit</th><th>collision "
       "frames</th><th>depth (mm)</th><th>foot sliding (m/s)</th><th>bone CV</th>"
    << extra_head << "<th>error</th></tr></thead><tbody>\n";
  std::size_t rank = 0;
  for (std::size_t i : worst_first(entries)) {
    const ClipEntry& e = entries[i];
    ++rank;
    const std::string link =
        e.page.empty() ? html_escape(e.name)
                       : "<a href=\"" + html_escape(e.page) + "\">" + html_escape(e.name) + "</a>";
    if (!e.ok) {
      h << "<tr class=\"failed\">" << td(rank) << "<td>" << link
        << "</td><td class=\"err\">failed</td>"
        << "<td class=\"n\" data-v=\"0\"></td>"
        << "<td class=\"n\" data-v=\"1e308\">-</td>";
      for (int k = 0; k < 17; ++k) h << "<td class=\"n\" data-v=\"-1\"></td>";
      h << extra(e.name) << "<td class=\"err\">" << html_escape(e.error) << "</td></tr>\n";
      continue;
    }
    const ClipSummary& s = e.summary;
    double slide = 0, cf = 0;
    for (const FootSummary& f : s.human.feet)
      slide += f.mean_speed * static_cast<double>(f.contact_frames),
          cf += static_cast<double>(f.contact_frames);
    h << "<tr>" << td(rank) << "<td>" << link << "</td><td>ok</td>" << td(s.frames)
      << td(s.npr.total) << td(s.npr.trans) << td(s.npr.quat);
    for (std::size_t k = 0; k < 4; ++k) h << td(s.npr.limbs[k].position, "%.4f");
    for (std::size_t k = 0; k < 4; ++k) h << td(s.npr.limbs[k].rotation_deg, "%.2f");
    h << td(s.limit_violation_frames) << td(s.over_velocity_frames)
      << td(s.peak_velocity_ratio, "%.3f") << td(s.collision.frames_affected)
      << td(s.collision.max_depth * 1e3, "%.1f");
    if (s.human.available)
      h << td(cf > 0 ? slide / cf : 0.0, "%.4f") << td(s.human.max_cv, "%.3g");
    else
      h << "<td class=\"n\" data-v=\"-1\">-</td><td class=\"n\" data-v=\"-1\">-</td>";
    h << extra(e.name)
      << td(s.warnings.empty() ? std::string() : std::to_string(s.warnings.size()) + " warning(s)")
      << "</tr>\n";
  }
  h << "</tbody></table></div>\n<h2>Definitions</h2>\n" << kDefinitions;
  h << "<script>" << kSortScript << "</script>\n</body>\n</html>\n";
  return h.str();
}

CorpusMetrics write_corpus_report(const std::string& dir, std::vector<ClipEntry>& entries,
                                  const ReportOptions& opt, bool sync) {
  std::map<std::string, std::string> pages;
  for (ClipEntry& e : entries) {
    const std::string page = e.page.empty() ? clip_page_path(e.name) : e.page;
    auto [it, fresh] = pages.emplace(page, e.name);
    if (!fresh)
      throw Error("clips \"" + it->second + "\" and \"" + e.name + "\" would share the page " +
                  page);
  }
  for (ClipEntry& e : entries)
    if (!e.ok && e.page.empty()) {
      const ClipReportFiles f = render_failed_clip_page(e, opt);
      write_files(dir, f, sync);
      e.page = f.page;
    }
  const CorpusMetrics c = CorpusMetrics::from(entries);
  if (c.ok > 0) {
    Series s;
    s.name = "clip NPR";
    for (std::size_t i : worst_first(entries))
      if (entries[i].ok) {
        s.x.push_back(static_cast<double>(s.x.size()));
        s.y.push_back(entries[i].summary.npr.total);
      }
    PlotOptions po;
    po.title = "Mean NPR per clip, worst first";
    po.x_label = "clip rank";
    po.y_label = "NPR";
    po.legend = false;
    po.width = 900, po.height = 320;
    po.hlines.push_back({c.npr.total, {120, 120, 120}, true});
    files::write_atomic((std::filesystem::path(dir) / "corpus_npr.png").string(),
                        line_plot_png_bytes({s}, po), sync);
  }
  files::write_atomic((std::filesystem::path(dir) / "metrics.json").string(),
                      corpus_json(entries, c), sync);
  files::write_atomic((std::filesystem::path(dir) / "index.html").string(),
                      render_corpus_page(entries, c, opt), sync);
  return c;
}

CorpusMetrics write_report(const std::string& dir, const std::vector<ClipInput>& clips,
                           const std::vector<ClipEntry>& failures, const MetricsOptions& mo,
                           const ReportOptions& ro) {
  std::vector<ClipEntry> entries;
  for (const ClipInput& c : clips) entries.push_back(report_clip(dir, c, mo, ro));
  entries.insert(entries.end(), failures.begin(), failures.end());
  return write_corpus_report(dir, entries, ro);
}

std::string report_page_head(const std::string& title) { return page_head(title); }

std::string report_page_tail() {
  return std::string("<script>") + kSortScript + "</script>\n</body>\n</html>\n";
}

}  // namespace h3d::validate
