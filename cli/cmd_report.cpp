// h3d report: mapping-quality reports of mapped clips (the joint angles `h3d map` writes, with the
// human motion they were mapped from): a page per clip with PNG figures, a sortable corpus page,
// metrics.json. A thin layer over validate/report.hpp.

#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "cli/commands.hpp"
#include "converters/convert_job.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "mapper/clip_mapper.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"
#include "validate/metrics.hpp"
#include "validate/report.hpp"

namespace h3d::cli {

namespace {

struct ReportArgs {
  std::vector<std::string> inputs, human;
  std::string output, summary, mode = "heading", urdf, hand = "seed", title;
  std::vector<std::string> denorm;
  std::size_t length = 0;
  double smooth = 0, fps = 20, collision_tolerance_mm = 0;
  bool mirror = false, quiet = false, sync = false, animation = false, no_figures = false,
       no_per_frame = false, ignore_unmapped = false;
  std::vector<std::size_t> frames;
  int jobs = 0;
};

// "nao_angles/012314.npy" -> "012314"; "walk/a.npy" -> "walk/a" (the clip's name).
std::string clip_key(std::string rel, const char* strip_dir) {
  if (rel.size() > 4 && rel.compare(rel.size() - 4, 4, ".npy") == 0) rel.resize(rel.size() - 4);
  const std::string d = std::string(strip_dir) + "/";
  if (rel.compare(0, d.size(), d) == 0) rel.erase(0, d.size());
  return rel;
}

std::string base_name(const std::string& key) {
  const auto p = key.find_last_of('/');
  return p == std::string::npos ? key : key.substr(p + 1);
}

// A sidecar of another command (NAME.npy.f64.npy, NAME.npy.links.npy): not a clip.
bool is_sidecar(const std::string& path) {
  return path.find(".npy.") != std::string::npos;
}

// One clip to report: its angle file and the human file it was mapped from (either may be
// missing: the clip then fails with the reason).
struct Pairing {
  std::string name, angles, human;
};

std::vector<std::size_t> squeeze(std::vector<std::size_t> s) {
  while (s.size() > 1 && s.front() == 1) s.erase(s.begin());
  return s;
}

int run_report(const ReportArgs& a) {
  auto usage = [](const std::string& m) {
    std::fprintf(stderr, "h3d report: error: %s\n", m.c_str());
    return 2;
  };
  // The robot, as `h3d map` builds it.
  std::unique_ptr<mapper::RobotModel> owned;
  const mapper::RobotModel* model = nullptr;
  try {
    model = mapper::robot_for(a.urdf, a.hand, owned, true);
  } catch (const Error& e) {
    return usage(e.what());
  }
  validate::MetricsOptions mo;
  mo.model = model;
  mo.collision_tolerance_m = a.collision_tolerance_mm * 1e-3;
  const mapper::SelfCollision collision(*model, mo.collision_exclude_m);  // one for every clip
  mo.collision = &collision;
  mapper::parse_spec_mode(a.mode, &mo.spec.mode);
  validate::ReportOptions ro;
  if (!a.title.empty()) ro.title = a.title;
  ro.figures = !a.no_figures;
  ro.stick_frames = a.frames;
  ro.animation = a.animation;
  ro.per_frame_json = !a.no_per_frame;
  converters::ClipOptions clip_opt;
  clip_opt.to = converters::Target::kJoints;
  clip_opt.length = a.length;
  clip_opt.smooth_sigma = a.smooth;
  clip_opt.mirror = a.mirror;

  // Pair the angle files with the human files.
  std::vector<batch::Job> angle_jobs, human_jobs;
  try {
    if (!a.denorm.empty()) clip_opt.denorm = corpus::load_normalization(a.denorm[0], a.denorm[1]);
    angle_jobs = batch::plan(a.inputs, {}, "");
    if (!a.human.empty())
      human_jobs =
          batch::plan(a.human, {corpus::kJointDir, corpus::kJointDir}, a.mirror ? "M" : "");
  } catch (const Error& e) {
    return usage(e.what());
  }
  std::map<std::string, std::string> human_by_key;
  std::map<std::string, std::vector<std::string>> human_by_base;
  for (const batch::Job& j : human_jobs) {
    if (is_sidecar(j.input)) continue;
    const std::string key = clip_key(j.output_rel, corpus::kJointDir);
    human_by_key[key] = j.input;
    human_by_base[base_name(key)].push_back(key);
  }
  std::vector<Pairing> pairs;
  std::map<std::string, bool> human_used;
  for (const batch::Job& j : angle_jobs) {
    if (is_sidecar(j.input)) continue;
    Pairing p;
    p.name = clip_key(j.output_rel, "nao_angles");
    p.angles = j.input;
    std::string key;
    if (human_by_key.count(p.name)) {
      key = p.name;
    } else {
      auto it = human_by_base.find(base_name(p.name));
      if (it != human_by_base.end() && it->second.size() == 1) key = it->second[0];
    }
    if (!key.empty()) {
      p.human = human_by_key[key];
      human_used[key] = true;
    }
    pairs.push_back(p);
  }
  if (!a.ignore_unmapped)
    for (const auto& [key, path] : human_by_key)
      if (!human_used.count(key)) pairs.push_back({key, "", path});
  if (pairs.empty()) return usage("no .npy files found in the inputs");

  std::vector<batch::Job> jobs;
  std::unordered_map<std::string, std::size_t> slot;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    batch::Job j;
    j.input = pairs[i].angles.empty() ? pairs[i].human : pairs[i].angles;
    j.output_rel = validate::clip_page_path(pairs[i].name);
    if (!slot.emplace(j.output_rel, i).second)
      return usage("two clips would share the page " + j.output_rel + " (\"" + pairs[i].name +
                   "\"); report them separately");
    jobs.push_back(j);
  }

  // Per worker: reading buffers.
  const int threads = batch::thread_count(a.jobs);
  struct Worker {
    npy::Array<double> angles;
    std::vector<char> file;
    converters::ClipWorkspace clip;
    converters::ClipOutput decoded;
  };
  std::vector<Worker> workers(static_cast<std::size_t>(threads));
  std::vector<validate::ClipEntry> entries(pairs.size());
  const std::size_t dof = model->dof();

  batch::RunOptions run;
  run.output = a.output;
  run.threads = a.jobs;
  run.quiet = a.quiet;
  run.sync = a.sync;
  run.summary_path = a.summary;
  run.command = "report --mode " + a.mode + " --hand-offset " + a.hand;
  run.label = "report";
  const batch::Summary s =
      batch::run(run, jobs, [&](const batch::Job& job, int wi, batch::Output& out) {
        Worker& w = workers[static_cast<std::size_t>(wi)];
        const std::size_t idx = slot.at(job.output_rel);
        const Pairing& p = pairs[idx];
        if (p.angles.empty())
          throw Error(p.human, "no joint angles for this clip among the inputs (no " + p.name +
                                   ".npy: `h3d map` failed on it or was not run)");
        if (p.human.empty())
          throw Error(p.angles,
                      "no human clip for it among the --human inputs (none with the "
                      "same relative path or file name)");
        validate::ClipInput in;
        in.name = p.name;
        in.fps = a.fps;
        // The angles: (T, dof) or one (dof,) frame.
        npy::load(p.angles, w.angles, w.file);
        const std::vector<std::size_t> as = squeeze(w.angles.shape);
        if (as.size() == 2 && as[1] == dof)
          in.frames = as[0];
        else if (as.size() == 1 && as[0] == dof)
          in.frames = 1;
        else
          throw Error(p.angles, "expected (T, " + std::to_string(dof) +
                                    ") joint angles, got shape " + npy::shape_str(w.angles.shape));
        in.angles = w.angles.data;
        // The human clip: a limb specification, joints or features (decoded).
        try {
          npy::load(p.human, w.clip.input, w.clip.file);
          std::size_t T = 0;
          if (mapper::is_spec_shape(w.clip.input.shape, &T) && T > 0) {
            T = mapper::take_spec_clip(clip_opt, w.clip.input, T, in.spec);
          } else {
            T = converters::convert_human_clip(clip_opt, w.clip, w.decoded,
                             "(T, 22, 3) joints, (T, 263) features or (T, 4, 7) limb specifications");
            in.joints = w.clip.joints;
            in.joints.resize(T * 66);
            in.warnings = w.decoded.warnings;
          }
          if (T != in.frames)
            throw Error("the human clip has " + std::to_string(T) + " frames, the angles " +
                        std::to_string(in.frames) + " (" + p.angles +
                        "); give report the --length, --denorm and --smooth that map had");
        } catch (const Error& e) {
          if (e.file().empty()) throw Error(p.human, e.what());
          throw;
        }
        const validate::ClipMetrics m = validate::compute_clip_metrics(in, mo);
        validate::ClipReportFiles f = validate::render_clip_report(in, m, ro, model);
        // The figures and metrics.json first; the page (the job's output) last, by the runner.
        for (const auto& [rel, bytes] : f.files)
          if (rel != f.page) files::write_atomic(a.output + "/" + rel, bytes, a.sync);
        out.bytes = std::move(f.files.back().second);
        out.shape = {in.frames};
        out.warnings = m.summary.warnings;
        entries[idx] = validate::ok_entry(m, f.page, std::move(f.summary_text));
      });
  for (std::size_t i = 0; i < s.results.size(); ++i) {
    const batch::Result& r = s.results[i];
    const std::size_t idx = slot.at(jobs[i].output_rel);
    if (r.status == batch::Result::Status::kOk) continue;
    entries[idx] =
        validate::failed_entry(pairs[idx].name, r.status == batch::Result::Status::kFailed
                                                    ? r.error
                                                    : std::string("not run (interrupted)"));
  }
  validate::CorpusMetrics totals;
  try {
    totals = validate::write_corpus_report(a.output, entries, ro, a.sync);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d report: error: %s\n", e.what());
    return 1;
  }
  if (a.quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
  std::fputs(batch::summary_line(s).c_str(), stderr);
  if (totals.ok > 0)
    std::fprintf(stderr,
                 "mean over %zu frames of %zu clips: NPR %.4g (L_trans %.4g, L_quat %.4g deg)\n",
                 totals.frames, totals.ok, totals.npr.total, totals.npr.trans, totals.npr.quat);
  std::printf("report: %s/index.html\n", a.output.c_str());
  const bool all_ok =
      s.count(batch::Result::Status::kFailed) == 0 && s.count(batch::Result::Status::kNotRun) == 0;
  return all_ok ? 0 : 1;
}

}  // namespace

void add_report(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<ReportArgs>();
  CLI::App* c = app.add_subcommand(
      "report",
      "Mapping-quality report of mapped clips: INPUT are the (T,21) joint-angle files `h3d map`\n"
      "writes (files or folders; OUT/nao_angles/ID.npy of a HumanML3D root), --human the motion\n"
      "they were mapped from (files, folders or HumanML3D roots, new_joints/ read), paired by\n"
      "relative path (nao_angles/ and new_joints/ aside) or, failing that, by file name. Writes\n"
      "OUT/index.html (a sortable table of every clip, worst first), OUT/metrics.json and\n"
      "OUT/clips/NAME/ (index.html, PNG figures, metrics.json). Pages open offline. A clip whose\n"
      "files are missing or damaged is listed with its error. Exit 0 all done, 1 some failed, 2\n"
      "usage error.");
  c->add_option("inputs", a->inputs, "Joint-angle files or folders (h3d map's outputs)")
      ->required();
  c->add_option("--human", a->human,
                "The human clips: (T,22,3) joints, (T,263) features or (T,4,7) limb specs; files, "
                "folders or HumanML3D roots")
      ->required();
  c->add_option("-o,--output", a->output, "Report folder")->required();
  c->add_option("--mode", a->mode,
                "Human limb specification, as given to h3d map: heading (default), paper or robust")
      ->check(CLI::IsMember({"heading", "paper", "robust"}));
  c->add_option("--urdf", a->urdf, "Robot model (default: the bundled data/nao/nao.urdf)");
  c->add_option("--hand-offset", a->hand, "seed (default) or urdf, as given to h3d map")
      ->check(CLI::IsMember({"seed", "urdf"}));
  c->add_option("--denorm", a->denorm, "MEAN.npy STD.npy: denormalise feature inputs (as map)")
      ->expected(2);
  c->add_option("--length", a->length, "Keep the first N human frames (as map; 0 = all)");
  c->add_option("--smooth", a->smooth,
                "Gaussian smoothing of the human joints, sigma in frames (as map)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--mirror", a->mirror,
              "The clips were mapped with --mirror (angle files M<name>.npy)");
  c->add_option("--fps", a->fps, "Frame rate of the clips (default 20)")
      ->check(CLI::PositiveNumber);
  c->add_option("--frames", a->frames,
                "Frames of the stick figures (default: first, worst, middle, last)")
      ->delimiter(',');
  c->add_option("--collision-tolerance", a->collision_tolerance_mm,
                "Self-collision: contacts shallower than this (mm) are not counted (default 0)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--animation", a->animation, "Also an animated GIF of the stick figures per clip");
  c->add_flag("--no-figures", a->no_figures, "No PNG figures (tables and JSON only)");
  c->add_flag("--no-per-frame", a->no_per_frame, "Clip metrics.json without the per-frame series");
  c->add_flag("--ignore-unmapped", a->ignore_unmapped,
              "Human clips without an angle file are left out (default: listed as failed)");
  c->add_option("--title", a->title, "Title of the pages");
  c->add_option("-j,--jobs", a->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a->quiet, "No progress display");
  c->add_option("--summary", a->summary, "Write a JSON summary of every clip here");
  c->add_flag("--sync", a->sync, "Flush every file to disk before it is put in place");
  reg.push_back({c, [a]() { return run_report(*a); }});
}

}  // namespace h3d::cli
