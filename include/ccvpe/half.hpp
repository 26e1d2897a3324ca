// IEEE binary16 <-> binary32 by hand: subnormals, +-0, +-Inf and NaN exact;
// float_to_half rounds to nearest, ties to even, overflowing to Inf, and
// keeps NaN a (quiet) NaN. The weight file's float16 tensors use it.
#pragma once

#include <cstdint>

namespace ccvpe {

float half_to_float(uint16_t h);
uint16_t float_to_half(float f);

}  // namespace ccvpe
