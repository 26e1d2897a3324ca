// CRC-32 (zlib's, the zip and weight-file checksum) of any number of bytes:
// zlib takes at most 4 GiB a call, this splits longer runs.
#pragma once

#include <cstdint>

namespace ccvpe {

// The CRC of `crc`'s bytes followed by p[0, n); crc32(0, p, n) starts afresh.
uint32_t crc32(uint32_t crc, const void* p, uint64_t n);

}  // namespace ccvpe
