// One clip's mapping by the IK or the angle signal network (see clip_mapper.hpp).

#include "mapper/clip_mapper.hpp"

#include <algorithm>
#include <cmath>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "mapper/npr.hpp"

namespace h3d::mapper {

ClipMapper::ClipMapper(const RobotModel& model, const MappingSetup& setup)
    : model_(model), setup_(setup) {
  if (setup_.use_net) {
    if (setup_.net == nullptr) throw Error("the network mapper needs a model");
    predictor_ = std::make_unique<AnglePredictor>(*setup_.net);
    if (setup_.refine_iterations > 0) {
      IkOptions ik = setup_.ik;
      ik.max_iterations = setup_.refine_iterations;
      ik.smooth_weight = 0;
      solver_ = std::make_unique<IkSolver>(model_, ik);
    }
  } else {
    solver_ = std::make_unique<IkSolver>(model_, setup_.ik);
  }
}

void ClipMapper::map(const double* spec, std::size_t T, double* q, IkClipSummary& summary) {
  if (!setup_.use_net) {
    solver_->solve_clip(spec, T, q, summary);
    return;
  }
  // One batched pass of the network; then each frame's NPR by forward kinematics, for the
  // summary (the mapping itself needs no kinematics).
  const std::size_t dof = model_.dof();
  specf_.assign(spec, spec + T * 28);
  qf_.resize(T * dof);
  predictor_->predict(specf_.data(), T, qf_.data());
  summary = IkClipSummary{};
  summary.frames.resize(T);
  const std::array<double, 4> lengths = limb_lengths(model_);
  NprMean mean;
  double pred[28];
  for (std::size_t t = 0; t < T; ++t) {
    for (std::size_t i = 0; i < dof; ++i) {  // float32 sigmoid outputs: a few ulps outside
      const Eigen::Index k = static_cast<Eigen::Index>(i);
      q[t * dof + i] = std::clamp(static_cast<double>(qf_[t * dof + i]), model_.lower()[k],
                                  model_.upper()[k]);
    }
    IkFrameSummary& f = summary.frames[t];
    if (solver_) {
      solver_->solve(spec + t * 28, q + t * dof, true, nullptr, f);
      f.converged = true;
      f.message = "network + IK refinement";
      summary.iterations += f.iterations;
    } else {
      robot_spec(model_, q + t * dof, fk_, pred);
      f.converged = true;
      f.npr = npr_report(pred, spec + t * 28, lengths);
      f.cost = f.npr.total;
      f.message = "network";
    }
    mean.add(f.npr);
  }
  summary.mean = mean.mean();
  summary.converged = T;
}

std::string ClipMapper::summary_json(const IkClipSummary& summary,
                                     const std::string& spec_mode) const {
  if (!setup_.use_net) return summary.to_json(setup_.ik);
  auto js = nlohmann::ordered_json::parse(summary.to_json(setup_.ik));
  js["method"] = "net";
  js["model"] = setup_.net->info().source;
  js["spec_mode"] = spec_mode;
  js["refine_iterations"] = setup_.refine_iterations;
  js.erase("algorithm");
  js.erase("derivatives");
  if (setup_.refine_iterations == 0) js.erase("iterations");
  return js.dump(1) + "\n";
}

float angle_within(double v, double lo, double hi) {
  // Clamped first (the network's float32 sigmoid can land a few ulps outside), then rounded and
  // nudged back inside where the rounding crossed a limit.
  float f = static_cast<float>(std::clamp(v, lo, hi));
  if (static_cast<double>(f) < lo) f = std::nextafter(f, HUGE_VALF);
  if (static_cast<double>(f) > hi) f = std::nextafter(f, -HUGE_VALF);
  return f;
}

}  // namespace h3d::mapper
