// h3d export: NAO joint angles at the motion's rate (h3d map's (T,21) output) -> controller clips at
// the robot's control cycle (.npy + sidecar, CSV, JSON, NAOqi angleInterpolation lists, ROS 2
// JointTrajectory YAML), within the limits and speed limits, blended from and to the default pose.

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/robot_model.hpp"
#include "validate/export.hpp"

namespace h3d::cli {

namespace {

struct ExportArgs {
  std::vector<std::string> inputs;
  std::string output, summary, shard, urdf;
  std::string format = "npy", interp = "pchip", speed = "strictest";
  bool quiet = false, skip = false, sync = false;
  int jobs = 0;
  double rate_ms = 12, fps = 20, blend_s = 3, blend_in_s = -1, blend_out_s = -1,
         velocity_scale = 1;
  int seed_upsample = 8;
};

int run_export(const ExportArgs& a) {
  auto usage = [](const std::string& m) {
    std::fprintf(stderr, "h3d export: error: %s\n", m.c_str());
    return 2;
  };
  validate::ExportOptions opt;
  validate::ExportFormat format = validate::ExportFormat::kNpy;
  std::unique_ptr<mapper::RobotModel> owned;
  const mapper::RobotModel* model = nullptr;
  std::unique_ptr<validate::ClipExporter> exporter;
  std::vector<batch::Job> jobs;
  try {
    format = validate::parse_export_format(a.format);
    opt.interp = validate::parse_export_interp(a.interp);
    opt.speed_limits = validate::parse_speed_limits(a.speed);
    opt.rate_ms = a.rate_ms;
    opt.input_fps = a.fps;
    opt.blend_in_s = a.blend_in_s >= 0 ? a.blend_in_s : a.blend_s;
    opt.blend_out_s = a.blend_out_s >= 0 ? a.blend_out_s : a.blend_s;
    opt.velocity_scale = a.velocity_scale;
    opt.seed_upsample = a.seed_upsample;
    std::string why;
    if (!opt.IsValid(&why)) return usage(why);
    if (a.urdf.empty()) {
      model = &mapper::RobotModel::nao();
    } else {
      mapper::LoadOptions lo;
      lo.load_meshes = false;  // limits only
      owned = std::make_unique<mapper::RobotModel>(
          mapper::RobotModel::from_urdf_file(a.urdf, mapper::JointMap::nao(), lo));
      model = owned.get();
    }
    exporter = std::make_unique<validate::ClipExporter>(*model, opt);
    if (!a.shard.empty()) batch::parse_shard(a.shard);
    // h3d map writes a HumanML3D root's clips to nao_angles/: read from there, write to OUT.
    jobs = batch::plan(a.inputs, {"nao_angles", ""}, "", nullptr, {".npy"},
                       validate::export_extension(format));
  } catch (const Error& e) {
    return usage(e.what());
  }
  if (jobs.empty()) return usage("no .npy files found in the inputs");

  const int threads = batch::thread_count(a.jobs);
  struct Worker {
    npy::Array<double> in;
    std::vector<char> file;
  };
  std::vector<Worker> workers(static_cast<std::size_t>(threads));
  batch::RunOptions ro;
  ro.output = a.output;
  ro.threads = a.jobs;
  ro.quiet = a.quiet;
  ro.skip_existing = a.skip;
  ro.sync = a.sync;
  ro.shard = a.shard;
  ro.summary_path = a.summary;
  char rate[32];
  std::snprintf(rate, sizeof rate, "%g", a.rate_ms);
  ro.command = "export --format " + a.format + " --interp " + a.interp + " --rate-ms " + rate;
  ro.label = "export";
  const batch::Summary s =
      batch::run(ro, std::move(jobs), [&](const batch::Job& j, int wi, batch::Output& out) {
        Worker& w = workers[static_cast<std::size_t>(wi)];
        npy::load(j.input, w.in, w.file);
        const validate::ControllerClip clip =
            exporter->make_from_array(w.in.shape, w.in.data.data());
        out.shape = {clip.rows, clip.names.size()};
        if (format == validate::ExportFormat::kNpy) {
          out.data = clip.angles;
          out.extras.emplace_back(".json", validate::clip_sidecar_json(clip, opt, j.input));
        } else {
          out.bytes = validate::clip_bytes(clip, format);
        }
        out.warnings = clip.warnings;
      });
  if (a.quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
  std::fputs(batch::summary_line(s).c_str(), stderr);
  std::printf("outputs in %s\n", a.output.c_str());
  const bool all_ok =
      s.count(batch::Result::Status::kFailed) == 0 && s.count(batch::Result::Status::kNotRun) == 0;
  return all_ok ? 0 : 1;
}

}  // namespace

void add_export(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<ExportArgs>();
  CLI::App* c = app.add_subcommand(
      "export",
      "Controller clips for NAO: joint angles at the motion's rate (h3d map's (T,21) output, files,\n"
      "folders, or roots with nao_angles/) resampled to the control cycle (12 ms), within the joint\n"
      "limits and speed limits, RHipYawPitch = LHipYawPitch, blended from and back to the default\n"
      "pose. OUT/NAME.npy ((N,26) float32, NAOqi's joint order) + NAME.npy.json, NAME.csv,\n"
      "NAME.json, NAME.naoqi.json (ALMotion angleInterpolation lists) or NAME.yaml (ROS 2\n"
      "JointTrajectory). Exit 0 all done, 1 some failed, 2 usage error.");
  c->add_option("inputs", a->inputs, "Input files, folders or roots with nao_angles/")->required();
  c->add_option("-o,--output", a->output, "Output folder")->required();
  c->add_option("--format", a->format,
                "npy (default; with a JSON sidecar), csv, json, naoqi, ros2")
      ->check(CLI::IsMember({"npy", "csv", "json", "naoqi", "ros2"}));
  c->add_option("--rate-ms", a->rate_ms, "Control cycle in ms (default 12, NAO's)")
      ->check(CLI::PositiveNumber);
  c->add_option("--fps", a->fps, "Rate of the input angles (default 20, HumanML3D's)")
      ->check(CLI::PositiveNumber);
  c->add_option("--blend-s", a->blend_s,
                "Blend from the default pose and back to it, s each (default 3; extended when the "
                "speed limits need more; 0 = the fastest they allow)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--blend-in-s", a->blend_in_s, "The blend in alone (default: --blend-s)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--blend-out-s", a->blend_out_s, "The blend out alone (default: --blend-s)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--interp", a->interp,
                "pchip (default: shape-preserving cubic, cannot overshoot the limits; minimum-jerk "
                "blends), linear, or seed (the seed's export: linear blend in, 8x linear upsampling "
                "sampled at the cycle)")
      ->check(CLI::IsMember({"pchip", "linear", "seed"}));
  c->add_option("--speed-limits", a->speed,
                "strictest (default: the lower of the URDF's and the seed's actuator table, per "
                "joint), urdf, actuator")
      ->check(CLI::IsMember({"strictest", "urdf", "actuator"}));
  c->add_option("--velocity-scale", a->velocity_scale,
                "Fraction of the speed limits to use, in (0, 1] (default 1)");
  c->add_option("--seed-upsample", a->seed_upsample,
                "--interp seed: the upsampling factor (default 8, 20 -> 160 Hz)");
  c->add_option("--urdf", a->urdf, "Robot model (default: the bundled data/nao/nao.urdf)");
  c->add_option("-j,--jobs", a->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a->quiet, "No progress display");
  c->add_option("--summary", a->summary, "Write a JSON summary of every file here");
  c->add_flag("--skip-existing", a->skip, "Skip inputs whose output exists (resume a run)");
  c->add_option("--shard", a->shard, "K/N: export only the stable K-th of N parts (0 <= K < N)");
  c->add_flag("--sync", a->sync, "Flush every output to disk before it is put in place");
  reg.push_back({c, [a]() { return run_export(*a); }});
}

}  // namespace h3d::cli
