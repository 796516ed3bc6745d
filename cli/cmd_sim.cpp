// h3d sim model|train|eval|bench: the simulator stage (sim/api.hpp), run by the module
// libh3d_sim.so, loaded only when one of these commands runs (MuJoCo, ONNX and MPI stay out of
// every other command's start-up).

#include <cstdio>
#include <memory>

#include "cli/commands.hpp"
#include "formats/error.hpp"
#include "formats/plugin.hpp"
#include "h3d/stamp_sim.hpp"
#include "sim/api.hpp"

namespace h3d::cli {

namespace {

const sim::Api& api() { return plugin::load_api<sim::Api>("sim", H3D_STAMP_SIM); }

}  // namespace

int run_sim_eval(const sim::EvalArgs& args) { return api().eval(args); }

void add_sim(CLI::App& app, Registry& reg) {
  CLI::App* s = app.add_subcommand(
      "sim",
      "The simulator stage: NAO in MuJoCo, a PPO whole-body tracking policy, ONNX export and clip\n"
      "playback checks (pipeline.md section 4). Subcommands: model, train, eval, bench.");
  s->require_subcommand(1);

  auto m = std::make_shared<sim::ModelArgs>();
  CLI::App* cm = s->add_subcommand(
      "model",
      "Writes the MJCF of NAO that the simulator stage uses, generated from the bundled robot model\n"
      "(data/nao/nao.urdf, joint_map.json, nao.md's actuator table): floor, free base, collision\n"
      "primitives with self-collision, masses, limits, position actuators (ctrl = joint target in\n"
      "rad), the hip coupling, touch sensors, an IMU site and the crouch keyframe. Exit 0 done, 2\n"
      "error.");
  cm->add_option("-o,--output", m->output, "Output MJCF file (nao.xml)")->required();
  cm->add_flag("--no-self-collision", m->no_self_collision,
               "Robot shapes collide with the floor only");
  cm->add_option("--ankle-sphere-mm", m->ankle_sphere_mm,
                 "Upper bound of the ankle-pitch spheres' radius (default 45; the URDF's 50 mm "
                 "sphere sticks out below the sole)")
      ->check(CLI::Range(1.0, 50.0));
  cm->add_flag("-q,--quiet", m->quiet, "No message on success");
  reg.push_back({cm, [m]() { return api().model(*m); }});

  auto t = std::make_shared<sim::TrainArgs>();
  CLI::App* ct = s->add_subcommand(
      "train",
      "Trains the whole-body tracking policy with PPO on N simulated NAOs (pipeline.md section 4:\n"
      "4 ms physics, 12 ms policy step, 15 s episodes, the paper's rewards, domain randomisation).\n"
      "Each episode's target is one frame of a clip (default) or the clip as a sequence. Writes\n"
      "RUN/policy.onnx, RUN/checkpoint_K.npz, RUN/train.csv (every reward term), RUN/train.png and\n"
      "RUN/train.json. Under `mpirun -n R` the ranks train one policy together (data-parallel).\n"
      "Exit 0 done, 1 some clips failed, 2 error.");
  ct->add_option("--clips", t->clips,
                 "Angle clips (T,21) .npy or folders of them (default: the bundled clips)");
  ct->add_option("-o,--output", t->output, "Run folder")->required();
  ct->add_option("--envs", t->envs, "Environments (per MPI rank; default 64)")
      ->check(CLI::Range(1, 65536));
  ct->add_option("--iterations", t->iterations, "PPO iterations (default 300)")
      ->check(CLI::Range(1, 100000000));
  ct->add_option("--steps", t->steps_per_env, "Steps per environment per iteration (default 24)")
      ->check(CLI::Range(1, 100000));
  ct->add_option("--epochs", t->epochs, "PPO epochs per iteration (default 5)")
      ->check(CLI::Range(1, 1000));
  ct->add_option("--minibatches", t->minibatches, "Minibatches per epoch (default 4)")
      ->check(CLI::Range(1, 100000));
  ct->add_option("--lr", t->lr, "Initial learning rate (adaptive on KL; default 1e-3)")
      ->check(CLI::PositiveNumber);
  ct->add_option("--entropy", t->entropy, "Entropy bonus coefficient (default 0.008)")
      ->check(CLI::NonNegativeNumber);
  ct->add_flag("--fixed-lr", t->fixed_lr, "Keep the learning rate (no adaptation on the KL)");
  ct->add_flag("--no-obs-norm", t->no_obs_norm, "No running observation normalisation");
  ct->add_option("--init-std", t->init_std, "Initial action std (default 1)")
      ->check(CLI::Range(1e-3, 10.0));
  ct->add_option("--seed", t->seed, "Random seed (default 1)");
  ct->add_option("-j,--jobs", t->threads, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  ct->add_option("--shards", t->shards,
                 "Split the environments into S blocks that behave as S MPI ranks would (one\n"
                 "process reproducing `mpirun -n S` with --envs / S each, bit for bit; the blocks'\n"
                 "updates run on threads: --shards 2 trains about 1.4x faster on 2 cores)")
      ->check(CLI::Range(1, 4096));
  ct->add_option("--resume", t->resume, "Continue from a checkpoint file or a run folder's last");
  ct->add_option("--checkpoint-every", t->checkpoint_every,
                 "Iterations between checkpoints (default 50)")
      ->check(CLI::Range(1, 100000000));
  ct->add_flag("--sequence", t->sequence, "Targets: each clip played as a sequence");
  ct->add_option("--action-base", t->action_base,
                 "What the action (x 0.2 rad) is added to: default (the crouch, the seed's),\n"
                 "target (the episode's target: a = 0 plays it open loop), arms (the target for\n"
                 "the arms, the crouch for the legs) or balanced (the target made statically\n"
                 "balanced: symmetric legs, both feet on the floor, the centre of mass over them)")
      ->check(CLI::IsMember({"default", "target", "arms", "balanced"}));
  ct->add_flag("--reward-on-base", t->reward_on_base,
               "The dof_target reward measures the joints against the pose the action base plays\n"
               "(with --action-base balanced: the balanced target) instead of the clip's target");
  ct->add_option("--target-blend-s", t->target_blend_s,
                 "Move each episode's target from the crouch to the sampled frame over this many\n"
                 "seconds (minimum jerk); 0 (default): the seed's jump at the first step")
      ->check(CLI::Range(0.0, 60.0));
  ct->add_flag("!--no-randomize", t->randomize, "No domain randomisation");
  ct->add_option("--episode-s", t->episode_s, "Episode length in seconds (default 15)")
      ->check(CLI::Range(0.1, 3600.0));
  ct->add_flag("-q,--quiet", t->quiet, "No progress display");
  ct->add_option("--json", t->json, "Write the JSON summary here too (- for stdout)");
  reg.push_back({ct, [t]() {
                  t->command = joined_command_line();
                  return api().train(*t);
                }});

  auto e = std::make_shared<sim::EvalArgs>();
  CLI::App* ce = s->add_subcommand(
      "eval",
      "Plays clips on the simulated NAO: angle files (T,21) at 20 fps (h3d map's nao_angles/) or\n"
      "controller clips (h3d export). --policy none plays the targets open loop through the PD\n"
      "actuators; otherwise the policy tracks them. Writes OUT/eval.json (per clip: episodes,\n"
      "falls, joint_error_rad, undesired contacts, feet-flat score) and OUT/eval.html. Exit 0\n"
      "done, 1 some clips failed, 2 error.");
  ce->add_option("--policy", e->policy,
                 "RUN folder, checkpoint .npz, policy .onnx (run by OpenCV's dnn), default (the\n"
                 "bundled policy), none (open loop) or zero (zero actions of --action-base)");
  ce->add_option("--action-base", e->action_base,
                 "With --policy zero: default (hold the crouch), target (= none), arms or balanced")
      ->check(CLI::IsMember({"default", "target", "arms", "balanced"}));
  ce->add_option("--clips", e->clips, "Clips or folders (default: the bundled clips)");
  ce->add_option("-o,--output", e->output, "Output folder")->required();
  ce->add_option("--episodes", e->episodes, "Episodes per clip (default 1)")
      ->check(CLI::Range(1, 100000));
  ce->add_option("--randomize", e->randomize, "Domain randomisation on|off (default on)")
      ->transform(CLI::CheckedTransformer(std::map<std::string, bool>{{"on", true}, {"off", false}}));
  ce->add_option("--seed", e->seed, "Random seed (default 1)");
  ce->add_option("-j,--jobs", e->threads, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  ce->add_option("--fps", e->rate_hz, "Frame rate of (T,21) angle clips (default 20)")
      ->check(CLI::Range(1.0, 1000.0));
  ce->add_flag("--animation", e->animation,
               "Also draw the simulated robot of each clip's first episode (headless): an\n"
               "animation OUT/figures/NAME.gif (side and front view) and 12 side views in\n"
               "OUT/figures/NAME_robot.png");
  ce->add_flag("-q,--quiet", e->quiet, "No progress display");
  ce->add_option("--json", e->json, "Write the JSON summary here too (- for stdout)");
  reg.push_back({ce, [e]() { return api().eval(*e); }});

  auto b = std::make_shared<sim::BenchArgs>();
  CLI::App* cb = s->add_subcommand(
      "bench",
      "Environment throughput against a bare mj_step loop on the same model, in one run:\n"
      "env_steps_per_s, physics_steps_per_env_step, bare_mj_step_per_s, policy inference and PPO\n"
      "update times. Exit 0 done, 2 error.");
  cb->add_option("--envs", b->envs, "Environments (default 64)")->check(CLI::Range(1, 65536));
  cb->add_option("-j,--jobs", b->threads, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  cb->add_option("--seconds", b->seconds, "Time per measurement (default 3)")
      ->check(CLI::Range(0.1, 3600.0));
  cb->add_flag("-q,--quiet", b->quiet, "Only the JSON");
  cb->add_option("--json", b->json, "Write the figures as JSON here (- for stdout)");
  reg.push_back({cb, [b]() { return api().bench(*b); }});
}

}  // namespace h3d::cli
