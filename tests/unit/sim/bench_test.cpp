// The speed probe of `h3d sim bench`: it runs and reports plausible figures (printed; the timing
// itself is not asserted beyond being positive, the host's load varies).

#include <cstdio>
#include <cstdlib>

#include <gtest/gtest.h>

#include "mapper/robot_model.hpp"
#include "sim/bench.hpp"

using namespace h3d::sim;

TEST(SimBench, ReportsBareAndEnvironmentSteps) {
  BenchOptions opt;
  opt.seconds = std::getenv("H3D_SIM_BENCH_SECONDS") ? std::atof(std::getenv("H3D_SIM_BENCH_SECONDS")) : 0.3;
  for (int threads : {1, 2}) {
    opt.threads = threads;
    const BenchResult r = bench(h3d::mapper::RobotModel::nao(), opt);
    EXPECT_EQ(r.threads, threads);
    EXPECT_EQ(r.envs, 16u * static_cast<unsigned>(threads));
    EXPECT_GT(r.mj_step_per_s, 0);
    EXPECT_GT(r.env_steps_per_s, 0);
    EXPECT_DOUBLE_EQ(r.env_physics_per_s, 3 * r.env_steps_per_s);
    std::printf("%d thread(s), %zu envs: bare mj_step %.0f/s (one thread), %.0f/s (all threads); "
                "env %.0f policy steps/s = %.0f physics steps/s (%.0f%% of bare)\n",
                r.threads, r.envs, r.mj_step_per_s, r.mj_step_per_s_threads, r.env_steps_per_s,
                r.env_physics_per_s, 100 * r.efficiency());
  }
}
