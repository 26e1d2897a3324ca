// parse_npy on arbitrary bytes: an NpyArray whose data matches its shape, or
// a ccvpe::Error.
#include <cstdlib>

#include "ccvpe/error.hpp"
#include "ccvpe/npy.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const ccvpe::NpyArray a = ccvpe::parse_npy(data, size, "fuzz.npy");
    int64_t n = 1;
    for (int64_t d : a.shape) n *= d;
    if (n != a.size()) std::abort();
  } catch (const ccvpe::Error&) {
  }
  return 0;
}
