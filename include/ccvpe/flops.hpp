// Counting the arithmetic a forward pass does (multiply-add = 2 FLOP), for
// the benchmark's GFLOP/s. Process-wide: each layer call adds its count, so
// read it around a call when nothing else runs.
#pragma once

#include <cstdint>

namespace ccvpe {

int64_t flops_counted();
void count_flops(int64_t n);

}  // namespace ccvpe
