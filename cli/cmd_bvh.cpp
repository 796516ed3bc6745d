// h3d bvh import | export: motion capture (BVH, FBX, ...) <-> HumanML3D joints and features.

#include <cstdio>
#include <memory>

#include "cli/commands.hpp"
#include "converters/mocap_job.hpp"
#include "formats/error.hpp"

namespace h3d::cli {

namespace {

struct CommonArgs {
  std::vector<std::string> inputs;
  std::string output, summary, shard;
  bool quiet = false, skip = false, sync = false;
  int jobs = 0;
};

void add_common(CLI::App* c, CommonArgs& a) {
  c->add_option("-j,--jobs", a.jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a.quiet, "No progress display");
  c->add_option("--summary", a.summary, "Write a JSON summary of every file here");
  c->add_flag("--skip-existing", a.skip,
              "Skip inputs whose output exists (resume an interrupted run)");
  c->add_option("--shard", a.shard, "K/N: process only the stable K-th of N parts (0 <= K < N)");
  c->add_flag("--sync", a.sync, "Flush every output to disk before it is put in place");
}

converters::MocapRun run_of(const CommonArgs& a) {
  converters::MocapRun r;
  r.inputs = a.inputs;
  r.output = a.output;
  r.threads = a.jobs;
  r.quiet = a.quiet;
  r.skip_existing = a.skip;
  r.sync = a.sync;
  r.shard = a.shard;
  r.summary_path = a.summary;
  r.command_line = joined_command_line();
  return r;
}

int finish(const batch::Summary& s, const CommonArgs& a) {
  if (a.quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
  std::fputs(batch::summary_line(s).c_str(), stderr);
  std::printf("outputs in %s\n", a.output.c_str());
  const bool all_ok =
      s.count(batch::Result::Status::kFailed) == 0 && s.count(batch::Result::Status::kNotRun) == 0;
  return all_ok ? 0 : 1;
}

struct ImportArgs : CommonArgs {
  std::string to = "joints", map = "auto", units = "auto", up = "auto", resample = "interp",
              first = "auto";
  std::vector<std::string> fixes;
  double fps = 20, feet = 0.002;
  bool flat = false, show_map = false;
};

struct ExportArgs : CommonArgs {
  std::string units = "cm", order = "ZXY";
  double fps = 20;
};

int run_import(const ImportArgs& a) {
  const char* me = "h3d bvh import";
  converters::MocapImportJob job;
  job.run = run_of(a);
  job.to = a.to == "features" ? converters::Target::kFeatures : converters::Target::kJoints;
  job.flat = a.flat;
  job.encode.feet_threshold = a.feet;
  converters::apply_encode_fixes(a.fixes, job.encode);
  converters::ImportOptions& io = job.import;
  io.fps = a.fps;
  io.decimate = a.resample == "decimate";
  io.up = a.up == "auto" ? 0 : a.up[0];
  io.first_frame = a.first == "keep"   ? converters::ImportOptions::FirstFrame::kKeep
                   : a.first == "drop" ? converters::ImportOptions::FirstFrame::kDrop
                                       : converters::ImportOptions::FirstFrame::kAuto;
  std::vector<batch::Job> jobs;
  try {
    if (a.units != "auto") io.units = converters::parse_units(a.units);
    io.maps = converters::resolve_joint_maps(a.map, &io.auto_select);
    std::string why;
    if (!io.IsValid(&why)) throw Error(why);
    if (!a.show_map && a.output.empty()) throw Error("-o,--output is required");
    if (!a.shard.empty()) batch::parse_shard(a.shard);
    jobs = converters::plan_mocap_import(job);
    if (jobs.empty()) {
      std::fprintf(stderr, "%s: error: no motion files (.bvh .fbx .dae .gltf .glb) in the inputs\n",
                   me);
      return 2;
    }
  } catch (const Error& e) {
    std::fprintf(stderr, "%s: error: %s\n", me, e.what());
    return 2;
  }
  if (a.show_map) {  // a dry run: how each file would be imported
    int rc = 0;
    for (const batch::Job& j : jobs) {
      try {
        const converters::ImportedMotion m = converters::import_motion(j.input, io);
        const converters::ImportReport& r = m.report;
        std::printf("%s: map %s, units %s (%g m), up %c, %g fps -> %zu frames at %g fps%s\n",
                    j.input.c_str(), r.map.c_str(), r.units_name.c_str(), r.units, r.up,
                    r.source_fps, m.frames, io.fps, r.dropped_first ? ", frame 0 dropped" : "");
        const converters::Skeleton& sk = converters::Skeleton::humanml3d();
        for (std::size_t k = 0; k < sk.joints(); ++k)
          std::printf("  %-15s %s\n", sk.names[k].c_str(), r.matched[k].c_str());
        for (const auto& n : r.notes) std::printf("  note: %s\n", n.c_str());
        for (const auto& w : r.warnings) std::printf("  warning: %s\n", w.c_str());
      } catch (const Error& e) {
        std::printf("failed: %s\n", e.what());
        rc = 1;
      }
    }
    return rc;
  }
  return finish(converters::run_mocap_import(job, std::move(jobs)), a);
}

int run_export(const ExportArgs& a) {
  const char* me = "h3d bvh export";
  converters::BvhExportJob job;
  job.run = run_of(a);
  job.bvh.fps = a.fps;
  job.bvh.order = a.order;
  std::vector<batch::Job> jobs;
  try {
    job.bvh.units = converters::parse_units(a.units);
    std::string why;
    if (!job.bvh.IsValid(&why)) throw Error(why);
    if (!a.shard.empty()) batch::parse_shard(a.shard);
    jobs = converters::plan_bvh_export(job);
    if (jobs.empty()) {
      std::fprintf(stderr, "%s: error: no .npy files found in the inputs\n", me);
      return 2;
    }
  } catch (const Error& e) {
    std::fprintf(stderr, "%s: error: %s\n", me, e.what());
    return 2;
  }
  return finish(converters::run_bvh_export(job, std::move(jobs)), a);
}

}  // namespace

void add_bvh(CLI::App& app, Registry& reg) {
  CLI::App* bvh = app.add_subcommand(
      "bvh",
      "Motion capture <-> HumanML3D: 'import' BVH/FBX/COLLADA/glTF clips as 22-joint clips or "
      "features,\n'export' 22-joint clips as BVH. Exit 0 all done, 1 some inputs failed, 2 usage "
      "error.");
  bvh->require_subcommand(1);

  auto ia = std::make_shared<ImportArgs>();
  CLI::App* im = bvh->add_subcommand(
      "import",
      "Import motion capture (BVH, and FBX, COLLADA, glTF through assimp) to HumanML3D.\n"
      "Every frame is evaluated to global positions (keys interpolated: linear, slerp), mapped "
      "onto the 22\nHumanML3D joints with a joint map, converted to metres and Y up, resampled to "
      "20 fps and, with\n--to features, encoded. OUT becomes a HumanML3D root: new_joints/NAME.npy "
      "(T,22,3) float32, or\nnew_joint_vecs/NAME.npy (T-1,263) with its decoding in "
      "new_joints/. INPUT is files or folders\n(every .bvh .fbx .dae .gltf .glb below, relative "
      "paths kept). Exit 0 all imported, 1 some failed,\n2 usage error.");
  im->add_option("inputs", ia->inputs, "Motion files or folders")->required();
  im->add_option("-o,--output", ia->output, "Output folder (a HumanML3D root)");
  im->add_option("--to", ia->to, "joints (default) or features")
      ->check(CLI::IsMember({"joints", "features"}));
  im->add_option("--map", ia->map,
                 "Joint map: auto (default: the built-in map that fits, reported), a built-in "
                 "one (bandai, cmu,\nlafan, mixamo, smpl), or a map file (docs/bvh.md: joint maps)");
  im->add_option("--units", ia->units,
                 "Source units: auto (default: guessed from the leg length), m, cm, mm, in, ft, "
                 "cmu (CMU BVH:\n0.0254/0.45 m), or metres per unit");
  im->add_option("--up", ia->up, "Source up axis: auto (default), y or z (z: turned to Y up)")
      ->check(CLI::IsMember({"auto", "y", "z"}));
  im->add_option("--fps", ia->fps, "Output frame rate (default 20, HumanML3D's)")
      ->check(CLI::PositiveNumber);
  im->add_option("--resample", ia->resample,
                 "interp (default: sample at t0 + n/20 s, interpolating the keys) or decimate "
                 "(the reference's\nevery int(src_fps/20)-th frame; the same frames when the "
                 "ratio is whole)")
      ->check(CLI::IsMember({"interp", "decimate"}));
  im->add_option("--first-frame", ia->first,
                 "auto (default: drop an added reference pose, e.g. the cgspeed CMU T-pose), "
                 "keep or drop")
      ->check(CLI::IsMember({"auto", "keep", "drop"}));
  im->add_flag("--flat", ia->flat, "Write OUT/NAME.npy instead of a HumanML3D root");
  im->add_flag("--show-map", ia->show_map,
               "Print how each input would be imported (map, units, up axis) and write nothing");
  im->add_option("--feet-threshold", ia->feet,
                 "Foot-contact threshold of the encoder (m^2 per frame)")
      ->check(CLI::NonNegativeNumber);
  im->add_option("--fix", ia->fixes,
                 "Encoder quirk to correct (as h3d convert): ik-hips, first-root")
      ->check(CLI::IsMember(converters::kEncodeFixes));
  add_common(im, *ia);
  reg.push_back({im, [ia]() { return run_import(*ia); }});

  auto ea = std::make_shared<ExportArgs>();
  CLI::App* ex = bvh->add_subcommand(
      "export",
      "Export 22-joint HumanML3D clips as BVH: the HumanML3D skeleton in a T-pose rest with the "
      "clip's bone\nlengths, root positions and joint rotations by inverse kinematics on the "
      "positions; it re-imports\n(h3d bvh import) to the same positions. JOINTS is (T,22,3) or "
      "(T,66) .npy files, (T,263) features\n(decoded first), folders or HumanML3D roots "
      "(new_joints/ read); each becomes OUT/NAME.bvh.\nExit 0 all exported, 1 some failed, 2 "
      "usage error.");
  ex->add_option("inputs", ea->inputs, "Joint clips, folders or HumanML3D roots")->required();
  ex->add_option("-o,--output", ea->output, "Output folder")->required();
  ex->add_option("--fps", ea->fps, "Frame rate written in the file (default 20; no resampling)")
      ->check(CLI::PositiveNumber);
  ex->add_option("--units", ea->units, "BVH units: cm (default) or m (or mm, in, metres per unit)");
  ex->add_option("--order", ea->order, "Rotation channel order (default ZXY; any of XYZ ... ZYX)")
      ->check(CLI::IsMember({"XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"}, CLI::ignore_case));
  add_common(ex, *ea);
  reg.push_back({ex, [ea]() { return run_export(*ea); }});
}

}  // namespace h3d::cli
