// h3d import: what Python text-to-motion generators write -> a HumanML3D corpus root.

#include <cstdio>
#include <memory>

#include "cli/commands.hpp"
#include "converters/import_job.hpp"
#include "formats/error.hpp"

namespace h3d::cli {

namespace {
struct ImportArgs {
  std::vector<std::string> inputs, denorm, texts, fixes;
  std::string output, summary, lengths;
  double feet = 0.002;
  bool quiet = false, skip = false, sync = false, no_check = false;
  int jobs = 0;
};
}  // namespace

void add_import(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<ImportArgs>();
  CLI::App* c = app.add_subcommand(
      "import",
      "Import what text-to-motion generators write as a HumanML3D root: OUT/new_joints/ID.npy\n"
      "(T,22,3), OUT/new_joint_vecs/ID.npy (T-1,263, encoded as h3d convert --to features does),\n"
      "OUT/texts/ID.txt and OUT/all.txt, one clip per sample and repetition. INPUT: MDM's\n"
      "results.npy (pickled dict, read without running any Python code), (T,263) or (N,T,263)\n"
      "features (--denorm for normalised ones), (T,22,3), (N,T,22,3) or (N,22,3,T) joints; files\n"
      "or folders (every *.npy below). A damaged input is named with its problem and leaves no\n"
      "file; the others go on. Exit 0 all imported, 1 some failed, 2 usage error.");
  c->add_option("inputs", a->inputs, "Input files or folders")->required();
  c->add_option("-o,--output", a->output, "Output folder (a HumanML3D root)")->required();
  c->add_option("--denorm", a->denorm,
                "MEAN.npy STD.npy: denormalise feature inputs (generator outputs)")
      ->expected(2);
  c->add_option("--lengths", a->lengths,
                "Frames to keep per clip of feature and joint arrays: N,N,... or a .npy/.txt "
                "file of integers (one value: every clip); default: all frames");
  c->add_option("--text", a->texts,
                "Caption of the clips of inputs without one: once for every clip, or repeated "
                "once per clip (per sample for results.npy)")
      ->allow_extra_args(false);
  c->add_option("-j,--jobs", a->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a->quiet, "No progress display");
  c->add_option("--summary", a->summary, "Write a JSON summary of every input (and its clip ids)");
  c->add_flag("--skip-existing", a->skip,
              "Skip inputs whose clips all exist (resume an interrupted run)");
  c->add_flag("--sync", a->sync, "Flush every output to disk before it is put in place");
  c->add_option("--feet-threshold", a->feet,
                "Foot-contact threshold of the encoder (m^2 per frame)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--fix", a->fixes,
                "Correct a reference quirk of the encoder: ik-hips, first-root (as h3d convert)")
      ->check(CLI::IsMember(converters::kEncodeFixes));
  c->add_flag("--no-plausibility-check", a->no_check,
              "Do not warn about implausible decoded features");

  reg.push_back({c, [a]() -> int {
                   converters::ImportJob job;
                   job.clip.texts = a->texts;
                   job.clip.check_plausibility = !a->no_check;
                   job.clip.encode.feet_threshold = a->feet;
                   converters::apply_encode_fixes(a->fixes, job.clip.encode);
                   job.inputs = a->inputs;
                   job.output = a->output;
                   job.threads = a->jobs;
                   job.quiet = a->quiet;
                   job.skip_existing = a->skip;
                   job.sync = a->sync;
                   job.summary_path = a->summary;
                   job.command_line = "import";
                   std::vector<std::string> inputs;
                   try {
                     for (const std::string& t : a->texts)
                       if (t.find_first_not_of(" \t\r\n#") == std::string::npos)
                         throw Error("--text: an empty caption");
                     if (!a->denorm.empty())
                       job.clip.denorm = corpus::load_normalization(a->denorm[0], a->denorm[1]);
                     if (!a->lengths.empty())
                       job.clip.lengths = converters::parse_lengths(a->lengths);
                     inputs = converters::plan_import(job);
                     if (inputs.empty()) {
                       std::fprintf(stderr,
                                    "h3d import: error: no .npy files found in the inputs\n");
                       return 2;
                     }
                   } catch (const Error& e) {
                     std::fprintf(stderr, "h3d import: error: %s\n", e.what());
                     return 2;
                   }
                   const batch::Summary s = converters::run_import(job, inputs);
                   if (a->quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
                   std::fputs(batch::summary_line(s).c_str(), stderr);
                   std::printf("outputs in %s\n", a->output.c_str());
                   const bool all_ok = s.count(batch::Result::Status::kFailed) == 0 &&
                                       s.count(batch::Result::Status::kNotRun) == 0;
                   return all_ok ? 0 : 1;
                 }});
}

}  // namespace h3d::cli
