// read_npz on arbitrary bytes (as a file, see memfd.hpp).
#include <cstdlib>

#include "ccvpe/error.hpp"
#include "ccvpe/npy.hpp"
#include "memfd.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const MemFile file(data, size);
  try {
    for (const auto& [name, a] : ccvpe::read_npz(file.path())) {
      int64_t n = 1;
      for (int64_t d : a.shape) n *= d;
      if (n != a.size()) std::abort();
    }
  } catch (const ccvpe::Error&) {
  }
  return 0;
}
