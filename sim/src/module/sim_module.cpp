// The module libh3d_sim.so: `h3d sim model|train|eval|bench` (sim/api.hpp) over the sim library,
// with Open MPI for data-parallel training where it was found at build time.

#include <dlfcn.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <thread>

#include <nlohmann/json.hpp>

#ifdef H3D_WITH_MPI
#include <mpi.h>
#endif

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/plugin.hpp"
#include "h3d/stamp_sim.hpp"
#include "sim/api.hpp"
#include "sim/bench.hpp"
#include "sim/eval.hpp"
#include "sim/mjcf.hpp"
#include "sim/onnx_export.hpp"
#include "sim/train.hpp"
#include "validate/plot.hpp"

namespace fs = std::filesystem;

namespace h3d::sim {

namespace {

// Prints the error the way h3d does and returns 2.
int fatal(const char* cmd, const std::string& m) {
  std::fprintf(stderr, "h3d sim %s: error: %s\n", cmd, m.c_str());
  return 2;
}

void write_json(const std::string& where, const std::string& text) {
  if (where.empty()) return;
  if (where == "-") {
    std::fwrite(text.data(), 1, text.size(), stdout);
    std::fflush(stdout);
  } else {
    files::write_atomic(where, text);
  }
}

std::string bundled_clips() { return files::data_dir() + "/sim/clips"; }

// .npy files of the inputs (files as given, folders searched, sorted).
std::vector<std::string> clip_files(const std::vector<std::string>& inputs) {
  std::vector<std::string> out;
  for (const std::string& in : inputs) {
    if (!files::is_directory(in)) {
      out.push_back(in);
      continue;
    }
    const std::vector<std::string> v = files::find_below(in, ".npy");
    if (v.empty()) throw Error(in, "holds no .npy clips");
    out.insert(out.end(), v.begin(), v.end());
  }
  return out;
}

// The bundled policy: data/sim/policy.npz.
std::string bundled_policy() { return files::data_dir() + "/sim/policy.npz"; }

int threads_for(int requested, int local_ranks) {
  if (requested > 0) return requested;
  const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return std::max(1, hw / std::max(1, local_ranks));
}

#ifdef H3D_WITH_MPI
// Open MPI under `mpirun` (its environment variables present); a plain run stays one process
// without initialising MPI (a singleton MPI_Init would start Open MPI's run-time for nothing).
struct Mpi {
  bool on = false;
  int rank = 0, size = 1, local = 1;
  Mpi() {
    const char* n = std::getenv("OMPI_COMM_WORLD_SIZE");
    if (!n || std::atoi(n) < 1) return;
    // This module was dlopen'ed RTLD_LOCAL: Open MPI's own components need libmpi's symbols
    // global.
    dlopen("libmpi.so.40", RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
    int provided = 0;
    MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided);
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &size);
    if (const char* l = std::getenv("OMPI_COMM_WORLD_LOCAL_SIZE")) local = std::max(1, std::atoi(l));
    on = true;
  }
  ~Mpi() {
    if (on) MPI_Finalize();
  }
};
#endif

int run_model(const ModelArgs& a) {
  try {
    MjcfOptions o;
    o.self_collision = !a.no_self_collision;
    o.ankle_sphere_radius = a.ankle_sphere_mm / 1000;
    const mapper::RobotModel& robot = mapper::RobotModel::nao();
    write_nao_mjcf(a.output, robot, o);
    if (!a.quiet) {
      double mass = 0;
      for (const auto& l : robot.links()) mass += l.mass;
      std::printf("%s: NAO, %zu controlled joints, %.4f kg, %zu contact exclusions\n",
                  a.output.c_str(), robot.dof(), mass, contact_exclusions(robot, o).size());
    }
    return 0;
  } catch (const std::exception& e) {
    return fatal("model", e.what());
  }
}

int run_train(const TrainArgs& a) {
#ifdef H3D_WITH_MPI
  Mpi mpi;
  const int rank = mpi.rank, size = mpi.size, local = mpi.local;
#else
  const int rank = 0, size = 1, local = 1;
  if (std::getenv("OMPI_COMM_WORLD_SIZE"))
    std::fprintf(stderr, "h3d sim train: warning: built without MPI; every rank trains alone\n");
#endif
  const bool tty = ::isatty(2) == 1;
  try {
    const mapper::RobotModel& robot = mapper::RobotModel::nao();
    const std::vector<std::string> files =
        clip_files(a.clips.empty() ? std::vector<std::string>{bundled_clips()} : a.clips);
    TargetSet targets;
    std::vector<std::string> failures;
    for (const std::string& f : files) {
      try {
        const TargetSet::Clip c = TargetSet::read(robot, f, 20);
        targets.add(c.name, c.frames, c.angles.data(), c.fps);
      } catch (const Error& e) {
        failures.push_back(e.what());
        if (rank == 0) std::fprintf(stderr, "h3d sim train: skipped: %s\n", e.what());
      }
    }
    if (targets.empty()) return fatal("train", "no usable clip among the inputs");
    TrainOptions o;
    o.envs = a.envs;
    o.iterations = a.iterations;
    o.seed = a.seed;
    o.threads = threads_for(a.threads, local);
    o.output = a.output;
    o.resume = a.resume;
    o.checkpoint_every = a.checkpoint_every;
    o.ppo.shards = a.shards;
    o.ppo.steps_per_env = a.steps_per_env;
    o.ppo.epochs = a.epochs;
    o.ppo.minibatches = a.minibatches;
    o.ppo.lr = a.lr;
    o.ppo.entropy_coef = a.entropy;
    o.ppo.adaptive_lr = !a.fixed_lr;
    o.ppo.normalize_obs = !a.no_obs_norm;
    o.ppo.init_std = a.init_std;
    o.env.target_mode = a.sequence ? TargetMode::kSequence : TargetMode::kFrame;
    o.env.randomization.enabled = a.randomize;
    if (!parse_action_base(a.action_base, &o.env.action_base))
      return fatal("train", "unknown --action-base " + a.action_base);
    o.env.target_blend_s = a.target_blend_s;
    o.env.reward_on_origin = a.reward_on_base;
    o.env.episode_seconds = a.episode_s;
    o.command = a.command;
    o.ranks.rank = rank;
    o.ranks.size = size;
#ifdef H3D_WITH_MPI
    if (mpi.on && size > 1) {
      o.ranks.allreduce_mean = [size](double* p, std::size_t n) {
        MPI_Allreduce(MPI_IN_PLACE, p, static_cast<int>(n), MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD);
        const double inv = 1.0 / size;
        for (std::size_t i = 0; i < n; ++i) p[i] *= inv;
      };
      o.ranks.allreduce_sum = [](double* p, std::size_t n) {
        MPI_Allreduce(MPI_IN_PLACE, p, static_cast<int>(n), MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD);
      };
    }
#endif
    std::string why;
    if (!o.IsValid(&why)) return fatal("train", why);
    const auto t0 = std::chrono::steady_clock::now();
    const bool show = !a.quiet && rank == 0;
    TrainResult r = train_policy(robot, targets, o, [&](const IterationLog& l) {
      if (!show) return;
      if (!tty && l.iteration % 10 != 0 && l.iteration != a.iterations) return;
      std::fprintf(stderr,
                   "%siteration %5ld/%d  return %8.2f  length %5.2f s  reward/step %.4f  "
                   "std %.3f  lr %.1e  %.0f steps/s  %.0f s%s",
                   tty ? "\r\033[K" : "", l.iteration, a.iterations, l.mean_return,
                   l.mean_length_s, l.ppo.mean_reward, l.ppo.mean_std, l.ppo.lr, l.steps_per_s,
                   l.seconds, tty ? "" : "\n");
      std::fflush(stderr);
    });
    if (show && tty) std::fputc('\n', stderr);
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (rank == 0) {
      nlohmann::ordered_json j;
      j["command"] = a.command;
      j["run"] = a.output;
      j["ranks"] = size;
      j["envs_per_rank"] = a.envs;
      j["threads_per_rank"] = o.threads;
      j["clips"] = targets.size();
      j["failed_clips"] = failures;
      j["iterations"] = r.first_iteration + static_cast<long>(r.log.size());
      j["resumed_from_iteration"] = r.first_iteration;
      j["seconds"] = secs;
      if (!r.log.empty()) {
        const IterationLog& l = r.log.back();
        j["env_steps"] = l.env_steps;
        j["final_mean_return"] = std::isfinite(l.mean_return) ? nlohmann::ordered_json(l.mean_return)
                                                              : nlohmann::ordered_json();
        j["final_mean_length_s"] = std::isfinite(l.mean_length_s)
                                       ? nlohmann::ordered_json(l.mean_length_s)
                                       : nlohmann::ordered_json();
        j["final_mean_reward"] = l.ppo.mean_reward;
        j["first_mean_reward"] = r.log.front().ppo.mean_reward;
        j["steps_per_s"] = l.env_steps / std::max(1e-9, secs);
      }
      j["rank_parameter_max_deviation"] = r.rank_max_deviation;
      j["shards"] = a.shards;
      j["checkpoint"] = r.checkpoint;
      j["policy_onnx"] = (fs::path(a.output) / "policy.onnx").string();
      const std::string text = j.dump(1) + "\n";
      files::write_atomic((fs::path(a.output) / "train.json").string(), text);
      write_json(a.json, text);
      if (!a.quiet)
        std::printf("%s: %ld iterations, %zu clips, final mean return %.2f, %s\n", a.output.c_str(),
                    r.first_iteration + static_cast<long>(r.log.size()), targets.size(),
                    r.log.empty() ? 0.0 : r.log.back().mean_return,
                    (fs::path(a.output) / "policy.onnx").c_str());
    }
    return failures.empty() ? 0 : 1;
  } catch (const std::exception& e) {
    return fatal("train", e.what());
  }
}

int run_eval(const EvalArgs& a) {
  try {
    EnvOptions o_env;
    const mapper::RobotModel& robot = mapper::RobotModel::nao();
    std::unique_ptr<nn::ActorCritic> policy;
    PolicyFn policy_fn;
    std::string desc = "none (open loop: the targets sent to the PD actuators)";
    bool zero = false;
    if (a.policy == "zero") {
      zero = true;
      if (!parse_action_base(a.action_base, &o_env.action_base))
        return fatal("eval", "unknown --action-base " + a.action_base);
      desc = std::string("zero actions (action base ") + action_base_name(o_env.action_base) + ")";
    } else if (a.policy != "none") {
      const std::string path = a.policy == "default" ? bundled_policy() : a.policy;
      if (fs::path(path).extension() == ".onnx") {
        // Run by OpenCV's dnn, as on the robot; the action base from the file's metadata.
        auto net = std::make_shared<OnnxPolicy>(path, kObsSize, kActionSize);
        std::string base = "default";
        for (const auto& [k, v] : onnx_metadata(path))
          if (k == "h3d_action_base") base = v;
        if (!parse_action_base(base, &o_env.action_base))
          return fatal("eval", path + ": unknown h3d_action_base \"" + base + "\"");
        policy_fn = [net](const float* obs, int n, float* act) { net->act(obs, n, act); };
        desc = path + " (OpenCV dnn)";
      } else {
        std::string resolved;
        PolicyInfo info;
        policy = std::make_unique<nn::ActorCritic>(load_policy(path, &resolved, &info));
        desc = resolved;
        o_env.action_base = info.action_base;
        const nn::ActorCritic* ac = policy.get();
        policy_fn = [ac](const float* obs, int n, float* act) { ac->mean_action(obs, n, act); };
      }
    }
    const std::vector<std::string> files =
        clip_files(a.clips.empty() ? std::vector<std::string>{bundled_clips()} : a.clips);
    EvalOptions o;
    o.episodes = a.episodes;
    o.randomize = a.randomize;
    o.seed = a.seed;
    o.threads = threads_for(a.threads, 1);
    o.env = o_env;
    o.zero_actions = zero;
    o.snapshots = a.animation ? 12 : 0;
    o.animation_every = a.animation ? 4 : 0;  // 48 ms: about 21 frames a second
    std::vector<ClipEval> out;
    std::vector<std::string> failures;
    fs::create_directories(fs::path(a.output) / "figures");
    for (std::size_t k = 0; k < files.size(); ++k) {
      try {
        const TargetSet::Clip c = TargetSet::read(robot, files[k], a.rate_hz);
        ClipEval r = eval_clip(robot, c, policy_fn ? &policy_fn : nullptr, o);
        r.source = files[k];
        validate::Series er{"joint error (rad), episode 0", {}, {}, {31, 119, 180}, false};
        validate::Series ti{"base tilt (rad), episode 0", {}, {}, {214, 39, 40}, false};
        for (std::size_t s = 0; s < r.error_curve.size(); ++s) {
          er.x.push_back(static_cast<double>(s + 1) * 0.012);
          er.y.push_back(r.error_curve[s]);
          ti.x.push_back(static_cast<double>(s + 1) * 0.012);
          ti.y.push_back(r.tilt_curve[s]);
        }
        validate::PlotOptions po;
        po.title = r.name;
        po.x_label = "s";
        if (!er.x.empty())
          validate::line_plot_png((fs::path(a.output) / "figures" / (r.name + ".png")).string(),
                                  {er, ti}, po);
        if (a.animation) {
          files::write_atomic(
              (fs::path(a.output) / "figures" / (r.name + "_robot.png")).string(),
              snapshot_strip_png(r));
          files::write_atomic((fs::path(a.output) / "figures" / (r.name + ".gif")).string(),
                              animation_gif(r));
        }
        if (!a.quiet)
          std::fprintf(stderr, "[%zu/%zu] %s: %d/%d falls, joint error %.4f rad\n", k + 1,
                       files.size(), r.name.c_str(), r.falls, r.episodes, r.joint_error_rad);
        out.push_back(std::move(r));
      } catch (const Error& e) {
        failures.push_back(e.what());
        std::fprintf(stderr, "failed: %s\n", e.what());
      }
    }
    const std::string j = eval_json(out, desc, o, failures);
    files::write_atomic((fs::path(a.output) / "eval.json").string(), j);
    files::write_atomic((fs::path(a.output) / "eval.html").string(), eval_html(out, desc, o, failures));
    write_json(a.json, j);
    int eps = 0, falls = 0;
    for (const ClipEval& c : out) eps += c.episodes, falls += c.falls;
    if (!a.quiet)
      std::printf("%s: %zu clips, %d/%d episodes without a fall, %zu failed\n",
                  (fs::path(a.output) / "eval.html").c_str(), out.size(), eps - falls, eps,
                  failures.size());
    if (out.empty()) return 2;
    return failures.empty() ? 0 : 1;
  } catch (const std::exception& e) {
    return fatal("eval", e.what());
  }
}

int run_bench(const BenchArgs& a) {
  try {
    const mapper::RobotModel& robot = mapper::RobotModel::nao();
    BenchOptions o;
    o.seconds = a.seconds;
    o.threads = threads_for(a.threads, 1);
    o.envs = static_cast<std::size_t>(a.envs);
    const BenchResult r = bench(robot, o);
    // Policy inference and a PPO update on the same sizes.
    nn::PpoOptions po;
    nn::Ppo ppo(kObsSize, kActionSize, a.envs, po, 1);
    std::vector<float> obs(static_cast<std::size_t>(a.envs) * kObsSize, 0.1f),
        act(static_cast<std::size_t>(a.envs) * kActionSize), rew(static_cast<std::size_t>(a.envs), 0.5f);
    std::vector<std::uint8_t> done(static_cast<std::size_t>(a.envs), 0);
    using C = std::chrono::steady_clock;
    const auto ti = C::now();
    int reps = 0;
    do {
      ppo.model().mean_action(obs.data(), 1, act.data());
      ++reps;
    } while (std::chrono::duration<double>(C::now() - ti).count() < 0.5);
    const double infer_us = 1e6 * std::chrono::duration<double>(C::now() - ti).count() / reps;
    for (int s = 0; s < po.steps_per_env; ++s) {
      ppo.act(obs.data(), act.data());
      ppo.record(rew.data(), done.data(), nullptr);
    }
    const auto tu = C::now();
    ppo.update(obs.data());
    const double update_s = std::chrono::duration<double>(C::now() - tu).count();
    nlohmann::ordered_json j;
    j["envs"] = r.envs;
    j["threads"] = r.threads;
    j["env_steps_per_s"] = r.env_steps_per_s;
    j["physics_steps_per_env_step"] = o.env.decimation;  // physics steps per policy step
    j["env_physics_steps_per_s"] = r.env_physics_per_s;
    j["bare_mj_step_per_s"] = r.mj_step_per_s_threads;
    j["bare_mj_step_per_s_one_thread"] = r.mj_step_per_s;
    j["env_vs_bare"] = r.efficiency();
    j["policy_inference_us"] = infer_us;
    j["ppo_update_s"] = update_s;
    j["ppo_update_samples"] = a.envs * po.steps_per_env;
    const std::string text = j.dump(1) + "\n";
    if (!a.quiet)
      std::printf(
          "%zu envs on %d threads: %.0f env steps/s (%.0f physics steps/s), bare mj_step %.0f/s "
          "on %d threads: %.0f%%; policy %.1f us per observation; PPO update %.3f s for %d "
          "samples\n",
          r.envs, r.threads, r.env_steps_per_s, r.env_physics_per_s, r.mj_step_per_s_threads,
          r.threads, 100 * r.efficiency(), infer_us, update_s, a.envs * po.steps_per_env);
    write_json(a.json, text);
    return 0;
  } catch (const std::exception& e) {
    return fatal("bench", e.what());
  }
}

const Api kApi{run_model, run_train, run_eval, run_bench};

}  // namespace

}  // namespace h3d::sim

H3D_DEFINE_MODULE("sim", H3D_STAMP_SIM, &h3d::sim::kApi)
