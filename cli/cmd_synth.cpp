// h3d synth: write the project's own sample motions as a HumanML3D root.

#include <cstdio>
#include <memory>

#include "cli/commands.hpp"
#include "converters/synth.hpp"
#include "formats/error.hpp"

namespace h3d::cli {

namespace {
struct SynthArgs {
  std::string output, motions;
};
}  // namespace

void add_synth(CLI::App& app, Registry& reg) {
  auto a = std::make_shared<SynthArgs>();
  CLI::App* c = app.add_subcommand("synth",
                                   "Write the bundled sample motions (keyframed rotations through "
                                   "the HumanML3D skeleton's forward\n"
                                   "kinematics, 20 fps) as a HumanML3D root: new_joints/ID.npy "
                                   "(T,22,3), texts/ID.txt, all.txt.");
  c->add_option("-o,--output", a->output, "Output folder (a HumanML3D root)")->required();
  c->add_option("--motions", a->motions,
                "Folder of motion files (*.json); default: the bundled ones");
  reg.push_back({c, [a]() -> int {
                   const std::string dir =
                       a->motions.empty() ? converters::default_motion_dir() : a->motions;
                   std::vector<converters::SynthMotion> motions;
                   try {
                     motions = converters::load_motions(dir);
                   } catch (const Error& e) {
                     std::fprintf(stderr, "h3d synth: error: %s\n", e.what());
                     return 2;
                   }
                   const auto ids = converters::write_synth_corpus(motions, a->output);
                   for (std::size_t i = 0; i < ids.size(); ++i)
                     std::printf("%s  %s\n", ids[i].c_str(), motions[i].caption().text.c_str());
                   std::printf("%zu motions written to %s\n", ids.size(), a->output.c_str());
                   return 0;
                 }});
}

}  // namespace h3d::cli
