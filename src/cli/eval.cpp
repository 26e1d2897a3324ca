// (being written) ccvpe eval
#include "common.hpp"

namespace ccvpe::cli {
void add_eval_commands(CLI::App&, Commands&) {}
}  // namespace ccvpe::cli
