// h3d spec: HumanML3D joints (or features) -> the human limb specification (T,4,7).
// h3d fk: NAO joint angles (T,21) -> the robot's limb specification (T,4,7), optionally every
// link's frame.

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "converters/convert_job.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::cli {

namespace {

// Options every batch command shares.
struct BatchArgs {
  std::vector<std::string> inputs;
  std::string output, summary, shard;
  bool quiet = false, skip = false, sync = false, float64 = false;
  int jobs = 0;
};

void add_batch_options(CLI::App* c, BatchArgs& a) {
  c->add_option("-o,--output", a.output, "Output folder")->required();
  c->add_option("-j,--jobs", a.jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a.quiet, "No progress display");
  c->add_option("--summary", a.summary, "Write a JSON summary of every file here");
  c->add_flag("--skip-existing", a.skip,
              "Skip inputs whose output exists (resume an interrupted run)");
  c->add_option("--shard", a.shard, "K/N: process only the stable K-th of N parts (0 <= K < N)");
  c->add_flag("--sync", a.sync, "Flush every output to disk before it is put in place");
  c->add_flag("--float64", a.float64,
              "Also write the specification in float64 beside each output (NAME.npy.f64.npy)");
}

batch::RunOptions run_options(const BatchArgs& a, const std::string& label,
                              const std::string& command) {
  batch::RunOptions ro;
  ro.output = a.output;
  ro.threads = a.jobs;
  ro.quiet = a.quiet;
  ro.skip_existing = a.skip;
  ro.sync = a.sync;
  ro.shard = a.shard;
  ro.summary_path = a.summary;
  ro.command = command;
  ro.label = label;
  return ro;
}

// Plans the inputs; prints the usage error and returns false when there is nothing to do.
bool plan_jobs(const char* name, const BatchArgs& a, const batch::CorpusMapping& mapping,
               const std::string& prefix, std::vector<batch::Job>& jobs) {
  try {
    if (!a.shard.empty()) batch::parse_shard(a.shard);
    jobs = batch::plan(a.inputs, mapping, prefix);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d %s: error: %s\n", name, e.what());
    return false;
  }
  if (jobs.empty()) {
    std::fprintf(stderr, "h3d %s: error: no .npy files found in the inputs\n", name);
    return false;
  }
  return true;
}

int finish(const batch::Summary& s, const BatchArgs& a) {
  if (a.quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
  std::fputs(batch::summary_line(s).c_str(), stderr);
  std::printf("outputs in %s\n", a.output.c_str());
  const bool all_ok =
      s.count(batch::Result::Status::kFailed) == 0 && s.count(batch::Result::Status::kNotRun) == 0;
  return all_ok ? 0 : 1;
}

void put_float(const std::vector<double>& v, batch::Output& out) {
  out.data.resize(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out.data[i] = static_cast<float>(v[i]);
}

void put_float64(const std::vector<std::size_t>& shape, const std::vector<double>& v,
                 const std::string& suffix, batch::Output& out) {
  std::string bytes;
  npy::encode(shape, v.data(), bytes);
  out.extras.emplace_back(suffix, std::move(bytes));
}

// --- h3d spec
// --------------------------------------------------------------------------------------

struct SpecArgs : BatchArgs {
  std::string mode = "heading";
  std::vector<std::string> denorm;
  std::size_t length = 0;
  double smooth = 0;
  bool mirror = false;
};

int run_spec(const SpecArgs& a) {
  mapper::SpecOptions opt;
  mapper::parse_spec_mode(a.mode, &opt.mode);
  converters::ClipOptions clip;
  clip.to = converters::Target::kJoints;
  clip.length = a.length;
  clip.smooth_sigma = a.smooth;
  clip.mirror = a.mirror;
  std::vector<batch::Job> jobs;
  try {
    if (!a.denorm.empty()) clip.denorm = corpus::load_normalization(a.denorm[0], a.denorm[1]);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d spec: error: %s\n", e.what());
    return 2;
  }
  if (!plan_jobs("spec", a, {corpus::kJointDir, "limb_spec"}, a.mirror ? "M" : "", jobs)) return 2;

  const int threads = batch::thread_count(a.jobs);
  std::vector<converters::ClipWorkspace> ws(static_cast<std::size_t>(threads));
  std::vector<converters::ClipOutput> clips(ws.size());
  std::vector<std::vector<double>> specs(ws.size());
  const batch::Summary s =
      batch::run(run_options(a, "spec", std::string("spec --mode ") + a.mode), std::move(jobs),
                 [&](const batch::Job& j, int w, batch::Output& out) {
                   auto& cw = ws[static_cast<std::size_t>(w)];
                   auto& co = clips[static_cast<std::size_t>(w)];
                   auto& sp = specs[static_cast<std::size_t>(w)];
                   npy::load(j.input, cw.input, cw.file);
                   // decode, cut, mirror, smooth as asked
                   const std::size_t T = converters::convert_human_clip(
                       clip, cw, co, "(T, 22, 3) joints or (T, 263) features");
                   sp.resize(T * mapper::kLimbSpecSize);
                   mapper::SpecReport rep;
                   mapper::limb_spec(cw.joints.data(), T, opt, sp.data(), &rep);
                   out.shape = {T, 4, 7};
                   put_float(sp, out);
                   if (a.float64) put_float64(out.shape, sp, ".f64.npy", out);
                   out.warnings = co.warnings;
                   for (const auto& m : rep.warnings()) out.warnings.push_back(m);
                 });
  return finish(s, a);
}

// --- h3d fk
// ----------------------------------------------------------------------------------------

struct FkArgs : BatchArgs {
  std::string urdf, hand = "seed";
  bool links = false;
};

// Reads (T, dof) angles (leading size-1 dimensions ignored; (dof,) is one frame).
int run_fk(const FkArgs& a) {
  std::unique_ptr<mapper::RobotModel> owned;
  const mapper::RobotModel* model = nullptr;
  try {
    model = mapper::robot_for(a.urdf, a.hand, owned);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d fk: error: %s\n", e.what());
    return 2;
  }
  std::vector<batch::Job> jobs;
  if (!plan_jobs("fk", a, {}, "", jobs)) return 2;

  std::string link_names;
  for (const auto& l : model->links()) link_names += l.name + "\n";
  const std::size_t dof = model->dof(), L = model->links().size();
  const int threads = batch::thread_count(a.jobs);
  std::vector<npy::Array<double>> in(static_cast<std::size_t>(threads));
  std::vector<std::vector<char>> file(in.size());
  std::vector<mapper::FkData<double>> fk(in.size());
  std::vector<std::vector<double>> specs(in.size()), frames(in.size());
  const batch::Summary s = batch::run(
      run_options(a, "fk", "fk --hand-offset " + a.hand + (a.urdf.empty() ? "" : " --urdf")),
      std::move(jobs), [&](const batch::Job& j, int w, batch::Output& out) {
        const std::size_t wi = static_cast<std::size_t>(w);
        npy::load(j.input, in[wi], file[wi]);
        auto& sp = specs[wi];
        auto& fr = frames[wi];
        const std::size_t T =
            mapper::robot_spec_clip(*model, in[wi].shape, in[wi].data.data(), fk[wi], sp,
                                    out.warnings);
        if (a.links) {
          const double* q = in[wi].data.data();
          fr.resize(T * L * 16);
          for (std::size_t t = 0; t < T; ++t) {
            mapper::forward_kinematics<double>(*model, q + t * dof, fk[wi]);
            for (std::size_t l = 0; l < L; ++l) {
              const mapper::Frame<double>& X = fk[wi].X_BL[l];
              double* o = fr.data() + (t * L + l) * 16;
              for (int r = 0; r < 3; ++r) {
                for (int c = 0; c < 3; ++c) o[r * 4 + c] = X.R(r, c);
                o[r * 4 + 3] = X.p[r];
              }
              o[12] = o[13] = o[14] = 0;
              o[15] = 1;
            }
          }
        }
        out.shape = {T, 4, 7};
        put_float(sp, out);
        if (a.float64) put_float64(out.shape, sp, ".f64.npy", out);
        if (a.links) {
          put_float64({T, L, 4, 4}, fr, ".links.npy", out);
          out.extras.emplace_back(".links.txt", link_names);
        }
      });
  return finish(s, a);
}

}  // namespace

void add_spec(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<SpecArgs>();
  CLI::App* c = app.add_subcommand(
      "spec",
      "Limb specification of human motion (docs/pipeline.md section 2): (T,22,3) HumanML3D joints\n"
      "(or (T,263) features, decoded first) -> (T,4,7) float32, rows [left arm, right arm, left "
      "leg,\nright leg] x [px, py, pz, qw, qx, qy, qz] in the robot axes (x forward, y left, z "
      "up).\n--mode heading (default): the seed's formulas in each frame's own heading (invariant "
      "to where\nthe body faces, exact rotations); --mode paper reproduces the seed's scripts "
      "exactly; --mode\nrobust also uses per-frame lengths and keeps the foot pitch "
      "(docs/spec.md). INPUT is files, folders or HumanML3D roots "
      "(new_joints/ ->\nOUT/limb_spec/). Exit 0 all done, 1 some failed, 2 usage error.");
  c->add_option("inputs", a->inputs, "Input files, folders or HumanML3D roots")->required();
  add_batch_options(c, *a);
  c->add_option("--mode", a->mode, "heading (default), paper (the seed's) or robust")
      ->check(CLI::IsMember({"heading", "paper", "robust"}));
  c->add_option("--denorm", a->denorm,
                "MEAN.npy STD.npy: denormalise feature inputs (generator outputs)")
      ->expected(2);
  c->add_option("--length", a->length, "Keep the first N input frames (0 = all)");
  c->add_option("--smooth", a->smooth,
                "Gaussian smoothing of the joints along time before the spec, sigma in frames "
                "(the seed uses 2.5)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--mirror", a->mirror, "Mirror the clips first; outputs get an M prefix");
  reg.push_back({c, [a]() { return run_spec(*a); }});

  auto f = std::make_shared<FkArgs>();
  CLI::App* k = app.add_subcommand(
      "fk",
      "Forward kinematics of NAO joint angles: (T,21) radians in docs/nao.md's order -> the "
      "robot's\nlimb specification (T,4,7) float32 (hand/sole positions relative to the "
      "shoulder/hip bases\n/ 219.6 mm or 248.09 mm in the torso frame moved to hip height, and "
      "the hand/sole\norientations, w >= 0). Angles outside the joint limits are warned about, "
      "not clamped.\nExit 0 all done, 1 some failed, 2 usage error.");
  k->add_option("inputs", f->inputs, "Angle files (T,21) or folders")->required();
  add_batch_options(k, *f);
  k->add_option("--urdf", f->urdf,
                "Robot model (default: the bundled data/nao/nao.urdf); its joints must carry "
                "NAO's names");
  k->add_option("--hand-offset", f->hand,
                "seed: hand point 57.75 mm ahead of and 12.31 mm ABOVE the wrist axis, the wrist "
                "frame's orientation (the seed's kinematics, default); urdf: the URDF's gripper "
                "frames (12.31/12.13 mm below)")
      ->check(CLI::IsMember({"seed", "urdf"}));
  k->add_flag("--links", f->links,
              "Also write every link's frame in the torso frame: NAME.npy.links.npy (T,L,4,4) "
              "float64, m, and the link names, one a line, in NAME.npy.links.txt");
  reg.push_back({k, [f]() { return run_fk(*f); }});
}

}  // namespace h3d::cli
