#pragma once
// The h3d program's subcommands. Each add_* registers its CLI11 subcommand and the function that
// runs it; that function returns the exit status: 0 all done, 1 some inputs failed, 2 usage error.

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#ifdef H3D_WITH_SIM
#include "sim/api.hpp"
#endif

namespace h3d::cli {

struct Command {
  CLI::App* app;
  std::function<int()> run;
};
using Registry = std::vector<Command>;

void add_convert(CLI::App& app, Registry& reg);
void add_corpus(CLI::App& app, Registry& reg);
void add_synth(CLI::App& app, Registry& reg);
void add_bvh(CLI::App& app, Registry& reg);  // h3d bvh import|export (cmd_bvh.cpp)
void add_import(CLI::App& app, Registry& reg);  // h3d import (cmd_import.cpp)
#ifdef H3D_WITH_MAPPER
void add_spec(CLI::App& app, Registry& reg);  // h3d spec, h3d fk (cmd_spec.cpp)
void add_map(CLI::App& app, Registry& reg);   // h3d map (cmd_map.cpp)
void add_export(CLI::App& app, Registry& reg);  // h3d export (cmd_export.cpp)
void add_report(CLI::App& app, Registry& reg);  // h3d report (cmd_report.cpp)
void add_net(CLI::App& app, Registry& reg);   // h3d dataset, h3d train-net (cmd_net.cpp)
void add_pipeline(CLI::App& app, Registry& reg);  // h3d pipeline (cmd_pipeline.cpp)
void add_gen(CLI::App& app, Registry& reg);  // h3d train-gen, h3d generate (cmd_gen.cpp)
#endif
#ifdef H3D_WITH_SIM
void add_sim(CLI::App& app, Registry& reg);  // h3d sim model|train|eval|bench (cmd_sim.cpp)
/// h3d sim eval's work (the module), for h3d pipeline --sim.
int run_sim_eval(const sim::EvalArgs& args);
#endif

/// The command line as one string, for summaries.
std::string joined_command_line();

}  // namespace h3d::cli
