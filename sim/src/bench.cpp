#include "sim/bench.hpp"

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

#include "formats/batch.hpp"
#include "sim/mujoco.hpp"

namespace h3d::sim {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// mj_step steps per second of one thread on its own data, the crouch held (reset every 10 s).
double bare_steps(const mjModel* m, double seconds) {
  MjData d(m);
  reset_to_key(m, d.get(), "crouch");
  const int batch = 500, reset_every = static_cast<int>(10 / m->opt.timestep);
  long steps = 0;
  const auto t0 = Clock::now();
  double t = 0;
  do {
    for (int i = 0; i < batch; ++i) mj_step(m, d.get());
    steps += batch;
    if (steps % reset_every < batch) reset_to_key(m, d.get(), "crouch");
    t = seconds_since(t0);
  } while (t < seconds);
  return static_cast<double>(steps) / t;
}

}  // namespace

BenchResult bench(const mapper::RobotModel& robot, const BenchOptions& opt) {
  BenchResult r;
  r.threads = batch::thread_count(opt.threads);
  r.envs = opt.envs ? opt.envs : 16 * static_cast<std::size_t>(r.threads);
  const std::string xml = nao_mjcf(robot, opt.env.mjcf);
  const MjModel model = MjModel::from_xml_string(xml, "nao.xml");
  r.mj_step_per_s = bare_steps(model.get(), opt.seconds);
  if (r.threads == 1) {
    r.mj_step_per_s_threads = r.mj_step_per_s;
  } else {
    std::vector<double> rate(static_cast<std::size_t>(r.threads));
    std::vector<std::thread> pool;
    for (int w = 0; w < r.threads; ++w)
      pool.emplace_back([&, w] { rate[w] = bare_steps(model.get(), opt.seconds); });
    for (auto& t : pool) t.join();
    for (double x : rate) r.mj_step_per_s_threads += x;
  }

  EnvOptions eo = opt.env;
  eo.randomization.enabled = opt.randomize;
  const auto& q = robot.default_pose();
  VecEnv env(robot, xml, TargetSet::single(std::vector<double>(q.data(), q.data() + q.size())),
             r.envs, r.threads, eo);
  std::vector<float> actions(r.envs * kActionSize, 0.0f), obs(r.envs * kObsSize), rew(r.envs);
  std::vector<std::uint8_t> done(r.envs), timeout(r.envs);
  env.reset(1, obs.data());
  long steps = 0;
  const auto t0 = Clock::now();
  double t = 0;
  do {
    for (int i = 0; i < 20; ++i)
      env.step(actions.data(), obs.data(), rew.data(), done.data(), timeout.data());
    steps += 20;
    t = seconds_since(t0);
  } while (t < opt.seconds);
  r.env_steps_per_s = static_cast<double>(steps) * static_cast<double>(r.envs) / t;
  r.env_physics_per_s = r.env_steps_per_s * eo.decimation;
  return r;
}

}  // namespace h3d::sim
