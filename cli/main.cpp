// h3d: HumanML3D motion -> NAO robot toolkit. See README.md.

#include <malloc.h>

#include <cstdio>
#include <exception>

#include "cli/commands.hpp"
#include "formats/error.hpp"

namespace {
std::string g_cmdline;
}

std::string h3d::cli::joined_command_line() {
  return g_cmdline;
}

int main(int argc, char** argv) {
  // A batch command allocates and frees the same buffers for every clip (a controller clip's
  // rows, 200-600 KB). With glibc's defaults blocks that large come from mmap, or the heap's top
  // is given back to the system after each clip, and every clip then pays for its pages again
  // (page faults and zeroing: 12% of `h3d pipeline --no-figures`). Kept in the process instead;
  // blocks above 32 MB are still mapped and returned.
  mallopt(M_MMAP_THRESHOLD, 32 << 20);  // (glibc's largest)
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
  for (int i = 0; i < argc; ++i) {
    if (i) g_cmdline += ' ';
    g_cmdline += i == 0 ? "h3d" : argv[i];
  }
  CLI::App app{
      "h3d: HumanML3D motion corpora -> NAO robot joint clips, with conversion, mapping and "
      "reports.\nExit status: 0 all done, 1 some inputs failed, 2 usage error."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "h3d 0.1.0");
  h3d::cli::Registry reg;
  h3d::cli::add_convert(app, reg);
  h3d::cli::add_corpus(app, reg);
  h3d::cli::add_synth(app, reg);
  h3d::cli::add_bvh(app, reg);
  h3d::cli::add_import(app, reg);
#ifdef H3D_WITH_MAPPER
  h3d::cli::add_spec(app, reg);
  h3d::cli::add_map(app, reg);
  h3d::cli::add_export(app, reg);
  h3d::cli::add_report(app, reg);
  h3d::cli::add_net(app, reg);
  h3d::cli::add_pipeline(app, reg);
  h3d::cli::add_gen(app, reg);
#endif
#ifdef H3D_WITH_SIM
  h3d::cli::add_sim(app, reg);
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  try {
    for (auto& c : reg)
      if (c.app->parsed()) return c.run();
  } catch (const h3d::Error& e) {
    std::fprintf(stderr, "h3d: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "h3d: internal error: %s\n", e.what());
    return 1;
  }
  std::fprintf(stderr, "h3d: no subcommand given; see h3d --help\n");
  return 2;
}
