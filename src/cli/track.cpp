// (being written) ccvpe track
#include "common.hpp"

namespace ccvpe::cli {
void add_track_command(CLI::App&, Commands&) {}
}  // namespace ccvpe::cli
