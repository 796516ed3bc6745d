// Placeholder registration while this command is being written (issue 6); replaced by its implementation.
#include "cli/commands.hpp"
namespace h3d::cli {
void add_bvh(CLI::App&, Registry&) {}
}  // namespace h3d::cli
