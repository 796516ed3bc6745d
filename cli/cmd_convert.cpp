// h3d convert: batch conversion between HumanML3D features and joint positions.

#include <cstdio>
#include <memory>

#include "cli/commands.hpp"
#include "converters/convert_job.hpp"
#include "formats/error.hpp"

namespace h3d::cli {

namespace {
struct ConvertArgs {
  std::string to;
  std::vector<std::string> inputs, denorm, fixes;
  std::string output, summary, shard;
  std::size_t length = 0;
  double smooth = 0, feet = 0.002;
  bool mirror = false, quiet = false, skip = false, sync = false, no_check = false;
  int jobs = 0;
};
}  // namespace

void add_convert(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<ConvertArgs>();
  CLI::App* c = app.add_subcommand("convert",
                                   "Convert HumanML3D clips: features (T,263) -> joints (T,22,3), "
                                   "or joints -> features (T-1,263).\n"
                                   "INPUT is files, folders (every *.npy below, layout kept) or "
                                   "HumanML3D roots (new_joint_vecs/ or\n"
                                   "new_joints/ read, the corpus layout mirrored under OUT). "
                                   "Outputs are float32, written atomically.\n"
                                   "Per clip: denormalise, cut, decode, mirror, smooth, encode. "
                                   "Exit 0 all converted, 1 some failed,\n"
                                   "2 usage error.");
  c->add_option("--to", a->to, "Target: joints or features")
      ->required()
      ->check(CLI::IsMember({"joints", "features"}));
  c->add_option("inputs", a->inputs, "Input files, folders or HumanML3D roots")->required();
  c->add_option("-o,--output", a->output, "Output folder")->required();
  c->add_option("--denorm", a->denorm,
                "MEAN.npy STD.npy: denormalise feature inputs (generator outputs)")
      ->expected(2);
  c->add_option("--length", a->length, "Keep the first N input frames (0 = all)");
  c->add_option("--smooth", a->smooth,
                "Gaussian smoothing of joint trajectories along time, sigma in frames "
                "(the seed paper uses 2.5)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--mirror", a->mirror, "Mirror (negate x, swap left/right); outputs get an M prefix");
  c->add_option("-j,--jobs", a->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a->quiet, "No progress display");
  c->add_option("--summary", a->summary, "Write a JSON summary of every file here");
  c->add_flag("--skip-existing", a->skip,
              "Skip inputs whose output exists (resume an interrupted run)");
  c->add_option("--shard", a->shard, "K/N: convert only the stable K-th of N parts (0 <= K < N)");
  c->add_flag("--sync", a->sync, "Flush every output to disk before it is put in place");
  c->add_option("--feet-threshold", a->feet,
                "Foot-contact threshold of the encoder (m^2 per frame)")
      ->check(CLI::NonNegativeNumber);
  c->add_option(
       "--fix", a->fixes,
       "Correct a reference quirk of the encoder: ik-hips (facing direction with the hips in the "
       "right order), first-root (real root rotation in frame 0). Default: reproduce the reference")
      ->check(CLI::IsMember(converters::kEncodeFixes));
  c->add_flag("--no-plausibility-check", a->no_check,
              "Do not warn about implausible decoded motion");

  reg.push_back({c, [a]() -> int {
                   converters::ConvertJob job;
                   job.clip.to = a->to == "joints" ? converters::Target::kJoints
                                                   : converters::Target::kFeatures;
                   job.clip.length = a->length;
                   job.clip.smooth_sigma = a->smooth;
                   job.clip.mirror = a->mirror;
                   job.clip.check_plausibility = !a->no_check;
                   job.clip.encode.feet_threshold = a->feet;
                   converters::apply_encode_fixes(a->fixes, job.clip.encode);
                   job.inputs = a->inputs;
                   job.output = a->output;
                   job.threads = a->jobs;
                   job.quiet = a->quiet;
                   job.skip_existing = a->skip;
                   job.sync = a->sync;
                   job.shard = a->shard;
                   job.summary_path = a->summary;
                   job.command_line = std::string("convert --to ") + a->to;
                   converters::ConvertPlan plan;
                   try {
                     if (!a->denorm.empty())
                       job.clip.denorm = corpus::load_normalization(a->denorm[0], a->denorm[1]);
                     if (!a->shard.empty()) batch::parse_shard(a->shard);
                     plan = converters::plan_convert(job);
                     if (plan.jobs.empty()) {
                       std::fprintf(stderr,
                                    "h3d convert: error: no .npy files found in the inputs\n");
                       return 2;
                     }
                   } catch (const Error& e) {
                     std::fprintf(stderr, "h3d convert: error: %s\n", e.what());
                     return 2;
                   }
                   const batch::Summary s = converters::run_convert(job, std::move(plan));
                   if (a->quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
                   std::fputs(batch::summary_line(s).c_str(), stderr);
                   std::printf("outputs in %s\n", a->output.c_str());
                   const bool all_ok = s.count(batch::Result::Status::kFailed) == 0 &&
                                       s.count(batch::Result::Status::kNotRun) == 0;
                   return all_ok ? 0 : 1;
                 }});
}

}  // namespace h3d::cli
