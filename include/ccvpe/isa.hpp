// Instruction-set levels of the runtime's kernels, picked at run time.
//
// One binary runs on every CPU of its architecture: the hot kernels are
// compiled once per level (x86-64: AVX-512 = x86-64-v4, AVX2 + FMA =
// x86-64-v3, and the SSE2 baseline; ARM64: NEON) and the best level this CPU
// can run is chosen once per process, at the first layer that runs. The
// environment variable CCVPE_ISA=avx512|avx2|baseline (neon on ARM64) asks for
// a lower level, for tests and for users who hit trouble; a level this build
// lacks or this CPU cannot run, or an unknown name, is a ccvpe::Error naming
// the variable and the levels there are. Results differ between levels only
// by rounding (fused multiply-adds, vector widths), within the golden
// tolerances; at one level they do not depend on the thread count.
#pragma once

#include <string>
#include <vector>

namespace ccvpe {

enum class Isa { Baseline, Avx2, Avx512, Neon };

const char* isa_name(Isa isa);  // "baseline", "avx2", "avx512", "neon"

// The levels this build has kernels for and this CPU can run, lowest first.
std::vector<Isa> available_isas();

// The level in use (see above). Throws ccvpe::Error for a bad CCVPE_ISA.
Isa active_isa();

}  // namespace ccvpe
