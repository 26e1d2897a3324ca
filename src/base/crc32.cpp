#include "ccvpe/crc32.hpp"

#include <zlib.h>

#include <algorithm>

namespace ccvpe {

uint32_t crc32(uint32_t crc, const void* p, uint64_t n) {
  const Bytef* b = static_cast<const Bytef*>(p);
  uLong c = crc;
  while (n > 0) {
    const uInt chunk = static_cast<uInt>(std::min<uint64_t>(n, 1u << 30));
    c = ::crc32(c, b, chunk);
    b += chunk;
    n -= chunk;
  }
  return static_cast<uint32_t>(c);
}

}  // namespace ccvpe
