// Placeholder registration while this command is being written (issue 3); replaced by its
// implementation.
#include "cli/commands.hpp"
namespace h3d::cli {
void add_map(CLI::App&, Registry&) {}
}  // namespace h3d::cli
