#include "mapper/train.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <numeric>

#include "converters/synth.hpp"
#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/src/ik_problem.hpp"

namespace h3d::mapper {

bool TrainOptions::IsValid(std::string* why) const {
  auto no = [why](const char* w) {
    if (why) *why = w;
    return false;
  };
  if (!net.IsValid(why)) return false;
  if (net.inputs != 28) return no("the network must take the 28 values of a limb specification");
  if (max_epochs < 1) return no("max_epochs must be >= 1");
  if (batch < 2) return no("batch must be >= 2 (BatchNorm needs batch statistics)");
  if (!(lr > 0) || !(adam_eps > 0) || !(clip_norm > 0))
    return no("lr, adam_eps and clip_norm must be > 0");
  if (!(plateau_factor > 0 && plateau_factor < 1)) return no("plateau_factor must be in (0, 1)");
  if (plateau_patience < 0 || check_every < 1)
    return no("plateau_patience >= 0 and check_every >= 1 needed");
  if (!(rotation_smoothing_deg > 0)) return no("rotation_smoothing_deg must be > 0");
  if (arch != "full" && arch != "limbs") return no("arch must be full or limbs");
  if (!(random_pose_scale > 0 && random_pose_scale <= 1.5))
    return no("random_pose_scale must be in (0, 1.5]");
  if (!(random_pose_tilt_deg >= 0 && random_pose_tilt_deg <= 180))
    return no("random_pose_tilt_deg must be in [0, 180]");
  if (schedule != "plateau" && schedule != "cosine")
    return no("schedule must be plateau or cosine");
  if (!collision.IsValid(why)) return false;
  return weights.IsValid(why);
}

std::string TrainReport::csv() const {
  std::string out =
      "epoch,train_loss,val_loss,val_position,val_rotation_deg,lr,seconds,val_contact\n";
  char line[256];
  for (const EpochLog& e : log) {
    std::snprintf(line, sizeof line, "%d,%.9g,%.9g,%.9g,%.9g,%.9g,%.3f,%.6g\n", e.epoch,
                  e.train_loss, e.val_loss, e.val_position, e.val_rotation_deg, e.lr, e.seconds,
                  e.val_contact);
    out += line;
  }
  return out;
}

std::vector<float> robot_reachable_specs(const RobotModel& model, std::size_t n,
                                         std::uint64_t seed) {
  nn::Rng rng(seed);
  std::vector<float> out(n * 28);
  std::vector<double> q(model.dof());
  FkData<double> fk;
  double spec[28];
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = 0; j < model.dof(); ++j) {
      const double lo = model.lower()[static_cast<long>(j)],
                   hi = model.upper()[static_cast<long>(j)];
      q[j] = lo + (hi - lo) * rng.uniform();
    }
    robot_spec(model, q.data(), fk, spec);
    for (int k = 0; k < 28; ++k)
      out[i * 28 + static_cast<std::size_t>(k)] = static_cast<float>(spec[k]);
  }
  return out;
}

NprReport evaluate_net(const AngleNet& net, const RobotModel& model, const float* specs,
                       std::size_t frames, int threads, double* contact_fraction) {
  const int nt =
      std::max(1, std::min<int>(batch::thread_count(threads), static_cast<int>(frames / 256 + 1)));
  std::vector<NprMean> means(static_cast<std::size_t>(nt));
  std::unique_ptr<SelfCollision> sc;
  if (contact_fraction) sc = std::make_unique<SelfCollision>(model);
  std::vector<std::size_t> contacts(static_cast<std::size_t>(nt), 0);
  const std::array<double, 4> lengths = limb_lengths(model);
  const std::size_t chunk =
      (frames + static_cast<std::size_t>(nt) - 1) / static_cast<std::size_t>(nt);
  batch::parallel_for(static_cast<std::size_t>(nt), nt, [&](std::size_t c, int) {
    const std::size_t a = c * chunk, b = std::min(frames, a + chunk);
    if (a >= b) return;
    AnglePredictor pred(net);
    std::vector<float> q((b - a) * model.dof());
    pred.predict(specs + a * 28, b - a, q.data());
    FkData<double> fk;
    std::vector<double> qd(model.dof()), d(sc ? sc->pairs().size() : 0);
    double p[28], t[28];
    for (std::size_t i = a; i < b; ++i) {
      for (std::size_t j = 0; j < model.dof(); ++j) qd[j] = q[(i - a) * model.dof() + j];
      robot_spec(model, qd.data(), fk, p);
      for (int k = 0; k < 28; ++k) t[k] = specs[i * 28 + static_cast<std::size_t>(k)];
      means[c].add(npr_report(p, t, lengths));
      if (sc) {
        sc->distances(fk, d.data());
        contacts[c] += std::any_of(d.begin(), d.end(), [](double v) { return v < 0; });
      }
    }
  });
  if (contact_fraction)
    *contact_fraction = frames ? static_cast<double>(std::accumulate(
                                     contacts.begin(), contacts.end(), std::size_t{0})) /
                                     static_cast<double>(frames)
                               : 0.0;
  NprMean all;
  NprReport sum{};
  std::size_t n = 0;
  for (const NprMean& m : means) {
    if (m.count() == 0) continue;
    const NprReport r = m.mean();
    const double w = static_cast<double>(m.count());
    sum.trans += w * r.trans;
    sum.quat += w * r.quat;
    sum.total += w * r.total;
    for (int k = 0; k < 4; ++k) {
      sum.limbs[k].position += w * r.limbs[k].position;
      sum.limbs[k].position_m += w * r.limbs[k].position_m;
      sum.limbs[k].rotation_deg += w * r.limbs[k].rotation_deg;
    }
    n += m.count();
  }
  if (n == 0) return sum;
  const double inv = 1.0 / static_cast<double>(n);
  sum.trans *= inv, sum.quat *= inv, sum.total *= inv;
  for (auto& l : sum.limbs) l.position *= inv, l.position_m *= inv, l.rotation_deg *= inv;
  return sum;
}

AngleNet train_angle_net(const LimbDataset& data, const RobotModel& model, const TrainOptions& opt,
                         TrainReport* report_out,
                         const std::function<void(const EpochLog&)>& progress) {
  std::string why;
  if (!opt.IsValid(&why)) throw Error("invalid training options: " + why);
  if (opt.arch == "full" && static_cast<std::size_t>(opt.net.outputs) != model.dof())
    throw Error("the network has " + std::to_string(opt.net.outputs) + " outputs, the robot " +
                std::to_string(model.dof()) + " joints");
  const auto t0 = std::chrono::steady_clock::now();
  TrainReport report;

  // The training set: the dataset's training clips and robot-reachable specs; validation: its
  // held-out clips.
  std::vector<float> train, val;
  for (std::size_t i : data.split(false))
    train.insert(train.end(), &data.spec[i * 28], &data.spec[i * 28] + 28);
  for (std::size_t i : data.split(true))
    val.insert(val.end(), &data.spec[i * 28], &data.spec[i * 28] + 28);
  if (opt.random_poses > 0) {
    SpecOptions so;
    parse_spec_mode(opt.spec_mode, &so.mode);
    converters::RandomPoseOptions ro;
    ro.arm = ro.leg = ro.spine = opt.random_pose_scale;
    ro.body_tilt = opt.random_pose_tilt_deg;
    const std::vector<double> poses =
        converters::random_poses(opt.random_poses, opt.seed ^ 0x9e37ULL, ro);
    double spec[28];
    for (std::size_t i = 0; i < opt.random_poses; ++i) {
      limb_spec(poses.data() + i * 66, 1, so, spec);
      for (double v : spec) train.push_back(static_cast<float>(v));
    }
  }
  if (opt.robot_samples > 0) {
    const std::vector<float> r =
        robot_reachable_specs(model, opt.robot_samples, opt.seed ^ 0x5eedULL);
    train.insert(train.end(), r.begin(), r.end());
  }
  const std::size_t n_train = train.size() / 28, n_val = val.size() / 28;
  if (n_train < 2) throw Error("the training split has fewer than 2 frames");
  report.train_frames = n_train;
  report.val_frames = n_val;
  const float* val_specs =
      n_val ? val.data() : train.data();  // without held-out clips, check on training
  const std::size_t n_check = n_val ? n_val : std::min<std::size_t>(n_train, 4096);

  AngleNet net = opt.arch == "limbs" ? AngleNet(opt.net, opt.limbs, LimbLayout::from_model(model),
                                                model.lower(), model.upper())
                                     : AngleNet(opt.net, model.lower(), model.upper());
  net.set_output(opt.output);
  net.info().spec_mode = opt.spec_mode;
  net.info().hand_offset = opt.hand_offset;
  nn::Rng rng(opt.seed);
  net.init(rng);
  nn::Adam<double> adam(nn::AdamOptions{opt.lr, 0.9, 0.999, opt.adam_eps, 0});
  nn::ReduceLROnPlateau plateau(opt.plateau_factor, opt.plateau_patience);
  double lr = opt.lr;

  IkOptions ik;
  ik.weights = opt.weights;
  ik.rotation_smoothing_deg = opt.rotation_smoothing_deg;
  ik.collision = opt.collision;
  const int threads = batch::thread_count(opt.threads);
  std::vector<std::unique_ptr<detail::IkProblem>> problems;
  for (int t = 0; t < threads; ++t)
    problems.push_back(std::make_unique<detail::IkProblem>(model, ik));

  // The teacher: each training sample's IK solution (cold starts), solved once, in parallel.
  std::vector<double> teacher;
  if (opt.teacher_weight > 0 && opt.teacher_epochs > 0 && !opt.teacher_model.empty()) {
    const AngleNet t = AngleNet::load(opt.teacher_model);
    if (t.outputs() != static_cast<int>(model.dof()))
      throw Error(opt.teacher_model, "the teacher has " + std::to_string(t.outputs()) +
                                         " outputs, the robot " + std::to_string(model.dof()) +
                                         " joints");
    std::vector<float> qt(n_train * model.dof());
    AnglePredictor(t).predict(train.data(), n_train, qt.data());
    teacher.assign(qt.begin(), qt.end());
  } else if (opt.teacher_weight > 0 && opt.teacher_epochs > 0) {
    teacher.resize(n_train * model.dof());
    IkOptions tik = ik;
    tik.warm_start = false;
    const std::size_t per_t =
        (n_train + static_cast<std::size_t>(threads) - 1) / static_cast<std::size_t>(threads);
    batch::parallel_for(static_cast<std::size_t>(threads), threads, [&](std::size_t c, int) {
      IkSolver solver(model, tik);
      double target[28];
      for (std::size_t i = c * per_t; i < std::min(n_train, (c + 1) * per_t); ++i) {
        for (int k = 0; k < 28; ++k) target[k] = train[i * 28 + static_cast<std::size_t>(k)];
        solver.solve(target, teacher.data() + i * model.dof(), false, nullptr);
      }
    });
  }
  std::vector<std::size_t> order(n_train);
  std::iota(order.begin(), order.end(), 0);
  const std::size_t B = static_cast<std::size_t>(opt.batch);
  nn::Mat<double> X, Q, dZ;
  std::vector<double> sample_loss;
  std::vector<nn::Tensor> best_state = net.state();
  double best = std::numeric_limits<double>::infinity();
  int checks_without_gain = 0;
  const std::size_t dof = model.dof();

  for (int epoch = 1; epoch <= opt.max_epochs; ++epoch) {
    for (std::size_t i = n_train; i > 1; --i)  // Fisher-Yates with the reproducible generator
      std::swap(order[i - 1], order[static_cast<std::size_t>(rng.next() % i)]);
    double loss_sum = 0;
    std::size_t batches = 0;
    const double lambda =
        teacher.empty() || epoch > opt.teacher_epochs
            ? 0.0
            : opt.teacher_weight *
                  (1.0 - static_cast<double>(epoch - 1) / static_cast<double>(opt.teacher_epochs));
    for (std::size_t b0 = 0; b0 + 1 < n_train; b0 += B) {
      const std::size_t nb = std::min(B, n_train - b0);
      if (nb < 2) break;  // a last batch of one sample cannot use batch statistics
      X.resize(28, static_cast<Eigen::Index>(nb));
      for (std::size_t j = 0; j < nb; ++j)
        for (int k = 0; k < 28; ++k)
          X(k, static_cast<Eigen::Index>(j)) =
              train[order[b0 + j] * 28 + static_cast<std::size_t>(k)];
      net.zero_grad();
      const nn::Mat<double>& raw = net.forward(X, true);  // valid until the next forward
      Q = raw;
      net.scale_outputs(Q);
      dZ.setZero(Q.rows(), Q.cols());
      sample_loss.assign(nb, 0.0);
      // dL/dq per sample through the forward kinematics, in parallel over samples.
      const std::size_t per =
          (nb + static_cast<std::size_t>(threads) - 1) / static_cast<std::size_t>(threads);
      batch::parallel_for(static_cast<std::size_t>(threads), threads, [&](std::size_t c, int) {
        detail::IkProblem& pb = *problems[c];
        std::vector<double> x(dof), g(dof), target(28);
        for (std::size_t j = c * per; j < std::min(nb, (c + 1) * per); ++j) {
          const auto col = static_cast<Eigen::Index>(j);
          for (int k = 0; k < 28; ++k) target[static_cast<std::size_t>(k)] = X(k, col);
          pb.set_target(target.data());
          for (std::size_t d = 0; d < dof; ++d)
            pb.q()[static_cast<long>(d)] = Q(static_cast<long>(d), col);
          for (std::size_t gi = 0; gi < pb.groups().size(); ++gi) {
            const auto& dofs = pb.groups()[gi].dofs;
            for (std::size_t k = 0; k < dofs.size(); ++k) x[k] = Q(dofs[k], col);
            sample_loss[j] += pb.cost_gradient(static_cast<int>(gi), x.data(), g.data());
            if (lambda > 0) {
              const double* qt = teacher.data() + order[b0 + j] * dof;
              for (std::size_t k = 0; k < dofs.size(); ++k) {
                const double d = x[k] - qt[dofs[k]];
                sample_loss[j] += lambda * d * d / static_cast<double>(dof);
                g[k] += 2 * lambda * d / static_cast<double>(dof);
              }
            }
            for (std::size_t k = 0; k < dofs.size(); ++k)
              dZ(dofs[k], col) =
                  net.output_gradient(dofs[k], raw(dofs[k], col), g[k]) / static_cast<double>(nb);
          }
        }
      });
      net.backward(dZ);
      nn::clip_grad_norm(net.params(), opt.clip_norm);
      adam.set_lr(lr);
      adam.step(net.params());
      loss_sum +=
          std::accumulate(sample_loss.begin(), sample_loss.end(), 0.0) / static_cast<double>(nb);
      ++batches;
    }
    EpochLog e;
    e.epoch = epoch;
    e.train_loss = batches ? loss_sum / static_cast<double>(batches) : 0;
    e.lr = lr;
    const bool last = epoch == opt.max_epochs;
    if (epoch % opt.check_every == 0 || last || epoch == 1) {
      const NprReport r = evaluate_net(net, model, val_specs, n_check, threads, &e.val_contact);
      e.val_loss = r.total;
      e.val_position =
          (r.limbs[0].position + r.limbs[1].position + r.limbs[2].position + r.limbs[3].position) /
          4;
      e.val_rotation_deg = (r.limbs[0].rotation_deg + r.limbs[1].rotation_deg +
                            r.limbs[2].rotation_deg + r.limbs[3].rotation_deg) /
                           4;
      if (r.total < best) {
        best = r.total;
        best_state = net.state();
        report.best_epoch = epoch;
        checks_without_gain = 0;
      } else {
        ++checks_without_gain;
      }
      if (epoch % opt.check_every == 0 && opt.schedule == "plateau") lr = plateau.step(r.total, lr);
    }
    if (opt.schedule == "cosine")
      lr = opt.min_lr + 0.5 * (opt.lr - opt.min_lr) *
                            (1 + std::cos(M_PI * static_cast<double>(epoch) /
                                          static_cast<double>(opt.max_epochs)));
    e.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    report.log.push_back(e);
    if (progress) progress(e);
    if (opt.schedule == "plateau" && lr < opt.min_lr) {
      report.stop_reason = "learning rate below " + std::to_string(opt.min_lr);
      break;
    }
    if (opt.early_stop_checks > 0 && checks_without_gain >= opt.early_stop_checks) {
      report.stop_reason =
          "no better validation loss in " + std::to_string(opt.early_stop_checks) + " checks";
      break;
    }
    if (opt.max_seconds > 0 && e.seconds >= opt.max_seconds) {
      report.stop_reason = "time limit";
      break;
    }
    if (last) report.stop_reason = "epoch limit";
  }
  net.load_state(best_state, "the best checkpoint");
  report.best_val_loss = best;
  if (report_out) *report_out = report;
  return net;
}

}  // namespace h3d::mapper
