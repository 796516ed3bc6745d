// h3d map: human motion -> NAO joint angles by inverse kinematics (NLopt or Ceres), per frame
// minimising the NPR objective between the human limb specification and the robot's.

#include <array>
#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "converters/convert_job.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/clip_mapper.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"
#include "mapper/train.hpp"

namespace h3d::cli {

namespace {

struct MapArgs {
  std::vector<std::string> inputs;
  std::string output, summary, shard;
  bool quiet = false, skip = false, sync = false;
  int jobs = 0;
  // what to map
  std::string method = "nlopt", algorithm, mode, urdf, hand = "seed", model_path;
  std::vector<std::string> denorm;
  std::size_t length = 0;
  double smooth = 0;
  bool mirror = false;
  // the objective and the solver
  double w_trans = 1, w_quat = 1, rotation_smoothing = 1, smooth_weight = 0.05;
  std::vector<double> limb_position, limb_rotation;
  int max_iterations = 200, random_starts = 4, refine = 0, guard = 400;
  double reseed_cost = -1, collision_weight = 10, collision_margin_mm = 5;
  bool no_warm = false, autodiff = false, ceres_box = false, per_frame = false;
};

std::string limbs_line(const char* what, const std::array<double, 4>& v, const char* fmt) {
  static const char* const kNames[] = {"left arm", "right arm", "left leg", "right leg"};
  std::string s = what;
  char b[64];
  for (std::size_t k = 0; k < 4; ++k) {
    std::snprintf(b, sizeof b, fmt, v[k]);
    s += std::string(k ? ", " : " ") + kNames[k] + " " + b;
  }
  return s;
}

int run_map(const MapArgs& a) {
  auto usage = [](const std::string& m) {
    std::fprintf(stderr, "h3d map: error: %s\n", m.c_str());
    return 2;
  };
  // The robot.
  std::unique_ptr<mapper::RobotModel> owned;
  const mapper::RobotModel* model = nullptr;
  try {
    model = mapper::robot_for(a.urdf, a.hand, owned);
  } catch (const Error& e) {
    return usage(e.what());
  }
  // The network (--method net) or the IK.
  const bool use_net = a.method == "net";
  std::unique_ptr<mapper::AngleNet> net;
  std::string mode = a.mode.empty() ? "heading" : a.mode;
  if (use_net) {
    try {
      net = std::make_unique<mapper::AngleNet>(
          mapper::AngleNet::load(mapper::resolve_model_path(a.model_path)));
    } catch (const Error& e) {
      return usage(e.what());
    }
    if (static_cast<std::size_t>(net->outputs()) != model->dof())
      return usage("the model has " + std::to_string(net->outputs()) + " outputs, the robot " +
                   std::to_string(model->dof()) + " joints");
    if (a.mode.empty())
      mode = net->info().spec_mode;  // the spec the model was trained on
    else if (a.mode != net->info().spec_mode)
      std::fprintf(stderr,
                   "h3d map: warning: the model was trained on %s specs, mapping %s specs\n",
                   net->info().spec_mode.c_str(), a.mode.c_str());
  }
  mapper::IkOptions ik;
  ik.method = use_net ? mapper::IkMethod::kNlopt : mapper::parse_ik_method(a.method);
  ik.algorithm = a.algorithm;
  ik.weights.trans = a.w_trans;
  ik.weights.quat = a.w_quat;
  if (!a.limb_position.empty()) {
    if (a.limb_position.size() != 4) return usage("--position-weights takes 4 values");
    for (std::size_t k = 0; k < 4; ++k) ik.weights.limb_position[k] = a.limb_position[k];
  }
  if (!a.limb_rotation.empty()) {
    if (a.limb_rotation.size() != 4) return usage("--rotation-weights takes 4 values");
    for (std::size_t k = 0; k < 4; ++k) ik.weights.limb_rotation[k] = a.limb_rotation[k];
  }
  ik.rotation_smoothing_deg = a.rotation_smoothing;
  ik.smooth_weight = a.smooth_weight;
  ik.warm_start = !a.no_warm;
  ik.max_iterations = a.max_iterations;
  ik.random_starts = a.random_starts;
  if (a.reseed_cost >= 0) ik.reseed_cost = a.reseed_cost;
  ik.derivatives = a.autodiff ? mapper::IkDerivatives::kAutoDiff : mapper::IkDerivatives::kAnalytic;
  ik.ceres_box_bounds = a.ceres_box;
  ik.collision.weight = a.collision_weight;
  ik.collision.margin_m = a.collision_margin_mm / 1000;
  std::string why;
  if (!ik.IsValid(&why)) return usage(why);
  mapper::SpecOptions so;
  mapper::parse_spec_mode(mode, &so.mode);
  converters::ClipOptions clip;
  clip.to = converters::Target::kJoints;
  clip.length = a.length;
  clip.smooth_sigma = a.smooth;
  clip.mirror = a.mirror;
  std::vector<batch::Job> jobs;
  try {
    if (!a.denorm.empty()) clip.denorm = corpus::load_normalization(a.denorm[0], a.denorm[1]);
    if (!a.shard.empty()) batch::parse_shard(a.shard);
    jobs = batch::plan(a.inputs, {corpus::kJointDir, "nao_angles"}, a.mirror ? "M" : "");
  } catch (const Error& e) {
    return usage(e.what());
  }
  if (jobs.empty()) return usage("no .npy files found in the inputs");

  // One workspace per worker: the solver, the clip buffers, and the run's mean error.
  const int threads = batch::thread_count(a.jobs);
  mapper::MappingSetup setup;
  setup.use_net = use_net;
  setup.ik = ik;
  setup.net = net.get();
  setup.refine_iterations = a.refine;
  setup.guard_iterations = a.guard;
  setup.per_frame_json = a.per_frame;
  struct Worker {
    std::unique_ptr<mapper::ClipMapper> mapper;
    mapper::MapClip clip;
    mapper::NprMean mean;
  };
  std::vector<Worker> workers(static_cast<std::size_t>(threads));
  try {
    for (Worker& w : workers) w.mapper = std::make_unique<mapper::ClipMapper>(*model, setup);
  } catch (const Error& e) {
    return usage(e.what());
  }
  const std::size_t dof = model->dof();
  std::ostringstream cmd;
  cmd << "map --method " << a.method << " --mode " << mode << " --hand-offset " << a.hand
      << (a.urdf.empty() ? "" : " --urdf");
  batch::RunOptions ro;
  ro.output = a.output;
  ro.threads = a.jobs;
  ro.quiet = a.quiet;
  ro.skip_existing = a.skip;
  ro.sync = a.sync;
  ro.shard = a.shard;
  ro.summary_path = a.summary;
  ro.command = cmd.str();
  ro.label = "map";
  const batch::Summary s =
      batch::run(ro, std::move(jobs), [&](const batch::Job& j, int wi, batch::Output& out) {
        Worker& w = workers[static_cast<std::size_t>(wi)];
        npy::load(j.input, w.clip.clip.input, w.clip.clip.file);
        const std::size_t T = w.mapper->map_clip(clip, so, w.clip);
        out.warnings = w.clip.warnings;
        out.shape = {T, dof};
        out.data = w.clip.angles;
        const mapper::IkClipSummary& summary = w.clip.summary;
        out.extras.emplace_back(".ik.json", w.mapper->summary_json(summary, mode));
        if (summary.converged < T)
          out.warnings.push_back(std::to_string(T - summary.converged) + " of " +
                                 std::to_string(T) + " frames did not converge (see " +
                                 j.output_rel + ".ik.json)");
        for (const auto& f : summary.frames) w.mean.add(f.npr);  // this worker's own
      });
  if (a.quiet) std::fputs(batch::failure_list(s).c_str(), stderr);
  std::fputs(batch::summary_line(s).c_str(), stderr);
  std::size_t frames = 0;
  for (const Worker& w : workers) frames += w.mean.count();
  if (frames > 0) {
    // Frame-weighted mean over the workers' means.
    mapper::NprReport m{};
    for (const Worker& w : workers) {
      if (w.mean.count() == 0) continue;
      const double f = static_cast<double>(w.mean.count()) / static_cast<double>(frames);
      const mapper::NprReport r = w.mean.mean();
      m.total += f * r.total, m.trans += f * r.trans, m.quat += f * r.quat;
      for (std::size_t k = 0; k < 4; ++k) {
        m.limbs[k].position += f * r.limbs[k].position;
        m.limbs[k].position_m += f * r.limbs[k].position_m;
        m.limbs[k].rotation_deg += f * r.limbs[k].rotation_deg;
      }
    }
    std::array<double, 4> pos{}, rot{};
    for (std::size_t k = 0; k < 4; ++k)
      pos[k] = m.limbs[k].position, rot[k] = m.limbs[k].rotation_deg;
    std::fprintf(stderr, "mean over %zu frames: NPR %.4g (L_trans %.4g, L_quat %.4g deg)\n", frames,
                 m.total, m.trans, m.quat);
    std::fprintf(stderr, "%s\n%s\n",
                 limbs_line("  position error (normalised):", pos, "%.4f").c_str(),
                 limbs_line("  rotation error (deg):", rot, "%.2f").c_str());
  }
  std::printf("outputs in %s\n", a.output.c_str());
  const bool all_ok =
      s.count(batch::Result::Status::kFailed) == 0 && s.count(batch::Result::Status::kNotRun) == 0;
  return all_ok ? 0 : 1;
}

}  // namespace

void add_map(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<MapArgs>();
  CLI::App* c = app.add_subcommand(
      "map",
      "Map human motion onto NAO by inverse kinematics: per frame, the joint angles within the\n"
      "limits that minimise the NPR objective (docs/pipeline.md section 3) between the human limb\n"
      "specification and the robot's. INPUT: (T,4,7) limb specifications, (T,22,3) HumanML3D "
      "joints\nor (T,263) features (decoded first), files, folders or HumanML3D roots (new_joints/ "
      "->\nOUT/nao_angles/). Output: (T,21) float32 radians in docs/nao.md's order "
      "(RHipYawPitch =\nLHipYawPitch), and OUT/NAME.npy.ik.json: the clip's mean errors, "
      "self-collision and\nunconverged frames (--per-frame: every frame's record). Frames are "
      "warm-started from the previous one. Exit 0 all done, 1 some "
      "failed,\n2 usage error.");
  c->add_option("inputs", a->inputs, "Input files, folders or HumanML3D roots")->required();
  c->add_option("-o,--output", a->output, "Output folder")->required();
  c->add_option("--method", a->method,
                "nlopt (default), ceres, or net: the angle signal network (one pass per clip)")
      ->check(CLI::IsMember({"nlopt", "ceres", "net"}));
  c->add_option(
      "--model", a->model_path,
      "--method net: the model file, or default (the bundled data/nao/angle_net.npz) or fast (the "
      "bundled data/nao/angle_net_fast.npz)");
  c->add_option("--refine", a->refine,
                "--method net: refine each frame by up to N IK evaluations started from the "
                "network's angles (default 0: the network alone)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--algorithm", a->algorithm,
                "nlopt: LD_LBFGS (default), LD_SLSQP, LD_TNEWTON_PRECOND_RESTART, LD_VAR2, or "
                "derivative-free LN_BOBYQA, LN_COBYLA, LN_NELDERMEAD, LN_SBPLX; ceres: "
                "LEVENBERG_MARQUARDT (default), DOGLEG");
  c->add_option(
       "--mode", a->mode,
       "Human limb specification of joint inputs: heading (default), paper (the seed's) or "
       "robust; with --method net, default: the mode the model was trained on")
      ->check(CLI::IsMember({"heading", "paper", "robust"}));
  c->add_option("--urdf", a->urdf, "Robot model (default: the bundled data/nao/nao.urdf)");
  c->add_option("--hand-offset", a->hand,
                "seed: the seed's hand point, 12.31 mm ABOVE the wrist axis (default); urdf: the "
                "URDF's gripper frames")
      ->check(CLI::IsMember({"seed", "urdf"}));
  c->add_option("--denorm", a->denorm, "MEAN.npy STD.npy: denormalise feature inputs")->expected(2);
  c->add_option("--length", a->length, "Keep the first N input frames (0 = all)");
  c->add_option("--smooth", a->smooth,
                "Gaussian smoothing of the joints along time before the spec, sigma in frames "
                "(the seed uses 2.5)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--mirror", a->mirror, "Mirror joint inputs first; outputs get an M prefix");
  c->add_option("--w-trans", a->w_trans, "Weight of L_trans (default 1, the seed's)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--w-quat", a->w_quat, "Weight of L_quat (default 1, the seed's)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--position-weights", a->limb_position,
                "4 per-limb multipliers of the position term (left arm, right arm, left leg, "
                "right leg)")
      ->expected(4);
  c->add_option("--rotation-weights", a->limb_rotation,
                "4 per-limb multipliers of the rotation term")
      ->expected(4);
  c->add_option("--rotation-smoothing", a->rotation_smoothing,
                "Degrees below which the minimised rotation term is quadratic (pseudo-Huber "
                "delta, default 1; the reported NPR is exact)")
      ->check(CLI::PositiveNumber);
  c->add_option("--smooth-weight", a->smooth_weight,
                "Weight of |q - q_previous|^2 (rad^2): steadier angles where the target is noisy "
                "or ambiguous (default 0.05: the same motion turned maps alike; 0 = the seed's "
                "problem; larger: smoother, at some cost in NPR)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--collision-weight", a->collision_weight,
                "Self-collision term: the penalty (NPR units) of a pair of the robot's capsules "
                "at contact, growing from 0 at the margin (default 10; 0 = off, the seed)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--collision-margin", a->collision_margin_mm,
                "mm: capsule pairs closer than this are pushed apart (default 5)")
      ->check(CLI::Range(0.01, 199.0));
  c->add_option("--guard", a->guard,
                "net: frames whose angles put a pair in contact are re-solved by the IK from the "
                "network's angles (the frame before's within a run of such frames; the other "
                "start too where that ends in contact or worse than the network), with at most "
                "this many evaluations per limb group and start (default 400; 0 = off)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--per-frame", a->per_frame,
              "Per-frame records in NAME.npy.ik.json (converged, iterations, NPR, errors, "
              "closest pair); without it the file holds the clip's figures only");
  c->add_flag("--no-warm-start", a->no_warm, "Solve every frame from the cold starts");
  c->add_option("--max-iterations", a->max_iterations,
                "Per limb group and start: Ceres iterations or NLopt evaluations (default 200)")
      ->check(CLI::PositiveNumber);
  c->add_option("--random-starts", a->random_starts,
                "Cold starts: random starts tried after the default pose, zero and mid-range "
                "seeds while no start reaches the target exactly (default 4)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--reseed-cost", a->reseed_cost,
                "Warm-started groups ending above this cost also try the cold starts (default: "
                "never)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--autodiff", a->autodiff,
              "Derivatives by ceres::Jet through the templated kinematics instead of the analytic "
              "Jacobians (slower; same results)");
  c->add_flag("--ceres-box-bounds", a->ceres_box,
              "ceres: the limits as Ceres's parameter bounds instead of a penalty (stalls where "
              "several limits are active)");
  c->add_option("-j,--jobs", a->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", a->quiet, "No progress display");
  c->add_option("--summary", a->summary, "Write a JSON summary of every file here");
  c->add_flag("--skip-existing", a->skip, "Skip inputs whose output exists (resume a run)");
  c->add_option("--shard", a->shard, "K/N: map only the stable K-th of N parts (0 <= K < N)");
  c->add_flag("--sync", a->sync, "Flush every output to disk before it is put in place");
  reg.push_back({c, [a]() { return run_map(*a); }});
}

}  // namespace h3d::cli
