// The constants of the weight file format, version 1 (weights_format.md),
// shared by its reader (weight_file.cpp) and writer (weight_writer.cpp).
#pragma once

#include <cstdint>

namespace ccvpe {
namespace weight_format {

constexpr char kMagic[8] = {'C', 'C', 'V', 'P', 'E', 'W', 'T', 'S'};
constexpr uint32_t kVersion = 1;
constexpr uint64_t kFixedHeader = 56;  // magic .. data_crc32
constexpr uint64_t kHeaderCrcAt = 48, kDataCrcAt = 52;
constexpr uint64_t kMaxMetadata = 256;
constexpr uint64_t kMaxTensors = 4096;
constexpr uint64_t kAlign = 64;
constexpr uint32_t kMaxKey = 256;      // keys and tensor names
constexpr uint32_t kMaxString = 4096;  // string values
constexpr uint64_t kMaxArray = 64;
constexpr uint32_t kMaxNdim = 8;
// Smallest possible records, for checking counts against the bytes there.
constexpr uint64_t kMinMetaEntry = 4 + 4 + 4;            // empty key, string, empty value
constexpr uint64_t kMinTensorEntry = 4 + 4 + 4 + 8 + 8;  // empty name, ndim 0

}  // namespace weight_format
}  // namespace ccvpe
