#include "sim/env.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include <nlohmann/json.hpp>

#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "sim/mujoco.hpp"
#include "sim/src/pool.hpp"

namespace h3d::sim {
namespace {

constexpr int kA = kActionSize;

// splitmix64: one 64-bit state per environment, seeded from (seed, index).
struct Rng {
  std::uint64_t s = 0;
  std::uint64_t next() {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  std::size_t below(std::size_t n) {
    return std::min(n - 1, static_cast<std::size_t>(uniform() * static_cast<double>(n)));
  }
};

std::uint64_t stream_seed(std::uint64_t seed, std::size_t env) {
  Rng a{seed};
  Rng b{a.next() ^ (0xD1B54A32D192ED03ull * (static_cast<std::uint64_t>(env) + 1))};
  return b.next();
}

const char* kTermNames[kRewardTerms] = {"dof_torque", "ankle_torque",       "dof_acc",
                                        "action_rate", "action",            "torso_flat",
                                        "feet_flat",   "undesired_contacts", "dof_target",
                                        "termination"};

struct EnvState {
  MjData data;
  MjData scratch;
  Rng rng;
  std::array<float, kA> target{}, last_action{};
  std::array<float, kA> goal{};  // the sampled frame (frame mode) before the blend in
  int step = 0;  // policy steps done in the episode
  int timeout_at = 0;  // policy steps after which the episode times out
  std::array<float, kA> legs_lp{};  // ActionBase::kTargetBalanced: the legs' low-passed pose
  bool legs_smoothed = false;       // legs_lp holds this episode's filter state
  double next_push = 0;
  EnvParams params;
  StepInfo info;
  std::array<double, kRewardTerms> sums{};
  bool finished = false;
  bool target_fixed = false;  // set_target() until the next reset
  EpisodeRecord record;
};

// ActionBase::kTargetBalanced: the hips' yaw-pitch is held within +-0.1 rad (larger values, which
// the mapping gives to turned-out feet, threw the servo-played poses over), and the ankles turn by
// at most 1.6 rad to bring the centre of mass over the feet.
constexpr float kBalancedHipYawPitch = 0.1f;
constexpr double kBalancedAnkleTurn = 1.6;
// ... and its legs follow the balanced pose through a first-order low-pass of this time constant (s).
constexpr double kBalancedLegLag = 0.1;

// A leg joint L<X> and its partner R<X>; roll joints mirror (R = -L in a symmetric pose).
struct LegPair {
  std::size_t l = 0, r = 0;
  bool mirrored = false;
};

std::vector<LegPair> leg_pairs(const mapper::RobotModel& robot) {
  std::vector<LegPair> pairs;
  const auto name = [&](std::size_t i) -> const std::string& {
    return robot.joints()[static_cast<std::size_t>(robot.dof_joint(i))].name;
  };
  for (std::size_t i = 0; i < robot.dof(); ++i) {
    const std::string& n = name(i);
    const bool leg = n.find("Hip") != std::string::npos || n.find("Knee") != std::string::npos ||
                     n.find("Ankle") != std::string::npos;
    if (!leg || n.empty() || n[0] != 'L') continue;
    for (std::size_t j = 0; j < robot.dof(); ++j)
      if (name(j) == "R" + n.substr(1))
        pairs.push_back({i, j, n.find("Roll") != std::string::npos});
  }
  return pairs;
}

void apply_symmetric(const std::vector<LegPair>& pairs, float* pose) {
  for (const LegPair& p : pairs) {
    const float l = pose[p.l], r = pose[p.r];
    if (p.mirrored) {
      pose[p.l] = 0.5f * (l - r);
      pose[p.r] = -pose[p.l];
    } else {
      pose[p.l] = pose[p.r] = 0.5f * (l + r);
    }
  }
}

}  // namespace

void symmetric_legs(const mapper::RobotModel& robot, float* pose) {
  apply_symmetric(leg_pairs(robot), pose);
}

const char* action_base_name(ActionBase b) {
  switch (b) {
    case ActionBase::kTarget: return "target";
    case ActionBase::kTargetArms: return "arms";
    case ActionBase::kTargetBalanced: return "balanced";
    default: return "default";
  }
}

bool parse_action_base(const std::string& name, ActionBase* b) {
  for (ActionBase x : {ActionBase::kDefaultPose, ActionBase::kTarget, ActionBase::kTargetArms,
                       ActionBase::kTargetBalanced})
    if (name == action_base_name(x)) {
      *b = x;
      return true;
    }
  return false;
}

const char* reward_term_name(int term) {
  return term >= 0 && term < kRewardTerms ? kTermNames[term] : "?";
}

void TargetSet::add(std::string name, std::size_t frames, const float* angles, double fps) {
  if (frames == 0) throw Error(name, "a target clip needs at least one frame");
  if (!(fps > 0)) throw Error(name, "a target clip's frame rate must be positive");
  Clip c;
  c.name = std::move(name);
  c.frames = frames;
  c.fps = fps;
  c.angles.assign(angles, angles + frames * kA);
  for (float v : c.angles)
    if (!std::isfinite(v)) throw Error(c.name, "a target angle is not finite");
  clips_.push_back(std::move(c));
}

TargetSet::Clip TargetSet::read(const mapper::RobotModel& robot, const std::string& path,
                                double fps) {
  const npy::Array<float> a = npy::load<float>(path);
  if (a.shape.size() != 2 || a.shape[0] == 0)
    throw Error(path, "is not a clip: shape " + npy::shape_str(a.shape) + ", expected (T, " +
                          std::to_string(robot.dof()) + ") joint angles or (N, " +
                          std::to_string(robot.controller_size()) + ") controller rows");
  TargetSet::Clip c;
  c.name = files::stem(path);
  c.frames = a.shape[0];
  const std::size_t dof = robot.dof(), W = a.shape[1];
  if (W == dof) {
    c.fps = fps;
    c.angles = a.data;
  } else if (W == robot.controller_size()) {
    // A controller clip of h3d export: the controlled joints picked by name, its rate from the
    // sidecar.
    double rate_ms = 12;
    if (files::exists(path + ".json")) {
      try {
        const nlohmann::json j = nlohmann::json::parse(files::read_text(path + ".json"));
        rate_ms = j.value("rate_ms", rate_ms);
      } catch (const nlohmann::json::exception& e) {
        throw Error(path + ".json", std::string("is not JSON: ") + e.what());
      }
      if (!(rate_ms > 0) || !(rate_ms <= 1000))
        throw Error(path + ".json", "has an invalid rate_ms " + std::to_string(rate_ms));
    }
    c.fps = 1000.0 / rate_ms;
    const auto& names = robot.map().controller_joints;
    std::vector<std::size_t> col(dof);
    for (std::size_t i = 0; i < dof; ++i) {
      const std::string& jn =
          robot.joints()[static_cast<std::size_t>(robot.dof_joint(i))].name;
      const auto it = std::find(names.begin(), names.end(), jn);
      if (it == names.end()) throw Error(path, "the controller order has no joint " + jn);
      col[i] = static_cast<std::size_t>(it - names.begin());
    }
    c.angles.resize(c.frames * dof);
    for (std::size_t t = 0; t < c.frames; ++t)
      for (std::size_t i = 0; i < dof; ++i) c.angles[t * dof + i] = a.data[t * W + col[i]];
  } else {
    throw Error(path, "is not a clip: shape " + npy::shape_str(a.shape) + ", expected (T, " +
                          std::to_string(dof) + ") joint angles or (N, " +
                          std::to_string(robot.controller_size()) + ") controller rows");
  }
  for (std::size_t k = 0; k < c.angles.size(); ++k)
    if (!std::isfinite(c.angles[k]))
      throw Error(path, "holds a non-finite angle at row " + std::to_string(k / dof));
  return c;
}

TargetSet TargetSet::from_npy_files(const mapper::RobotModel& robot,
                                    const std::vector<std::string>& paths, double fps) {
  TargetSet t;
  for (const std::string& p : paths) {
    Clip c = read(robot, p, fps);
    t.add(std::move(c.name), c.frames, c.angles.data(), c.fps);
  }
  return t;
}

TargetSet TargetSet::single(const std::vector<double>& pose) {
  if (pose.size() != static_cast<std::size_t>(kA)) throw Error("a target pose needs 21 angles");
  float q[kA];
  for (int i = 0; i < kA; ++i) q[i] = static_cast<float>(pose[i]);
  TargetSet t;
  t.add("pose", 1, q);
  return t;
}

struct VecEnv::Impl {
  EnvOptions opt;
  TargetSet targets;
  std::string xml;
  MjModel base;
  std::vector<MjModel> models;  // one per worker (randomised parameters are written into it)
  std::unique_ptr<WorkerPool> pool;
  std::vector<EnvState> envs;
  std::vector<EpisodeRecord> episodes;
  std::size_t n = 0;
  int workers = 1, key = -1, episode_steps = 0, ntouch = 0;
  double dt = 0;
  std::array<float, kA> q_default{}, lo{}, hi{};
  std::array<bool, kA> arm{};  // Shoulder, Elbow, Wrist joints (ActionBase::kTargetArms)
  // ActionBase::kTargetBalanced: the leg pairs, the hip yaw-pitch and ankle pitch joints, the
  // driven RHipYawPitch's qpos, and how far the foot boxes' centres lie ahead of the sole sites.
  std::vector<LegPair> legs;
  std::array<int, 2> ankle_pitch{-1, -1};  // left, right
  std::array<int, 2> hip_roll{-1, -1}, ankle_roll{-1, -1};  // left, right
  int hyp_dof = -1, rhyp_adr = -1;
  double sole_centre_ahead = 0;
  void balance(mjData* scratch, float* pose) const;
  // commit: advance the balanced base's leg filter (a step), not only look at it.
  void action_origin(EnvState& e, float* q21, bool commit) const;
  std::array<int, kA> qadr{}, vadr{};
  std::vector<int> ankle_dofs, touch_adr, held_actuators;
  int torso = -1, lfoot_site = -1, rfoot_site = -1, lhand = -1, rhand = -1;
  double torso_mass = 0, lhand_mass = 0, rhand_mass = 0;
  std::array<double, 3> torso_inertia{}, lhand_inertia{}, rhand_inertia{};

  void init(const mapper::RobotModel& robot, std::size_t count, int threads);
  void reset_env(std::size_t i, EnvState& e, const mjModel* m);
  void apply_params(mjModel* m, const EnvParams& p) const;
  void update_target(EnvState& e);
  void observe(EnvState& e, float* obs);
  void step_env(std::size_t i, EnvState& e, mjModel* m, const float* in, bool commands, float* obs,
                float* reward, std::uint8_t* done, std::uint8_t* timeout);
  void step_all(const float* in, bool commands, float* obs, float* rewards, std::uint8_t* dones,
                std::uint8_t* timeouts);
};

void VecEnv::Impl::init(const mapper::RobotModel& robot, std::size_t count, int threads) {
  if (count == 0) throw Error("an environment needs at least one instance");
  if (robot.dof() != static_cast<std::size_t>(kA))
    throw Error(robot.source(), "the environment needs a robot with 21 controlled joints");
  if (targets.empty()) throw Error("the environment needs at least one target pose");
  if (opt.decimation < 1) throw Error("decimation must be at least 1");
  base = MjModel::from_xml_string(xml, "nao.xml");
  const mjModel* m = base.get();
  n = count;
  dt = m->opt.timestep * opt.decimation;
  episode_steps = std::max(1, static_cast<int>(std::lround(opt.episode_seconds / dt)));
  key = base.id(mjOBJ_KEY, "crouch");
  if (key < 0) throw Error("nao.xml", "the model has no keyframe \"crouch\"");
  if (m->nu < kA) throw Error("nao.xml", "the model has fewer than 21 actuators");
  if (m->njnt < 1 || m->jnt_type[0] != mjJNT_FREE)
    throw Error("nao.xml", "the model's first joint must be the base's free joint");
  torso = m->jnt_bodyid[0];
  for (int i = 0; i < kA; ++i) {
    const auto& jt = robot.joints()[robot.dof_joint(static_cast<std::size_t>(i))];
    const int j = base.id(mjOBJ_JOINT, jt.name);
    if (j < 0 || m->actuator_trnid[2 * i] != j)
      throw Error("nao.xml", "actuator " + std::to_string(i) + " must drive joint " + jt.name);
    qadr[i] = m->jnt_qposadr[j];
    vadr[i] = m->jnt_dofadr[j];
    q_default[i] = static_cast<float>(robot.default_pose()[i]);
    arm[i] = jt.name.find("Shoulder") != std::string::npos ||
             jt.name.find("Elbow") != std::string::npos || jt.name.find("Wrist") != std::string::npos;
    lo[i] = static_cast<float>(m->actuator_ctrlrange[2 * i]);
    hi[i] = static_cast<float>(m->actuator_ctrlrange[2 * i + 1]);
    if (jt.name.find("Ankle") != std::string::npos) ankle_dofs.push_back(i);
    if (jt.name == "LAnklePitch") ankle_pitch[0] = i;
    if (jt.name == "RAnklePitch") ankle_pitch[1] = i;
    if (jt.name == "LHipYawPitch") hyp_dof = i;
    if (jt.name == "LHipRoll") hip_roll[0] = i;
    if (jt.name == "RHipRoll") hip_roll[1] = i;
    if (jt.name == "LAnkleRoll") ankle_roll[0] = i;
    if (jt.name == "RAnkleRoll") ankle_roll[1] = i;
  }
  for (int a = kA; a < m->nu; ++a) held_actuators.push_back(a);
  for (int s = 0; s < m->nsensor; ++s)
    if (m->sensor_type[s] == mjSENS_TOUCH) touch_adr.push_back(m->sensor_adr[s]);
  ntouch = static_cast<int>(touch_adr.size());
  lfoot_site = base.id(mjOBJ_SITE, "l_sole");
  rfoot_site = base.id(mjOBJ_SITE, "r_sole");
  if (lfoot_site < 0 || rfoot_site < 0) throw Error("nao.xml", "the model has no l_sole / r_sole");
  legs = leg_pairs(robot);
  if (const int rj = base.id(mjOBJ_JOINT, "RHipYawPitch"); rj >= 0) rhyp_adr = m->jnt_qposadr[rj];
  if (opt.action_base == ActionBase::kTargetBalanced) {
    for (int k : {hyp_dof, ankle_pitch[0], ankle_pitch[1], hip_roll[0], hip_roll[1], ankle_roll[0],
                  ankle_roll[1]})
      if (k < 0)
        throw Error("nao.xml", "the balanced action base needs NAO's hip and ankle joints");
    // The foot boxes' centres (the support's middle) relative to the sole sites, along the feet.
    MjData d0(base);
    mj_kinematics(m, d0.get());
    const mjData* d = d0.get();
    const int foot = m->site_bodyid[lfoot_site];
    for (int g = 0; g < m->ngeom; ++g)
      if (m->geom_bodyid[g] == foot && m->geom_type[g] == mjGEOM_BOX)
        for (int x = 0; x < 3; ++x)
          sole_centre_ahead += (d->geom_xpos[3 * g + x] - d->site_xpos[3 * lfoot_site + x]) *
                               d->site_xmat[9 * lfoot_site + 3 * x];
  }
  lhand = base.id(mjOBJ_BODY, "l_wrist");
  rhand = base.id(mjOBJ_BODY, "r_wrist");
  auto keep = [&](int b, double& mass, std::array<double, 3>& I) {
    if (b < 0) return;
    mass = m->body_mass[b];
    for (int k = 0; k < 3; ++k) I[k] = m->body_inertia[3 * b + k];
  };
  keep(torso, torso_mass, torso_inertia);
  keep(lhand, lhand_mass, lhand_inertia);
  keep(rhand, rhand_mass, rhand_inertia);
  for (std::size_t c = 0; c < targets.size(); ++c)
    if (targets.clip(c).angles.size() != targets.clip(c).frames * kA)
      throw Error(targets.clip(c).name, "a target clip must be T x 21");

  workers = std::max(1, std::min<int>(batch::thread_count(threads), static_cast<int>(n)));
  for (int w = 0; w < workers; ++w) models.push_back(base.copy());
  pool = std::make_unique<WorkerPool>(workers);
  envs.resize(n);
  for (auto& e : envs) {
    e.data = MjData(base);
    if (opt.action_base == ActionBase::kTargetBalanced) e.scratch = MjData(base);
  }
}

void VecEnv::Impl::action_origin(EnvState& e, float* q, bool commit) const {
  switch (opt.action_base) {
    case ActionBase::kTarget: std::copy(e.target.begin(), e.target.end(), q); return;
    case ActionBase::kTargetArms:
      for (int k = 0; k < kA; ++k) q[k] = arm[k] ? e.target[k] : q_default[k];
      return;
    case ActionBase::kTargetBalanced:
      std::copy(e.target.begin(), e.target.end(), q);
      balance(e.scratch.get(), q);
      // The legs through a first-order low-pass (time constant kBalancedLegLag), from the
      // episode's first balanced pose: a fast squat and extension would throw NAO off its feet.
      if (e.legs_smoothed) {
        const float alpha = static_cast<float>(dt / (kBalancedLegLag + dt));
        for (int k = 0; k < kA; ++k)
          if (!arm[k]) q[k] = e.legs_lp[k] + alpha * (q[k] - e.legs_lp[k]);
      }
      if (commit) {
        for (int k = 0; k < kA; ++k)
          if (!arm[k]) e.legs_lp[k] = q[k];
        e.legs_smoothed = true;
      }
      return;
    default: std::copy(q_default.begin(), q_default.end(), q);
  }
}

void VecEnv::Impl::balance(mjData* d, float* pose) const {
  const mjModel* m = base.get();
  apply_symmetric(legs, pose);
  pose[hyp_dof] = std::clamp(pose[hyp_dof], -kBalancedHipYawPitch, kBalancedHipYawPitch);
  // No adduction: legs rolled inward (a stance leaning sideways, made symmetric) put the feet
  // into each other. The hips' inward roll goes to the ankles, which keeps the feet's tilt.
  if (pose[hip_roll[0]] < 0) {
    const float inward = pose[hip_roll[0]];
    pose[hip_roll[0]] = 0, pose[hip_roll[1]] = 0;
    pose[ankle_roll[0]] += inward, pose[ankle_roll[1]] -= inward;
  }
  // The centre of mass's distance ahead of the soles' centres, along the feet, with both ankle
  // pitch joints turned by th. The torso is fixed; in the feet's frame this is the body turning
  // about the ankles, as it does when the feet stand flat on the floor.
  const auto ahead = [&](double th) {
    mju_zero(d->qpos, m->nq);
    d->qpos[3] = 1;  // identity quaternion of the free joint
    for (int k = 0; k < kA; ++k) d->qpos[qadr[k]] = pose[k];
    for (int k : ankle_pitch) d->qpos[qadr[k]] += th;
    if (rhyp_adr >= 0) d->qpos[rhyp_adr] = pose[hyp_dof];
    mj_kinematics(m, d);
    double c[3] = {0, 0, 0}, mass = 0;
    for (int b = 1; b < m->nbody; ++b) {
      mass += m->body_mass[b];
      for (int x = 0; x < 3; ++x) c[x] += m->body_mass[b] * d->xipos[3 * b + x];
    }
    double s = 0;
    for (int site : {lfoot_site, rfoot_site}) {
      const double* p = d->site_xpos + 3 * site;
      const double* R = d->site_xmat + 9 * site;  // column 0: the sole's forward axis
      for (int x = 0; x < 3; ++x) s += 0.5 * (c[x] / mass - p[x]) * R[3 * x];
    }
    return s - sole_centre_ahead;
  };
  // Newton on th with a finite-difference slope, within the joints' soft limits (the servos'
  // range: a turn they cannot follow balances nothing); 4 steps reach 1e-6 m on the bundled clips.
  double lo_th = -kBalancedAnkleTurn, hi_th = kBalancedAnkleTurn;
  for (int k : ankle_pitch) {
    lo_th = std::max(lo_th, static_cast<double>(lo[k]) - pose[k]);
    hi_th = std::min(hi_th, static_cast<double>(hi[k]) - pose[k]);
  }
  if (lo_th > hi_th) return;
  double th = 0;
  for (int it = 0; it < 4; ++it) {
    const double e0 = ahead(th);
    if (std::abs(e0) < 1e-6) break;
    const double slope = (ahead(th + 1e-4) - e0) / 1e-4;
    if (std::abs(slope) < 1e-6) break;
    th = std::clamp(th - e0 / slope, lo_th, hi_th);
  }
  for (int k : ankle_pitch) pose[k] += static_cast<float>(th);
}

void VecEnv::Impl::apply_params(mjModel* m, const EnvParams& p) const {
  for (int g = 0; g < m->ngeom; ++g) m->geom_friction[3 * g] = p.static_friction;
  auto set = [&](int b, double mass0, const std::array<double, 3>& I0, double add) {
    if (b < 0 || !(mass0 > 0)) return;
    m->body_mass[b] = mass0 + add;
    const double r = (mass0 + add) / mass0;
    for (int k = 0; k < 3; ++k) m->body_inertia[3 * b + k] = I0[k] * r;
  };
  set(torso, torso_mass, torso_inertia, p.base_mass_added);
  set(lhand, lhand_mass, lhand_inertia, p.left_hand_mass_added);
  set(rhand, rhand_mass, rhand_inertia, p.right_hand_mass_added);
}

void VecEnv::Impl::update_target(EnvState& e) {
  if (e.target_fixed) return;
  const double t = e.step * dt, blend = opt.target_blend_s;
  if (opt.target_mode == TargetMode::kSequence) {
    const TargetSet::Clip& c = targets.clip(e.params.clip);
    const double tc = std::max(0.0, t - blend);  // the clip's clock starts after the blend
    const auto f = std::min<std::size_t>(
        c.frames - 1, static_cast<std::size_t>(std::floor(tc * c.fps + 1e-9)));
    for (int k = 0; k < kA; ++k) e.goal[k] = std::clamp(c.angles[f * kA + k], lo[k], hi[k]);
  }
  if (blend > 0 && t < blend) {
    const double u = t / blend, w = u * u * u * (10 - 15 * u + 6 * u * u);
    for (int k = 0; k < kA; ++k) {
      const float d = std::clamp(q_default[k], lo[k], hi[k]);
      e.target[k] = static_cast<float>(d + w * (e.goal[k] - d));
    }
  } else {
    e.target = e.goal;
  }
}

void VecEnv::Impl::reset_env(std::size_t, EnvState& e, const mjModel* m) {
  mjData* d = e.data.get();
  e.timeout_at = episode_steps;
  e.legs_smoothed = false;
  mj_resetDataKeyframe(m, d, key);
  EnvParams p;
  const Randomization& r = opt.randomization;
  p.static_friction = p.dynamic_friction = base->geom_friction[0];
  if (r.enabled) {
    p.static_friction = e.rng.uniform(r.static_friction_min, r.static_friction_max);
    p.dynamic_friction = e.rng.uniform(r.dynamic_friction_min, r.dynamic_friction_max);
    p.base_mass_added = e.rng.uniform(0, r.base_mass_max);
    p.left_hand_mass_added = e.rng.uniform(0, r.hand_mass_max);
    p.right_hand_mass_added = e.rng.uniform(0, r.hand_mass_max);
    e.next_push = e.rng.uniform(r.push_interval_min, r.push_interval_max);
  }
  p.clip = e.rng.below(targets.size());
  const TargetSet::Clip& c = targets.clip(p.clip);
  p.frame = opt.target_mode == TargetMode::kSequence ? 0 : e.rng.below(c.frames);
  for (int k = 0; k < kA; ++k) e.goal[k] = std::clamp(c.angles[p.frame * kA + k], lo[k], hi[k]);
  e.params = p;
  e.target_fixed = false;
  e.step = 0;
  update_target(e);
  e.last_action.fill(0);
  e.sums.fill(0);
}

void VecEnv::Impl::observe(EnvState& e, float* obs) {
  if (!obs) {  // the noise is drawn all the same, so that streams do not depend on the outputs
    for (int k = 0; k < kA; ++k) e.rng.next();
    return;
  }
  const mjData* d = e.data.get();
  // Projected gravity from the base quaternion (w, x, y, z): R^T (0, 0, -1) = -(third row of R).
  const double w = d->qpos[3], x = d->qpos[4], y = d->qpos[5], z = d->qpos[6];
  const double nq = w * w + x * x + y * y + z * z;
  const double s = nq > 0 ? 2 / nq : 0;
  obs[0] = static_cast<float>(-(s * (x * z - w * y)));
  obs[1] = static_cast<float>(-(s * (y * z + w * x)));
  obs[2] = static_cast<float>(-(1 - s * (x * x + y * y)));
  for (int k = 0; k < kA; ++k) {
    obs[ObsLayout::kTargets + k] = e.target[k];
    const double noise = e.rng.uniform(-opt.obs_noise, opt.obs_noise);
    obs[ObsLayout::kJointPos + k] = static_cast<float>(d->qpos[qadr[k]] - q_default[k] + noise);
    obs[ObsLayout::kLastAction + k] = e.last_action[k];
  }
}

void VecEnv::Impl::step_env(std::size_t i, EnvState& e, mjModel* m, const float* in, bool commands,
                            float* obs, float* reward, std::uint8_t* done, std::uint8_t* timeout) {
  mjData* d = e.data.get();
  const Randomization& r = opt.randomization;
  if (r.enabled) apply_params(m, e.params);

  // Action -> joint commands.
  std::array<float, kA> a{}, cmd{}, origin_pose{};
  if (!commands) action_origin(e, origin_pose.data(), true);
  for (int k = 0; k < kA; ++k) {
    float v = in ? in[k] : (commands ? e.target[k] : 0.0f);
    if (!std::isfinite(v)) v = commands ? q_default[k] : 0.0f;
    if (commands) {
      a[k] = static_cast<float>((v - q_default[k]) / opt.action_scale);
      cmd[k] = v;
    } else {
      a[k] = std::clamp(v, -1e3f, 1e3f);
      cmd[k] = static_cast<float>(static_cast<double>(origin_pose[k]) + opt.action_scale * a[k]);
    }
    d->ctrl[k] = std::clamp(cmd[k], lo[k], hi[k]);
  }
  for (int h : held_actuators)
    d->ctrl[h] = std::clamp(0.0, m->actuator_ctrlrange[2 * h], m->actuator_ctrlrange[2 * h + 1]);

  if (r.enabled && r.push && e.step * dt >= e.next_push) {
    d->qvel[0] = e.rng.uniform(-r.push_velocity, r.push_velocity);
    d->qvel[1] = e.rng.uniform(-r.push_velocity, r.push_velocity);
    e.next_push += e.rng.uniform(r.push_interval_min, r.push_interval_max);
  }

  std::array<double, 8> touch{};
  const int nt = std::min<int>(ntouch, static_cast<int>(touch.size()));
  for (int s = 0; s < opt.decimation; ++s) {
    mj_step(m, d);
    for (int t = 0; t < nt; ++t) touch[t] = std::max(touch[t], d->sensordata[touch_adr[t]]);
  }
  const bool unstable = d->warning[mjWARN_BADQACC].number > 0 ||
                        d->warning[mjWARN_BADQVEL].number > 0 ||
                        d->warning[mjWARN_BADQPOS].number > 0 || !std::isfinite(d->qpos[2]);
  mj_kinematics(m, d);  // frames of the state after the last integration
  ++e.step;

  // Terms.
  std::array<double, kRewardTerms> t{};
  for (int k = 0; k < kA; ++k) {
    const double tau = d->qfrc_actuator[vadr[k]] + d->qfrc_passive[vadr[k]];
    t[kDofTorque] += tau * tau;
    t[kDofAcc] += d->qacc[vadr[k]] * d->qacc[vadr[k]];
    t[kActionRate] += std::abs(a[k] - e.last_action[k]);
    t[kAction] += std::abs(a[k]);
  }
  for (int k : ankle_dofs) {
    const double tau = d->qfrc_actuator[vadr[k]] + d->qfrc_passive[vadr[k]];
    t[kAnkleTorque] += tau * tau;
  }
  const double* R = d->xmat + 9 * torso;
  const double gx = -R[6], gy = -R[7], gz = -R[8];
  t[kTorsoFlat] = gx * gx + gy * gy;
  for (int site : {lfoot_site, rfoot_site}) {
    const double* F = d->site_xmat + 9 * site;
    const double fx = -F[6], fy = -F[7];
    t[kFeetFlat] += std::exp(-(fx * fx + fy * fy) / 3.046e-4);
  }
  int contacts = 0;
  for (int k = 0; k < nt; ++k) contacts += touch[k] > opt.contact_threshold;
  t[kUndesiredContacts] = contacts;
  double err = 0;
  for (int k = 0; k < kA; ++k) err += std::abs(d->qpos[qadr[k]] - e.target[k]);
  if (opt.reward_on_origin && !commands) {
    double err_origin = 0;
    for (int k = 0; k < kA; ++k) err_origin += std::abs(d->qpos[qadr[k]] - origin_pose[k]);
    t[kDofTarget] = std::exp(-err_origin / 5);
  } else {
    t[kDofTarget] = std::exp(-err / 5);
  }

  const double roll = std::atan2(-gy, -gz), pitch = std::atan2(gx, -gz);
  const bool fallen = unstable || std::abs(roll) > opt.max_tilt || std::abs(pitch) > opt.max_tilt;
  const bool timed_out = !fallen && e.step >= e.timeout_at;
  t[kTermination] = fallen ? 1 : 0;

  const double scale = opt.scale_by_dt ? dt : 1.0;
  double total = 0;
  StepInfo& info = e.info;
  for (int k = 0; k < kRewardTerms; ++k) {
    const double v = unstable && k != kTermination ? 0.0 : opt.weights.w[k] * t[k] * scale;
    info.terms[k] = static_cast<float>(v);
    e.sums[k] += v;
    total += v;
  }
  info.tilt = static_cast<float>(std::acos(std::clamp(-gz, -1.0, 1.0)));
  info.roll = static_cast<float>(roll);
  info.pitch = static_cast<float>(pitch);
  info.base_height = static_cast<float>(d->qpos[2]);
  info.fallen = fallen;
  info.timeout = timed_out;
  info.joint_error = static_cast<float>(err / kA);
  info.undesired_contacts = contacts;
  info.feet_flat = static_cast<float>(t[kFeetFlat]);
  info.episode_step = e.step;
  e.last_action = a;

  if (reward) *reward = static_cast<float>(total);
  if (done) *done = fallen || timed_out;
  if (timeout) *timeout = timed_out;
  e.finished = fallen || timed_out;
  if (e.finished) {
    e.record.env = i;
    e.record.steps = e.step;
    e.record.timeout = timed_out;
    e.record.sums = e.sums;
    e.record.total = 0;
    for (double v : e.sums) e.record.total += v;
    reset_env(i, e, m);
  } else {
    update_target(e);
  }
  observe(e, obs);
}

void VecEnv::Impl::step_all(const float* in, bool commands, float* obs, float* rewards,
                            std::uint8_t* dones, std::uint8_t* timeouts) {
  pool->run([&](int w) {
    const std::size_t b = n * static_cast<std::size_t>(w) / workers,
                      end = n * static_cast<std::size_t>(w + 1) / workers;
    for (std::size_t i = b; i < end; ++i)
      step_env(i, envs[i], models[w].get(), in ? in + i * kA : nullptr, commands,
               obs ? obs + i * kObsSize : nullptr, rewards ? rewards + i : nullptr,
               dones ? dones + i : nullptr, timeouts ? timeouts + i : nullptr);
  });
  for (auto& e : envs)
    if (e.finished) {
      episodes.push_back(e.record);
      e.finished = false;
    }
}

VecEnv::VecEnv(const mapper::RobotModel& robot, TargetSet targets, std::size_t n, int threads,
               const EnvOptions& opt)
    : VecEnv(robot, nao_mjcf(robot, opt.mjcf), std::move(targets), n, threads, opt) {}

VecEnv::VecEnv(const mapper::RobotModel& robot, const std::string& mjcf, TargetSet targets,
               std::size_t n, int threads, const EnvOptions& opt)
    : impl_(std::make_unique<Impl>()) {
  impl_->opt = opt;
  impl_->targets = std::move(targets);
  impl_->xml = mjcf;
  impl_->init(robot, n, threads);
  reset(0);
}

VecEnv::~VecEnv() = default;
VecEnv::VecEnv(VecEnv&&) noexcept = default;
VecEnv& VecEnv::operator=(VecEnv&&) noexcept = default;

std::size_t VecEnv::size() const { return impl_->n; }
int VecEnv::threads() const { return impl_->workers; }
int VecEnv::episode_steps() const { return impl_->episode_steps; }
double VecEnv::dt() const { return impl_->dt; }

void VecEnv::reset(std::uint64_t seed, float* obs) {
  Impl& s = *impl_;
  s.pool->run([&](int w) {
    const std::size_t b = s.n * static_cast<std::size_t>(w) / s.workers,
                      end = s.n * static_cast<std::size_t>(w + 1) / s.workers;
    for (std::size_t i = b; i < end; ++i) {
      EnvState& e = s.envs[i];
      e.rng.s = stream_seed(seed, s.opt.first_env_index + i);
      s.reset_env(i, e, s.models[w].get());
      if (s.opt.stagger_first_episodes)
        e.timeout_at = 1 + static_cast<int>(e.rng.below(static_cast<std::size_t>(s.episode_steps)));
      mj_forward(s.models[w].get(), e.data.get());
      e.info = StepInfo();
      e.finished = false;
      s.observe(e, obs ? obs + i * kObsSize : nullptr);
    }
  });
  s.episodes.clear();
}

void VecEnv::step(const float* actions, float* obs, float* rewards, std::uint8_t* dones,
                  std::uint8_t* timeouts) {
  if (!actions) throw Error("VecEnv::step needs actions");
  impl_->step_all(actions, false, obs, rewards, dones, timeouts);
}

void VecEnv::step_open_loop(const float* joint_cmds, float* obs, float* rewards,
                            std::uint8_t* dones, std::uint8_t* timeouts) {
  impl_->step_all(joint_cmds, true, obs, rewards, dones, timeouts);
}

const StepInfo& VecEnv::info(std::size_t i) const { return impl_->envs.at(i).info; }
const EnvParams& VecEnv::params(std::size_t i) const { return impl_->envs.at(i).params; }
const float* VecEnv::target(std::size_t i) const { return impl_->envs.at(i).target.data(); }

void VecEnv::action_origin(std::size_t i, float* q21) {
  impl_->action_origin(impl_->envs.at(i), q21, false);
}

void VecEnv::set_target(std::size_t i, const float* q21) {
  Impl& s = *impl_;
  EnvState& e = s.envs.at(i);
  for (int k = 0; k < kA; ++k) e.target[k] = std::clamp(q21[k], s.lo[k], s.hi[k]);
  e.target_fixed = true;
}

void VecEnv::push(std::size_t i, double vx, double vy) {
  mjData* d = impl_->envs.at(i).data.get();
  d->qvel[0] = vx;
  d->qvel[1] = vy;
}

std::vector<EpisodeRecord> VecEnv::take_episodes() {
  std::vector<EpisodeRecord> out;
  out.swap(impl_->episodes);
  return out;
}

void VecEnv::joint_positions(std::size_t i, float* q21) const {
  const mjData* d = impl_->envs.at(i).data.get();
  for (int k = 0; k < kA; ++k) q21[k] = static_cast<float>(d->qpos[impl_->qadr[k]]);
}

void VecEnv::body_positions(std::size_t i, std::vector<float>* xyz,
                            std::vector<int>* parents) const {
  const mjModel* m = impl_->base.get();
  const mjData* d = impl_->envs.at(i).data.get();
  xyz->resize(3 * static_cast<std::size_t>(m->nbody - 1));
  for (int b = 1; b < m->nbody; ++b)
    for (int k = 0; k < 3; ++k)
      (*xyz)[3 * static_cast<std::size_t>(b - 1) + static_cast<std::size_t>(k)] =
          static_cast<float>(d->xpos[3 * b + k]);
  if (parents) {
    parents->resize(static_cast<std::size_t>(m->nbody - 1));
    for (int b = 1; b < m->nbody; ++b)
      (*parents)[static_cast<std::size_t>(b - 1)] = m->body_parentid[b] - 1;
  }
}

const std::string& VecEnv::mjcf() const { return impl_->xml; }

}  // namespace h3d::sim
