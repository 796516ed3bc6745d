// h3d dataset and h3d train-net: limb-specification datasets and training the angle signal network.

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>

#include <nlohmann/json.hpp>

#include "cli/commands.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "mapper/dataset.hpp"
#include "mapper/train.hpp"
#include "validate/plot.hpp"

namespace fs = std::filesystem;

namespace h3d::cli {

namespace {

struct DatasetArgs {
  std::vector<std::string> inputs;
  std::string output, mode = "heading";
  bool no_mirror = false, quiet = false;
  double validation = 0.2;
  std::uint64_t seed = 1;
  std::size_t random_poses = 0;
  int jobs = 0;
};

struct TrainArgs {
  std::string dataset, output, log, plot, activation = "relu", schedule = "plateau", arch = "full";
  std::vector<int> hidden{128, 128}, leg_hidden;
  std::string features = "rich", output_layer = "sigmoid";
  double random_pose_scale = 1.0, random_pose_tilt = 10;
  bool no_bn = false, quiet = false, arm_sees_legs = false;
  int epochs = 3000, batch = 64, check_every = 10, patience = 10, early_stop = 0, jobs = 0;
  double lr = 1e-3, eps = 1e-5, clip = 1.0, min_lr = 1e-6, max_seconds = 0, w_trans = 1, w_quat = 1,
         rotation_smoothing = 1, collision_weight = 10, collision_margin_mm = 5;
  std::size_t robot_samples = 0, random_poses = 30000;
  double teacher_weight = 0;
  int teacher_epochs = 0;
  std::string teacher_model;
  std::uint64_t seed = 1;
};

int run_dataset(const DatasetArgs& a) {
  mapper::DatasetOptions opt;
  if (!mapper::parse_spec_mode(a.mode, &opt.spec.mode)) {
    std::fprintf(stderr, "h3d dataset: error: --mode must be heading, paper or robust\n");
    return 2;
  }
  opt.mirror = !a.no_mirror;
  opt.validation = a.validation;
  opt.seed = a.seed;
  opt.random_poses = a.random_poses;
  opt.threads = a.jobs;
  opt.quiet = a.quiet;
  mapper::LimbDataset d;
  try {
    d = mapper::build_dataset(a.inputs, opt);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d dataset: error: %s\n", e.what());
    return 2;
  }
  if (a.quiet)
    for (const auto& f : d.failures) std::fprintf(stderr, "failed: %s\n", f.c_str());
  d.save(a.output);
  std::size_t val_clips = 0;
  for (auto v : d.validation) val_clips += v;
  std::printf(
      "%s: %zu frames of %zu clips (%zu training clips, %zu validation clips, %s mode), %zu inputs "
      "failed\n",
      a.output.c_str(), d.frames(), d.clip_names.size(), d.clip_names.size() - val_clips, val_clips,
      d.spec_mode.c_str(), d.failures.size());
  return d.failures.empty() ? 0 : 1;
}

int run_train(const TrainArgs& a) {
  auto usage = [](const std::string& m) {
    std::fprintf(stderr, "h3d train-net: error: %s\n", m.c_str());
    return 2;
  };
  mapper::LimbDataset data;
  try {
    data = mapper::LimbDataset::load(a.dataset);
  } catch (const Error& e) {
    return usage(e.what());
  }
  mapper::TrainOptions opt;
  opt.net.hidden = a.hidden;
  opt.arch = a.arch;
  opt.limbs.arm_hidden = a.hidden;
  opt.limbs.leg_hidden = a.leg_hidden.empty() ? a.hidden : a.leg_hidden;
  for (int f = 0; f < 3; ++f)
    if (a.features == mapper::kLimbFeatureNames[f]) opt.limbs.features = f;
  opt.limbs.arm_sees_legs = a.arm_sees_legs;
  opt.output = a.output_layer == "clamp" ? mapper::NetOutput::kClamp : mapper::NetOutput::kSigmoid;
  opt.net.batch_norm = !a.no_bn;
  opt.net.activation =
      a.activation == "elu" ? nn::Activation::kELU : nn::Activation::kReLU;
  opt.net.outputs = static_cast<int>(mapper::RobotModel::nao().dof());
  opt.max_epochs = a.epochs;
  opt.schedule = a.schedule;
  opt.batch = a.batch;
  opt.lr = a.lr;
  opt.adam_eps = a.eps;
  opt.clip_norm = a.clip;
  opt.check_every = a.check_every;
  opt.plateau_patience = a.patience;
  opt.early_stop_checks = a.early_stop;
  opt.min_lr = a.min_lr;
  opt.max_seconds = a.max_seconds;
  opt.robot_samples = a.robot_samples;
  opt.random_poses = a.random_poses;
  opt.random_pose_scale = a.random_pose_scale;
  opt.random_pose_tilt_deg = a.random_pose_tilt;
  opt.teacher_weight = a.teacher_weight;
  opt.teacher_epochs = a.teacher_epochs;
  opt.teacher_model = a.teacher_model;
  opt.seed = a.seed;
  opt.threads = a.jobs;
  opt.weights.trans = a.w_trans;
  opt.weights.quat = a.w_quat;
  opt.rotation_smoothing_deg = a.rotation_smoothing;
  opt.collision.weight = a.collision_weight;
  opt.collision.margin_m = a.collision_margin_mm / 1000;
  opt.spec_mode = data.spec_mode;
  std::string why;
  if (!opt.IsValid(&why)) return usage(why);
  const bool tty = ::isatty(2) == 1;
  mapper::TrainReport rep;
  mapper::AngleNet net;
  try {
    net = mapper::train_angle_net(
        data, mapper::RobotModel::nao(), opt, &rep, [&](const mapper::EpochLog& e) {
          if (a.quiet) return;
          const bool checked = e.val_loss >= 0;
          if (!checked && !tty && e.epoch % 10 != 0) return;
          if (checked)
            std::fprintf(
                stderr,
                "%sepoch %5d  train %.4f  val NPR %.4f (pos %.4f, rot %.2f deg, contact %.2f%%)  "
                "lr %.1e  %.0f s%s",
                tty ? "\r\033[K" : "", e.epoch, e.train_loss, e.val_loss, e.val_position,
                e.val_rotation_deg, 100 * e.val_contact, e.lr, e.seconds, tty ? "" : "\n");
          else
            std::fprintf(stderr, "%sepoch %5d  train %.4f  lr %.1e  %.0f s%s",
                         tty ? "\r\033[K" : "", e.epoch, e.train_loss, e.lr, e.seconds,
                         tty ? "" : "\n");
          if (tty && checked) std::fputc('\n', stderr);
          std::fflush(stderr);
        });
  } catch (const Error& e) {
    return usage(e.what());
  }
  nlohmann::ordered_json t;
  t["dataset"] = a.dataset;
  t["train_frames"] = rep.train_frames;
  t["validation_frames"] = rep.val_frames;
  t["robot_samples"] = a.robot_samples;
  t["random_poses"] = a.random_poses;
  t["random_pose_scale"] = a.random_pose_scale;
  t["random_pose_tilt_deg"] = a.random_pose_tilt;
  t["collision_weight"] = a.collision_weight;
  t["collision_margin_mm"] = a.collision_margin_mm;
  t["teacher_weight"] = a.teacher_weight;
  t["teacher_epochs"] = a.teacher_epochs;
  if (!a.teacher_model.empty()) t["teacher_model"] = a.teacher_model;
  t["epochs"] = rep.log.size();
  t["best_epoch"] = rep.best_epoch;
  t["best_validation_npr"] = rep.best_val_loss;
  t["stop"] = rep.stop_reason;
  t["batch"] = a.batch;
  t["lr"] = a.lr;
  t["adam_eps"] = a.eps;
  t["clip_norm"] = a.clip;
  t["seed"] = a.seed;
  net.info().training = t.dump();
  const std::string base = fs::path(a.output).replace_extension("").string();
  const std::string log = a.log.empty() ? base + ".csv" : a.log;
  const std::string plot = a.plot.empty() ? base + ".png" : a.plot;
  try {
    net.save(a.output);
    files::write_atomic(log, rep.csv());
    validate::Series tr{"train (minimised)", {}, {}, {31, 119, 180}, false};
    validate::Series va{"validation NPR", {}, {}, {214, 39, 40}, false};
    for (const auto& e : rep.log) {
      tr.x.push_back(e.epoch);
      tr.y.push_back(e.train_loss);
      if (e.val_loss >= 0) {
        va.x.push_back(e.epoch);
        va.y.push_back(e.val_loss);
      }
    }
    validate::PlotOptions po;
    po.title = "angle network training: " + fs::path(a.output).filename().string();
    po.x_label = "epoch";
    po.y_label = "loss";
    po.log_y = true;
    validate::line_plot_png(plot, {tr, va}, po);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d train-net: error: %s\n", e.what());
    return 1;
  }
  std::printf("%s: best validation NPR %.4f at epoch %d (%s); log %s, curve %s\n", a.output.c_str(),
              rep.best_val_loss, rep.best_epoch, rep.stop_reason.c_str(), log.c_str(),
              plot.c_str());
  return 0;
}

}  // namespace

void add_net(CLI::App& app, Registry& reg) {
  auto d = std::make_shared<DatasetArgs>();
  CLI::App* c = app.add_subcommand(
      "dataset",
      "Build a limb-specification dataset for train-net: the (T,4,7) spec of every frame of the\n"
      "inputs ((T,22,3) joints, (T,263) features, (T,4,7) specs; files, folders, HumanML3D "
      "roots),\n"
      "mirrors added, split into training and validation BY CLIP (a clip and its mirror on the "
      "same\n"
      "side). Exit 0, or 1 when some inputs failed (they are listed and left out), 2 usage error.");
  c->add_option("inputs", d->inputs,
                "Input files, folders or HumanML3D roots (may be empty with --random-poses)");
  c->add_option("-o,--output", d->output, "Dataset file (.npz)")->required();
  c->add_option("--mode", d->mode,
                "Limb specification: heading (default), paper (the seed's) or robust")
      ->check(CLI::IsMember({"heading", "paper", "robust"}));
  c->add_flag("--no-mirror", d->no_mirror, "Do not add the mirror of each clip");
  c->add_option("--validation", d->validation, "Fraction of clips held out (default 0.2)");
  c->add_option("--seed", d->seed, "Seed of the split and the random poses (default 1)");
  c->add_option("--random-poses", d->random_poses,
                "Add N random human poses of the synthetic body (one-frame clips): data the "
                "project can ship");
  c->add_option("-j,--jobs", d->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("-q,--quiet", d->quiet, "No progress display");
  reg.push_back({c, [d]() { return run_dataset(*d); }});

  auto t = std::make_shared<TrainArgs>();
  CLI::App* tc = app.add_subcommand(
      "train-net",
      "Train the angle signal network on a dataset (h3d dataset): self-supervised, the NPR loss "
      "of\n"
      "the robot's spec FK(q) against the input spec, through the forward kinematics; Adam, "
      "gradient\n"
      "clipping, ReduceLROnPlateau, the best validation checkpoint kept. Writes MODEL.npz "
      "(tensors\n"
      "named as the seed's PyTorch state dict, with metadata), MODEL.csv (per-epoch log) and\n"
      "MODEL.png (loss curves). Exit 0 done, 1 an output could not be written, 2 usage error.");
  tc->add_option("dataset", t->dataset, "Dataset file from h3d dataset")->required();
  tc->add_option("-o,--output", t->output, "Model file (.npz)")->required();
  tc->add_option("--epochs", t->epochs, "Maximum epochs (default 3000)")
      ->check(CLI::PositiveNumber);
  tc->add_option("--batch", t->batch, "Batch size (default 64)")->check(CLI::Range(2, 1 << 20));
  tc->add_option("--lr", t->lr, "Adam learning rate (default 1e-3)")->check(CLI::PositiveNumber);
  tc->add_option("--adam-eps", t->eps, "Adam eps (default 1e-5, the seed's)")
      ->check(CLI::PositiveNumber);
  tc->add_option("--clip", t->clip, "Gradient-norm clip (default 1.0)")->check(CLI::PositiveNumber);
  tc->add_option("--hidden", t->hidden, "Hidden layer widths (default 128 128)")->expected(0, 16);
  tc->add_option(
        "--arch", t->arch,
        "full: one MLP 28 -> hidden -> 21 (the seed's); limbs: an arm MLP (7 -> hidden -> 5) "
        "and a leg MLP (14 -> hidden -> 6), each shared by both sides through the mirror, "
        "HipYawPitch the mean of both legs' outputs (default full)")
      ->check(CLI::IsMember({"full", "limbs"}));
  tc->add_option("--leg-hidden", t->leg_hidden,
                 "limbs: hidden widths of the leg network (default: those of --hidden)")
      ->expected(0, 16);
  tc->add_option("--features", t->features,
                 "limbs: inputs per limb: raw (its 7 spec values), frame (position and rotation "
                 "matrix, 12) or rich (position, quaternion, rotation matrix, reach and direction, "
                 "20; default)")
      ->check(CLI::IsMember({"raw", "frame", "rich"}));
  tc->add_flag("--arm-sees-legs", t->arm_sees_legs,
               "limbs: the arm MLP also takes both legs' inputs (where the thighs are decides how "
               "far a hanging arm must keep out of them)");
  tc->add_option(
        "--output-layer", t->output_layer,
        "Output layer: sigmoid (scaled to the limits, the seed's; default) or clamp (linear "
        "over the limits and clamped: reaches a limit exactly)")
      ->check(CLI::IsMember({"sigmoid", "clamp"}));
  tc->add_option("--activation", t->activation, "relu (default) or elu")
      ->check(CLI::IsMember({"relu", "elu"}));
  tc->add_flag("--no-batch-norm", t->no_bn, "Hidden layers without BatchNorm");
  tc->add_option("--robot-samples", t->robot_samples,
                 "Add N robot-reachable specs (random angles within the limits through FK) to the "
                 "training set");
  tc->add_option("--schedule", t->schedule,
                 "plateau (the seed's ReduceLROnPlateau, default) or cosine (decay to --min-lr "
                 "over --epochs)")
      ->check(CLI::IsMember({"plateau", "cosine"}));
  tc->add_option(
      "--random-poses", t->random_poses,
      "Add N random human poses of the synthetic body to the training set (default 30000; they "
      "teach the network the poses a few clips do not show)");
  tc->add_option(
        "--random-pose-scale", t->random_pose_scale,
        "Scale of the random poses' joint ranges (default 1: the full human range; smaller "
        "keeps them nearer everyday poses)")
      ->check(CLI::Range(0.05, 1.5));
  tc->add_option(
        "--random-pose-tilt", t->random_pose_tilt,
        "Degrees: random pitch and roll of the whole body of the random poses (default 10)")
      ->check(CLI::Range(0.0, 180.0));
  tc->add_option(
        "--teacher-weight", t->teacher_weight,
        "Weight of |q - q_ik|^2 against the IK's solution of each training sample (default 0: off)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--teacher-model", t->teacher_model,
                 "The teacher is this model's angles instead of the IK's (distillation)")
      ->check(CLI::ExistingFile);
  tc->add_option("--teacher-epochs", t->teacher_epochs,
                 "Epochs over which the teacher's weight decays to 0 (default 0)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--check-every", t->check_every, "Epochs between validation checks (default 10)")
      ->check(CLI::PositiveNumber);
  tc->add_option("--patience", t->patience, "ReduceLROnPlateau patience, in checks (default 10)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--min-lr", t->min_lr, "Stop when the learning rate falls below (default 1e-6)");
  tc->add_option("--early-stop", t->early_stop,
                 "Also stop after N checks without a better validation NPR (default 0: off)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--max-seconds", t->max_seconds, "Also stop after this long (default: no limit)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--w-trans", t->w_trans, "Weight of L_trans in the loss (default 1)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--w-quat", t->w_quat, "Weight of L_quat in the loss (default 1)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option(
        "--rotation-smoothing", t->rotation_smoothing,
        "Degrees below which the loss's rotation term is quadratic (pseudo-Huber delta, default 1)")
      ->check(CLI::PositiveNumber);
  tc->add_option("--collision-weight", t->collision_weight,
                 "Self-collision penalty at contact, as in h3d map (default 10; 0 = off)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--collision-margin", t->collision_margin_mm,
                 "mm: capsule pairs closer than this are pushed apart (default 5)")
      ->check(CLI::Range(0.01, 199.0));
  tc->add_option("--seed", t->seed,
                 "Seed of the initialisation, shuffling and robot samples (default 1)");
  tc->add_option("--log", t->log, "CSV log (default MODEL.csv)");
  tc->add_option("--plot", t->plot, "Loss-curve PNG (default MODEL.png)");
  tc->add_option("-j,--jobs", t->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  tc->add_flag("-q,--quiet", t->quiet, "No progress lines");
  reg.push_back({tc, [t]() { return run_train(*t); }});
}

}  // namespace h3d::cli
