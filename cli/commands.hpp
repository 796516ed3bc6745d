#pragma once
// The h3d program's subcommands. Each add_* registers its CLI11 subcommand and the function that
// runs it; that function returns the exit status: 0 all done, 1 some inputs failed, 2 usage error.

#include <cstdint>
#include <functional>
#include <utility>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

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
/// What h3d generate makes: a HumanML3D root of generated clips.
struct GenerateRequest {
  std::vector<std::string> texts;
  std::vector<std::string> embeddings;  ///< .npy files of external sentence embeddings
  std::string output, model, sampler = "auto";
  int frames = 120, samples = 1, steps = 0;
  double guidance = -1;
  std::uint64_t seed = 1;
  bool quiet = false, fix_bones = true;
};
/// The bundled generator's file.
std::string default_generator();
/// Generates the root (h3d generate's work, for h3d pipeline --text too): `made` receives (id,
/// caption) of every clip, `summary` the per-clip JSON. Returns 0, or 2 (bad model or options).
int generate_root(const GenerateRequest& r, std::vector<std::pair<std::string, std::string>>* made,
                  nlohmann::json* summary = nullptr);
#endif
#ifdef H3D_WITH_SIM
void add_sim(CLI::App& app, Registry& reg);  // h3d sim model|train|eval|bench (cmd_sim.cpp)
/// h3d sim eval's work (the module), for h3d pipeline --sim.
int run_sim_eval(const sim::EvalArgs& args);
#endif

/// The command line as one string, for summaries.
std::string joined_command_line();

}  // namespace h3d::cli
