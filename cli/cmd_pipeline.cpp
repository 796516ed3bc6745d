// h3d pipeline: the main job. Over a corpus of HumanML3D features or joints, per clip: convert
// (decode features to joints), spec (the human limb specification), map (IK or the angle signal
// network), report (metrics, figures, a page) and export (controller clips); then the corpus page.
// In parallel, resumable (clips whose outputs exist are not redone), one progress display, and the
// error handling of `h3d convert`: a damaged or missing input is a failed clip, listed with its
// error in the report and the summary, while the others go on. A thin layer over the libraries.

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli/commands.hpp"
#include "converters/convert_job.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/clip_mapper.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"
#include "validate/export.hpp"
#include "validate/metrics.hpp"
#include "validate/report.hpp"

namespace h3d::cli {

namespace {

namespace fs = std::filesystem;

constexpr const char* kAnglesDir = "nao_angles";  // OUT/nao_angles/NAME.npy (+ .ik.json)
constexpr const char* kClipsDir = "clips";        // OUT/clips/NAME.EXT (controller clips)
constexpr const char* kReportDir = "report";      // OUT/report/ (index.html, metrics.json, ...)

struct PipelineArgs {
  std::vector<std::string> inputs;
  std::string output, summary, method = "net", model_path, mode, from = "auto", shard;
  std::vector<std::string> denorm, formats{"npy"};
  std::size_t length = 0;
  double smooth = -1, rate_ms = 12, blend_s = 3;  // smooth < 0: 0, or 2.5 with --text
  int max_iterations = 200, jobs = 0, refine = 0;
  bool quiet = false, restart = false, sync = false, no_figures = false, animation = false,
       no_joints = false, per_frame = false;
  std::string sim;       ///< --sim[=POLICY]: play the clips on the simulated NAO
  int sim_episodes = 1;
  GenerateRequest gen;   ///< --text: the clips are generated first (OUT/generated/)
};

// A clip of the run: where it is read from, and its name (the output paths derive from it).
struct Clip {
  std::string input, name;
  bool missing = false;  // listed (an id list, a file argument) but not on disk
};

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string strip_npy(std::string s) {
  if (ends_with(s, ".npy")) s.resize(s.size() - 4);
  return s;
}

// The clips of the inputs: files, folders (every .npy below), HumanML3D roots (new_joint_vecs/ or,
// with --from joints or without features, new_joints/; ids in the root's split lists that have no
// file are missing clips). A file argument that does not exist is a missing clip.
std::vector<Clip> plan_clips(const PipelineArgs& a) {
  std::vector<Clip> clips;
  std::map<std::string, std::string> seen;  // name -> input
  auto add = [&](Clip c) {
    auto [it, fresh] = seen.emplace(c.name, c.input);
    if (!fresh)
      throw Error("two inputs would make the clip \"" + c.name + "\": " + it->second + " and " +
                  c.input);
    clips.push_back(std::move(c));
  };
  for (const std::string& in : a.inputs) {
    if (!files::exists(in)) {
      if (ends_with(in, ".npy")) {
        add({in, fs::path(in).stem().string(), true});
        continue;
      }
      throw Error(in, "no such file or folder");
    }
    if (files::is_directory(in) && corpus::is_root(in)) {
      // Each clip from its features (new_joint_vecs/) when there and not --from joints, else
      // from its joints (new_joints/).
      std::map<std::string, std::string> found;  // name -> file
      auto scan = [&](const char* sub, bool overwrite) {
        const std::string dir = (fs::path(in) / sub).string();
        if (!files::is_directory(dir)) return;
        for (const batch::Job& j : batch::plan({dir}, {}, "")) {
          if (j.input.find(".npy.") != std::string::npos) continue;
          const std::string name = strip_npy(j.output_rel);
          if (overwrite || !found.count(name)) found[name] = j.input;
        }
      };
      if (a.from != "joints") scan(corpus::kFeatureDir, true);
      if (a.from != "features") scan(corpus::kJointDir, false);
      for (const auto& [name, file] : found) add({file, name, false});
      // The split lists name the corpus's clips: in a corpus that holds most of them, one without
      // a file is a missing clip (a sample of a few clips beside the full lists is taken as is).
      std::set<std::string> listed, absent;
      for (const char* split : corpus::kSplits) {
        const std::string list = (fs::path(in) / (std::string(split) + ".txt")).string();
        if (!files::exists(list)) continue;
        for (const std::string& id : corpus::read_id_list(list))
          if (listed.insert(id).second && !found.count(id)) absent.insert(id);
      }
      if (!absent.empty() && 2 * absent.size() <= listed.size()) {
        const bool features = a.from == "features" ||
                              (a.from == "auto" &&
                               files::is_directory((fs::path(in) / corpus::kFeatureDir).string()));
        const char* sub = features ? corpus::kFeatureDir : corpus::kJointDir;
        for (const std::string& id : absent)
          add({(fs::path(in) / sub / (id + ".npy")).string(), id, true});
      } else if (!absent.empty() && !a.quiet) {
        std::fprintf(stderr,
                     "pipeline: note: %s holds %zu of the %zu clips its split lists name; taken "
                     "as a sample (the others are not reported missing)\n",
                     in.c_str(), listed.size() - absent.size(), listed.size());
      }
      continue;
    }
    for (const batch::Job& j : batch::plan({in}, {}, "")) {
      if (j.input.find(".npy.") != std::string::npos) continue;  // another command's sidecar
      add({j.input, strip_npy(j.output_rel), false});
    }
  }
  return clips;
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
  return s;
}

int run_pipeline(const PipelineArgs& args) {
  auto usage = [](const std::string& m) {
    std::fprintf(stderr, "h3d pipeline: error: %s\n", m.c_str());
    return 2;
  };
  PipelineArgs a = args;
  // --text: the seed's first stage, text -> motion, into OUT/generated/ (a HumanML3D root whose
  // joints, bones fixed, are mapped), smoothed along time as the seed does (sigma 2.5 frames).
  std::map<std::string, std::string> captions;
  if (!a.gen.texts.empty()) {
    a.gen.output = (fs::path(a.output) / "generated").string();
    a.gen.quiet = a.quiet;
    std::vector<std::pair<std::string, std::string>> made;
    if (generate_root(a.gen, &made) != 0) return 2;
    for (const auto& [id, text] : made) captions[id] = text;
    a.inputs.push_back(a.gen.output);
    if (a.from == "auto") a.from = "joints";
    if (a.smooth < 0) a.smooth = 2.5;
  }
  if (a.smooth < 0) a.smooth = 0;
  if (a.inputs.empty()) return usage("no inputs (give files, folders or roots, or --text)");
  const mapper::RobotModel& model = mapper::RobotModel::nao();
  const std::size_t dof = model.dof();

  // The mapper.
  const bool use_net = a.method == "net";
  std::unique_ptr<mapper::AngleNet> net;
  std::string mode = a.mode.empty() ? "heading" : a.mode;
  mapper::MappingSetup setup;
  setup.use_net = use_net;
  try {
    if (use_net) {
      net = std::make_unique<mapper::AngleNet>(
          mapper::AngleNet::load(mapper::resolve_model_path(a.model_path)));
      if (static_cast<std::size_t>(net->outputs()) != dof)
        return usage("the model has " + std::to_string(net->outputs()) + " outputs, the robot " +
                     std::to_string(dof) + " joints");
      if (a.mode.empty()) mode = net->info().spec_mode;
      setup.net = net.get();
      setup.refine_iterations = a.refine;
    } else {
      setup.ik.method = mapper::parse_ik_method(a.method);
      setup.ik.max_iterations = a.max_iterations;
      std::string why;
      if (!setup.ik.IsValid(&why)) return usage(why);
    }
  } catch (const Error& e) {
    return usage(e.what());
  }
  mapper::SpecOptions so;
  mapper::parse_spec_mode(mode, &so.mode);

  // Conversion, export, report.
  converters::ClipOptions clip_opt;
  clip_opt.to = converters::Target::kJoints;
  clip_opt.length = a.length;
  clip_opt.smooth_sigma = a.smooth;
  validate::ExportOptions eo;
  eo.rate_ms = a.rate_ms;
  eo.blend_in_s = eo.blend_out_s = a.blend_s;
  std::vector<validate::ExportFormat> formats;
  std::unique_ptr<validate::ClipExporter> exporter;
  std::vector<Clip> clips;
  try {
    if (!a.denorm.empty()) clip_opt.denorm = corpus::load_normalization(a.denorm[0], a.denorm[1]);
    for (const std::string& f : a.formats) formats.push_back(validate::parse_export_format(f));
    std::string why;
    if (!eo.IsValid(&why)) return usage(why);
    exporter = std::make_unique<validate::ClipExporter>(model, eo);
    clips = plan_clips(a);
  } catch (const Error& e) {
    return usage(e.what());
  }
  if (clips.empty()) return usage("no .npy files found in the inputs");
  validate::MetricsOptions mo;
  mo.model = &model;
  mo.spec = so;
  const mapper::SelfCollision collision(model, mo.collision_exclude_m);  // one for every clip
  mo.collision = &collision;
  validate::ReportOptions ro;
  if (!captions.empty()) {
    ro.extra_headers.push_back("caption");
    for (const Clip& c : clips) {
      const auto it = captions.find(c.name);
      ro.extra_cells[c.name].push_back(it == captions.end() ? "" : it->second);
    }
    ro.extra_note = "Clips generated from the captions (h3d generate, OUT/generated/).";
  }
  ro.figures = !a.no_figures;
  ro.animation = a.animation;
  ro.per_frame_json = a.per_frame;
  const std::string report_dir = (fs::path(a.output) / kReportDir).string();

  // Jobs: the main output of a clip is its angle file, written last (so its presence means the
  // clip's report page and controller clips are there too: a rerun skips it).
  std::vector<batch::Job> jobs;
  std::map<std::string, std::size_t> slot;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    const std::string rel = std::string(kAnglesDir) + "/" + clips[i].name + ".npy";
    slot[rel] = i;
    jobs.push_back({clips[i].input, rel});
  }
  // One machine's share of a corpus split over several (--shard K/N: the stable hash of the angle
  // file's path, as h3d convert and h3d map split): its clips and their files only; the corpus
  // page needs every clip, so a run without --shard writes it (measuring the clips done here
  // from their files).
  if (!a.shard.empty()) {
    try {
      const auto [k, n] = batch::parse_shard(a.shard);
      jobs = batch::shard(jobs, k, n);
    } catch (const Error& e) {
      return usage(e.what());
    }
  }

  const int threads = batch::thread_count(a.jobs);
  struct Worker {
    std::unique_ptr<mapper::ClipMapper> mapper;
    converters::ClipWorkspace clip;
    converters::ClipOutput decoded;
    std::vector<double> spec, q;
    mapper::IkClipSummary summary;
    npy::Array<double> angles;
    std::vector<char> file;
  };
  std::vector<Worker> workers(static_cast<std::size_t>(threads));
  try {
    for (Worker& w : workers) w.mapper = std::make_unique<mapper::ClipMapper>(model, setup);
  } catch (const Error& e) {
    return usage(e.what());
  }
  std::vector<validate::ClipEntry> entries(clips.size());

  // Reads a clip's human motion (features decoded, or joints) into in.joints, in.spec.
  auto read_human = [&](const Clip& c, Worker& w, validate::ClipInput& in) {
    if (c.missing) throw Error(c.input, "missing: the file does not exist");
    npy::load(c.input, w.clip.input, w.clip.file);
    std::size_t T = 0;
    try {
      T = converters::convert_human_clip(clip_opt, w.clip, w.decoded,
                       "(T, 263) HumanML3D features or (T, 22, 3) joints");
    } catch (const Error& e) {
      if (e.file().empty()) throw Error(c.input, e.what());
      throw;
    }
    in.name = c.name;
    in.frames = T;
    in.fps = 20;
    in.joints.assign(w.clip.joints.begin(), w.clip.joints.begin() + static_cast<long>(T * 66));
    in.spec.resize(T * 28);
    mapper::SpecReport rep;
    mapper::limb_spec(in.joints.data(), T, so, in.spec.data(), &rep);
    in.warnings = w.decoded.warnings;
    for (const auto& m : rep.warnings()) in.warnings.push_back(m);
  };

  std::ostringstream cmd;
  cmd << "pipeline --method " << a.method << " --mode " << mode << " --format "
      << join(a.formats, ",");
  batch::RunOptions run;
  run.output = a.output;
  run.threads = a.jobs;
  run.quiet = a.quiet;
  run.skip_existing = !a.restart;
  run.sync = a.sync;
  run.shard = a.shard;
  run.command = cmd.str();
  run.label = "pipeline";
  batch::Summary s = batch::run(run, jobs, [&](const batch::Job& job, int wi, batch::Output& out) {
    Worker& w = workers[static_cast<std::size_t>(wi)];
    const std::size_t idx = slot.at(job.output_rel);
    const Clip& c = clips[idx];
    // convert, spec
    validate::ClipInput in;
    read_human(c, w, in);
    const std::size_t T = in.frames;
    // map
    w.q.assign(T * dof, 0.0);
    w.mapper->map(in.spec.data(), T, w.q.data(), w.summary);
    out.shape = {T, dof};
    out.data.resize(T * dof);
    in.angles.resize(T * dof);
    for (std::size_t t = 0; t < T; ++t)
      for (std::size_t i = 0; i < dof; ++i) {
        const Eigen::Index k = static_cast<Eigen::Index>(i);
        const float f = mapper::angle_within(w.q[t * dof + i], model.lower()[k], model.upper()[k]);
        out.data[t * dof + i] = f;
        in.angles[t * dof + i] = f;  // the report measures the angles as written
      }
    out.extras.emplace_back(".ik.json", w.mapper->summary_json(w.summary, mode));
    // report
    const validate::ClipMetrics m = validate::compute_clip_metrics(in, mo);
    validate::ClipReportFiles rf = validate::render_clip_report(in, m, ro, &model);
    // export
    const validate::ControllerClip cc = exporter->make(in.angles.data(), T);
    std::vector<std::pair<std::string, std::string>> files;  // (path, bytes)
    for (const auto& [rel, bytes] : rf.files)
      files.emplace_back((fs::path(report_dir) / rel).string(), bytes);
    const std::string clip_base = (fs::path(a.output) / kClipsDir / c.name).string();
    for (std::size_t k = 0; k < formats.size(); ++k) {
      const std::string path = clip_base + validate::export_extension(formats[k]);
      files.emplace_back(path, validate::clip_bytes(cc, formats[k]));
      if (formats[k] == validate::ExportFormat::kNpy)
        files.emplace_back(path + ".json", validate::clip_sidecar_json(cc, eo, c.input));
    }
    if (!a.no_joints) {
      std::string image;
      npy::encode(w.decoded.shape, w.decoded.data.data(), image);
      files.emplace_back((fs::path(a.output) / corpus::kJointDir / (c.name + ".npy")).string(),
                         image);
    }
    std::vector<std::string> written;
    try {
      for (const auto& [path, bytes] : files) {
        files::write_atomic(path, bytes, a.sync);
        written.push_back(path);
      }
    } catch (...) {
      for (const std::string& p : written) std::remove(p.c_str());
      throw;
    }
    out.warnings = m.summary.warnings;
    for (const std::string& wm : cc.warnings) out.warnings.push_back("export: " + wm);
    entries[idx] = validate::ok_entry(m, rf.page, std::move(rf.summary_text));
  });

  // Clips done by an earlier run: measured again from their angle files (no figures redrawn).
  std::vector<std::size_t> redo;
  for (std::size_t i = 0; i < s.results.size(); ++i)
    if (s.results[i].status == batch::Result::Status::kSkipped) redo.push_back(i);
  if (!redo.empty() && a.shard.empty()) {
    if (!a.quiet)
      std::fprintf(stderr, "pipeline: %zu clips done by an earlier run: measuring them again\n",
                   redo.size());
    batch::parallel_for(redo.size(), threads, [&](std::size_t r, int wi) {
      const std::size_t i = redo[r];
      const std::size_t idx = slot.at(jobs[i].output_rel);
      Worker& w = workers[static_cast<std::size_t>(wi)];
      const std::string angles = (fs::path(a.output) / jobs[i].output_rel).string();
      try {
        validate::ClipInput in;
        read_human(clips[idx], w, in);
        npy::load(angles, w.angles, w.file);
        if (w.angles.shape != std::vector<std::size_t>{in.frames, dof})
          throw Error(angles, "shape " + npy::shape_str(w.angles.shape) + " does not match the " +
                                  std::to_string(in.frames) + " frames of " + clips[idx].input +
                                  " (rerun with --restart)");
        in.angles = w.angles.data;
        const validate::ClipMetrics m = validate::compute_clip_metrics(in, mo);
        entries[idx] = validate::ok_entry(m, validate::clip_page_path(clips[idx].name));
        s.results[i].frames = in.frames;
      } catch (const Error& e) {
        s.results[i].status = batch::Result::Status::kFailed;
        s.results[i].error = e.what();
      } catch (const std::bad_alloc&) {
        s.results[i].status = batch::Result::Status::kFailed;
        s.results[i].error = clips[idx].input + ": out of memory";
      }
    });
  }
  for (std::size_t i = 0; i < s.results.size(); ++i) {
    const batch::Result& r = s.results[i];
    const std::size_t idx = slot.at(jobs[i].output_rel);
    if (r.status == batch::Result::Status::kOk || r.status == batch::Result::Status::kSkipped)
      continue;
    entries[idx] =
        validate::failed_entry(clips[idx].name, r.status == batch::Result::Status::kFailed
                                                    ? r.error
                                                    : std::string("not run (interrupted)"));
  }
  int rc = 0;
#ifdef H3D_WITH_SIM
  if (!a.sim.empty() && a.shard.empty()) {
    // The clips played on the simulated NAO (h3d sim eval), its figures as columns of the page.
    sim::EvalArgs ea;
    ea.policy = a.sim;
    ea.clips = {(fs::path(a.output) / kAnglesDir).string()};
    ea.output = (fs::path(a.output) / "sim").string();
    ea.episodes = a.sim_episodes;
    ea.threads = a.jobs;
    ea.quiet = a.quiet;
    if (run_sim_eval(ea) != 2) {
      try {
        const std::string text = files::read_text((fs::path(ea.output) / "eval.json").string());
        const nlohmann::json j = nlohmann::json::parse(text);
        for (const char* h : {"sim falls", "sim joint error (rad)", "sim stood (s)"})
          ro.extra_headers.push_back(h);
        for (const auto& c : j.at("clips")) {
          const auto jerr = c.at("joint_error_rad");
          char err[32] = "", stood[32];
          if (jerr.is_number()) std::snprintf(err, sizeof err, "%.4f", jerr.get<double>());
          std::snprintf(stood, sizeof stood, "%.2f", c.at("stood_s").get<double>());
          auto& cells = ro.extra_cells[c.at("name").get<std::string>()];
          if (!captions.empty() && cells.empty()) cells.push_back("");
          for (const std::string& v : {std::to_string(c.at("falls").get<int>()) + "/" +
                                           std::to_string(c.at("episodes").get<int>()),
                                       std::string(err), std::string(stood)})
            cells.push_back(v);
        }
        ro.extra_note += std::string(ro.extra_note.empty() ? "" : " ") +
                         "The sim columns: each clip played on the simulated NAO (policy " +
                        validate::html_escape(j.value("policy", a.sim)) +
                        ", randomisation on); details in <a href=\"../sim/eval.html\">sim/eval.html</a>.";
      } catch (const std::exception& e) {
        std::fprintf(stderr, "h3d pipeline: --sim: %s\n", e.what());
        rc = 1;
      }
    } else {
      rc = 1;
    }
  }
#endif
  validate::CorpusMetrics totals;
  if (a.shard.empty()) {
    try {
      totals = validate::write_corpus_report(report_dir, entries, ro, a.sync);
    } catch (const Error& e) {
      std::fprintf(stderr, "h3d pipeline: error: %s\n", e.what());
      rc = 1;
    }
  } else if (!a.quiet) {
    std::fprintf(stderr,
                 "pipeline: shard %s: the corpus page is written by a run without --shard, once "
                 "every shard is done\n",
                 a.shard.c_str());
  }
  std::string shard_file = a.shard;
  std::replace(shard_file.begin(), shard_file.end(), '/', '-');
  const std::string summary_path =
      !a.summary.empty() ? a.summary
      : a.shard.empty()
          ? (fs::path(a.output) / "summary.json").string()
          : (fs::path(a.output) / "summaries" / ("shard-" + shard_file + ".json")).string();
  try {
    files::write_atomic(summary_path, s.to_json(), a.sync);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d pipeline: error: %s\n", e.what());
    rc = 1;
  }
  if (a.quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
  std::fputs(batch::summary_line(s).c_str(), stderr);
  if (totals.ok > 0)
    std::fprintf(stderr,
                 "mean over %zu frames of %zu clips: NPR %.4g (L_trans %.4g, L_quat %.4g deg); "
                 "worst clip %s\n",
                 totals.frames, totals.ok, totals.npr.total, totals.npr.trans, totals.npr.quat,
                 totals.worst_clip.c_str());
  if (a.shard.empty())
    std::printf("report: %s/index.html\n", report_dir.c_str());
  else
    std::printf("summary: %s\n", summary_path.c_str());
  const bool all_ok =
      s.count(batch::Result::Status::kFailed) == 0 && s.count(batch::Result::Status::kNotRun) == 0;
  return rc != 0 || !all_ok ? 1 : 0;
}

}  // namespace

void add_pipeline(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<PipelineArgs>();
  CLI::App* c = app.add_subcommand(
      "pipeline",
      "The main job: HumanML3D features or joints -> NAO. Per clip: convert (features decoded),\n"
      "spec, map (the angle signal network by default), report and export; then the corpus\n"
      "page. INPUT: (T,263) features or (T,22,3) joints; files, folders or HumanML3D roots\n"
      "(new_joint_vecs/ read, else new_joints/; ids of the split lists without a file are\n"
      "missing clips). Writes OUT/new_joints/NAME.npy (the decoded joints), "
      "OUT/nao_angles/NAME.npy\n"
      "(+ .ik.json, as h3d map), OUT/clips/NAME.npy (+ .npy.json; controller clips, as h3d "
      "export),\n"
      "OUT/report/ (index.html, metrics.json, a page per clip, as h3d report) and\n"
      "OUT/summary.json. Resumable: clips whose angle file exists are not redone (--restart "
      "redoes\n"
      "them). A damaged or missing input is listed with its error in the report and the summary;\n"
      "the others go on. Exit 0 all done, 1 some failed, 2 usage error.");
  c->add_option("inputs", a->inputs, "Input files, folders or HumanML3D roots (or none, with --text)");
  c->add_option("--text", a->gen.texts,
                "Generate a clip from this caption first (repeat for several): h3d generate's\n"
                "clips in OUT/generated/, their joints mapped, smoothed with sigma 2.5 unless\n"
                "--smooth is given, the captions in the report");
  c->add_option("--generator", a->gen.model, "--text: the generator file (default: the bundled one)");
  c->add_option("--gen-frames", a->gen.frames, "--text: frames per generated clip (default 120)");
  c->add_option("--gen-samples", a->gen.samples, "--text: samples per caption (default 1)");
  c->add_option("--gen-steps", a->gen.steps, "--text: sampling steps (default: the model's)");
  c->add_option("--gen-seed", a->gen.seed, "--text: seed (default 1)");
  c->add_option("--gen-guidance", a->gen.guidance, "--text: classifier-free guidance (default: the model's)");
  c->add_option("-o,--output", a->output, "Output folder")->required();
  c->add_option("--method", a->method,
                "net (default: the angle signal network), nlopt or ceres (per-frame IK)")
      ->check(CLI::IsMember({"net", "nlopt", "ceres"}));
  c->add_option(
      "--model", a->model_path,
      "--method net: the model file, or default (the bundled data/nao/angle_net.npz) or fast (the "
      "bundled data/nao/angle_net_fast.npz)");
  c->add_option("--refine", a->refine,
                "--method net: refine each frame by up to N IK evaluations started from the "
                "network's angles (default 0: the network alone)")
      ->check(CLI::NonNegativeNumber);
  c->add_option(
       "--mode", a->mode,
       "Human limb specification: heading, paper (the seed's) or robust (default: the mode "
       "the network was trained on; heading for the IK)")
      ->check(CLI::IsMember({"heading", "paper", "robust"}));
  c->add_option("--from", a->from,
                "HumanML3D roots: read features (new_joint_vecs/), joints (new_joints/) or auto "
                "(features when there, default)")
      ->check(CLI::IsMember({"auto", "features", "joints"}));
  c->add_option("--max-iterations", a->max_iterations,
                "nlopt/ceres: iterations per limb group and start (default 200)")
      ->check(CLI::PositiveNumber);
  c->add_option("--denorm", a->denorm, "MEAN.npy STD.npy: denormalise feature inputs")->expected(2);
  c->add_option("--length", a->length, "Keep the first N input frames (0 = all)");
  c->add_option("--smooth", a->smooth,
                "Gaussian smoothing of the joints along time, sigma in frames (the seed: 2.5;\n"
                "default 0, or 2.5 with --text)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--format", a->formats,
                "Controller clip formats, comma-separated: npy (default), csv, json, naoqi, ros2")
      ->delimiter(',')
      ->check(CLI::IsMember({"npy", "csv", "json", "naoqi", "ros2"}));
  c->add_option("--rate-ms", a->rate_ms, "Control cycle of the clips, ms (default 12)")
      ->check(CLI::PositiveNumber);
  c->add_option("--blend-s", a->blend_s,
                "Blend from and to the default pose, s (default 3; longer where the speed limits "
                "need it)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--no-figures", a->no_figures, "No PNG figures in the report");
#ifdef H3D_WITH_SIM
  c->add_flag("--sim{default}", a->sim,
              "Also play every clip on the simulated NAO (h3d sim eval: OUT/sim/) and add its\n"
              "falls and joint error to the report; --sim=POLICY for another policy (a run,\n"
              "a policy file, none for open loop)");
  c->add_option("--sim-episodes", a->sim_episodes, "Episodes per clip with --sim (default 1)")
      ->check(CLI::Range(1, 1000));
#endif
  c->add_flag("--animation", a->animation, "Also an animated GIF per clip");
  c->add_flag("--per-frame", a->per_frame,
              "Each clip's report metrics.json with its per-frame series (angles, velocities, "
              "specs, errors, contacts: about 2 KB a frame; default: the clip's figures only, as "
              "h3d report --no-per-frame)");
  c->add_flag("--no-joints", a->no_joints, "Do not write OUT/new_joints/");
  c->add_flag("--restart", a->restart, "Redo every clip (default: skip clips already done)");
  c->add_option("-j,--jobs", a->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a->quiet, "No progress display");
  c->add_option("--summary", a->summary,
                "The JSON summary (default OUT/summary.json; with --shard "
                "OUT/summaries/shard-K-N.json)");
  c->add_option("--shard", a->shard,
                "K/N: this machine's share of the clips (0 <= K < N; the split of h3d convert and "
                "h3d map). The corpus page is left to a last run without --shard (see "
                "docs/scale-out.md)");
  c->add_flag("--sync", a->sync, "Flush every file to disk before it is put in place");
  reg.push_back({c, [a]() { return run_pipeline(*a); }});
}

}  // namespace h3d::cli
