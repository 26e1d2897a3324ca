// The kernel table of the level in use (cpu.cpp), for the runtime's layers.
#pragma once

#include "kernels.hpp"

namespace ccvpe::kernels {

// Chosen once per process; throws ccvpe::Error for a bad CCVPE_ISA.
const Table& active();

}  // namespace ccvpe::kernels
