// One clip's mapping by the IK or the angle signal network (see clip_mapper.hpp).

#include "mapper/clip_mapper.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/npr.hpp"
#include "mapper/src/kinematics_block.hpp"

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
    // Contacts are measured (and reported) whether or not the mapping avoids them.
    collision_ = std::make_unique<SelfCollision>(model_, setup_.ik.collision_exclude_m);
    if (setup_.ik.collision.weight > 0) {
      if (setup_.guard_iterations > 0 && !solver_) {
        IkOptions ik = setup_.ik;
        ik.max_iterations = setup_.guard_iterations;
        ik.smooth_weight = 0;
        guard_ = std::make_unique<IkSolver>(model_, ik);
      }
    }
  } else {
    solver_ = std::make_unique<IkSolver>(model_, setup_.ik);
  }
}

ClipMapper::~ClipMapper() = default;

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
  summary.frames.resize(T);
  summary.guarded_frames = 0;
  const std::array<double, 4> lengths = limb_lengths(model_);
  double pred[28];
  double clip_min = std::numeric_limits<double>::infinity();
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t i = 0; i < dof; ++i) {  // float32 sigmoid outputs: a few ulps outside
      const Eigen::Index k = static_cast<Eigen::Index>(i);
      q[t * dof + i] =
          std::clamp(static_cast<double>(qf_[t * dof + i]), model_.lower()[k], model_.upper()[k]);
    }
  // The summary's forward kinematics and closest pairs 8 frames at a time where the processor
  // can (AVX-512), of the network's angles (a guarded frame changes only its own). Each block's
  // closest pairs exact below the larger of the clip's minimum before it and 0 (so that every
  // contact is found): the clip's minimum and its contact frames are exact, most pairs cheap.
  const std::size_t lanes = solver_ ? 0 : detail::fk_block_lanes();
  if (lanes > 0 && !block_) block_ = std::make_unique<detail::FkBlock>();
  const double inf = std::numeric_limits<double>::infinity();
  double block_dist[8];
  bool prev_guarded = false;
  for (std::size_t t = 0; t < T; ++t) {
    bool guarded_now = false;
    IkFrameSummary& f = summary.frames[t];
    if (solver_) {
      solver_->solve(spec + t * 28, q + t * dof, true, nullptr, f);
      f.message = "network + IK refinement";
    } else {
      const double below = setup_.per_frame_json ? inf : std::max(clip_min, 0.0);
      if (lanes > 0) {
        if (t % lanes == 0) {
          const std::size_t n = std::min(lanes, T - t);
          detail::forward_kinematics_block(model_, q + t * dof, dof, n, *block_);
          if (collision_) collision_->min_distance8(block_->X.data()->v[0], n, below, block_dist);
        }
        detail::block_frame(*block_, t % lanes, model_.limb_links(), fk_);
      } else {
        forward_kinematics(model_, q + t * dof, fk_);
      }
      robot_spec(model_, fk_, pred);
      f = IkFrameSummary{};
      f.npr = npr_report(pred, spec + t * 28, lengths);
      f.cost = f.npr.total;
      f.message = "network";
      if (collision_) {
        f.min_distance = lanes > 0 ? block_dist[t % lanes] : collision_->min_distance(fk_, below);
        if (f.min_distance < 0 && guard_) {
          // Two starts, the better kept: the network's angles, and the frame before (written
          // free of contact), which carries a run of contact frames along as the IK's warm starts
          // do; from the network's angles alone a deep contact can end far from the target.
          // Within a run of guarded frames the frame before comes first (it is next to this
          // frame's solution: a third of the evaluations), at a run's first frame the network's.
          double* qt = q + t * dof;
          const double network_npr = f.npr.total;
          const bool carried = t > 0 && prev_guarded;
          guard_q_.assign(qt, qt + dof);
          if (carried) std::copy(qt - dof, qt, qt);
          guard_->solve(spec + t * 28, qt, true, nullptr, f);
          // The second start only where the first ends in contact or further from the target
          // than the network was (a run of deep contacts); elsewhere it changes nothing (the
          // 7 reference clips: NPR 10.60 either way) and costs a fifth of the run.
          if (t > 0 && (f.min_distance < 0 || f.npr.total > network_npr)) {
            if (!carried) std::copy(qt - dof, qt, guard_q_.begin());
            IkFrameSummary g;
            guard_->solve(spec + t * 28, guard_q_.data(), true, nullptr, g);
            if (g.cost < f.cost) {
              std::copy(guard_q_.begin(), guard_q_.end(), qt);
              g.iterations += f.iterations;
              f = g;
            }
          }
          guarded_now = true;
          f.message = "network + collision guard";
          ++summary.guarded_frames;
        }
        clip_min = std::min(clip_min, f.min_distance);
      }
    }
    f.converged = true;
    prev_guarded = guarded_now;
  }
  const std::size_t guarded = summary.guarded_frames;
  summary.finish();
  summary.guarded_frames = guarded;
  summary.converged = T;
}

std::string ClipMapper::summary_json(const IkClipSummary& summary,
                                     const std::string& spec_mode) const {
  IkClipSummary::JsonOptions jo;
  jo.per_frame = setup_.per_frame_json;
  if (setup_.use_net) {
    nlohmann::ordered_json h;
    h["method"] = "net";
    h["model"] = setup_.net->info().source;
    h["spec_mode"] = spec_mode;
    h["refine_iterations"] = setup_.refine_iterations;
    h["guard_iterations"] = collision_ && !solver_ ? setup_.guard_iterations : 0;
    std::string m = h.dump();  // {"method": ...}: its members without the braces
    jo.method_members = m.substr(1, m.size() - 2);
    jo.iterations = setup_.refine_iterations > 0 || summary.guarded_frames > 0;
  } else {
    jo.spec_mode = spec_mode;
  }
  return summary.to_json(setup_.ik, jo);
}

float angle_within(double v, double lo, double hi) {
  // Clamped first (the network's float32 sigmoid can land a few ulps outside), then rounded and
  // nudged back inside where the rounding crossed a limit.
  float f = static_cast<float>(std::clamp(v, lo, hi));
  if (static_cast<double>(f) < lo) f = std::nextafter(f, HUGE_VALF);
  if (static_cast<double>(f) > hi) f = std::nextafter(f, -HUGE_VALF);
  return f;
}

bool is_spec_shape(std::vector<std::size_t> s, std::size_t* frames) {
  while (s.size() > 2 && s.front() == 1) s.erase(s.begin());
  if (s.size() == 3 && s[1] == 4 && s[2] == 7) return *frames = s[0], true;
  if (s.size() == 2 && s[0] == 4 && s[1] == 7) return *frames = 1, true;
  if (s.size() == 2 && s[1] == 28) return *frames = s[0], true;
  return false;
}

std::size_t take_spec_clip(const converters::ClipOptions& opt, const npy::Array<double>& input,
                           std::size_t frames, std::vector<double>& spec) {
  if (opt.denorm || opt.mirror || opt.smooth_sigma > 0)
    throw Error(
        "--denorm, --mirror and --smooth apply to joints or features, but this file holds a "
        "limb specification " +
        npy::shape_str(input.shape));
  std::size_t T = frames;
  if (opt.length > 0 && opt.length < T) T = opt.length;
  if (T == 0) throw Error("empty clip (0 frames)");
  converters::check_finite(input.data.data(), 0, T * 28, 28);
  spec.assign(input.data.begin(), input.data.begin() + static_cast<long>(T * 28));
  return T;
}

std::size_t ClipMapper::map_clip(const converters::ClipOptions& clip, const SpecOptions& spec,
                                 MapClip& c) {
  std::size_t T = 0;
  c.warnings.clear();
  if (is_spec_shape(c.clip.input.shape, &T)) {
    T = take_spec_clip(clip, c.clip.input, T, c.spec);
  } else {
    T = converters::convert_human_clip(
        clip, c.clip, c.decoded,
        "(T, 4, 7) limb specifications, (T, 22, 3) joints or (T, 263) features");
    c.spec.resize(T * 28);
    SpecReport rep;
    limb_spec(c.clip.joints.data(), T, spec, c.spec.data(), &rep);
    c.warnings = c.decoded.warnings;
    for (const auto& m : rep.warnings()) c.warnings.push_back(m);
  }
  const std::size_t dof = model_.dof();
  c.q.assign(T * dof, 0.0);
  map(c.spec.data(), T, c.q.data(), c.summary);
  c.angles.resize(T * dof);
  for (std::size_t t = 0; t < T; ++t)
    for (std::size_t i = 0; i < dof; ++i) {
      const Eigen::Index k = static_cast<Eigen::Index>(i);
      c.angles[t * dof + i] = angle_within(c.q[t * dof + i], model_.lower()[k], model_.upper()[k]);
    }
  return T;
}

}  // namespace h3d::mapper
