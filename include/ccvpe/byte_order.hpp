// Integers in byte buffers, whatever the host's byte order: little-endian
// (the weight file, .npy/.npz and zip, most image headers) and big-endian
// (PNG, JPEG, big-endian TIFF).
#pragma once

#include <cstdint>
#include <string>

namespace ccvpe {

inline uint16_t load_le16(const unsigned char* p) { return static_cast<uint16_t>(p[0] | p[1] << 8); }
inline uint32_t load_le32(const unsigned char* p) {
  return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24;
}
inline uint64_t load_le64(const unsigned char* p) { return uint64_t(load_le32(p)) | uint64_t(load_le32(p + 4)) << 32; }

inline uint16_t load_be16(const unsigned char* p) { return static_cast<uint16_t>(p[0] << 8 | p[1]); }
inline uint32_t load_be32(const unsigned char* p) {
  return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | uint32_t(p[3]);
}

// Appends v's `bytes` low bytes, least significant first.
inline void append_le(std::string& out, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) out.push_back(static_cast<char>(v >> (8 * i)));
}

}  // namespace ccvpe
