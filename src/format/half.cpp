#include "ccvpe/half.hpp"

#include <cstring>

namespace ccvpe {

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1fu;
  uint32_t mant = h & 0x3ffu;
  uint32_t bits;
  if (exp == 0) {
    if (mant == 0) {
      bits = sign;  // +-0
    } else {        // subnormal: mant * 2^-24, renormalise
      int e = -14;
      while ((mant & 0x400u) == 0) {
        mant <<= 1;
        --e;
      }
      mant &= 0x3ffu;
      bits = sign | uint32_t(e + 127) << 23 | mant << 13;
    }
  } else if (exp == 31) {
    bits = sign | 0x7f800000u | mant << 13;  // Inf, or NaN with its payload
  } else {
    bits = sign | (exp - 15 + 127) << 23 | mant << 13;
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

uint16_t float_to_half(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  const uint16_t sign = static_cast<uint16_t>((x >> 16) & 0x8000u);
  const uint32_t exp = (x >> 23) & 0xffu;
  const uint32_t mant = x & 0x7fffffu;
  if (exp == 255) {
    if (mant == 0) return sign | 0x7c00u;
    return static_cast<uint16_t>(sign | 0x7e00u | (mant >> 13));  // quiet NaN, payload kept
  }
  if (exp == 0) return sign;  // float32 zero or subnormal (< 2^-126): rounds to +-0
  const int e = static_cast<int>(exp) - 127;
  if (e >= -14) {  // half normal range (or overflow)
    uint32_t he = static_cast<uint32_t>(e + 15);
    if (he >= 31) return sign | 0x7c00u;
    uint32_t hm = mant >> 13;
    const uint32_t rest = mant & 0x1fffu;
    if (rest > 0x1000u || (rest == 0x1000u && (hm & 1u))) {
      if (++hm == 0x400u) {
        hm = 0;
        if (++he >= 31) return sign | 0x7c00u;
      }
    }
    return static_cast<uint16_t>(sign | he << 10 | hm);
  }
  // half subnormal: value / 2^-24 = full * 2^(e + 1), full = 1.mant in 24 bits
  const uint32_t full = mant | 0x800000u;
  const int shift = -(e + 1);  // >= 14
  if (shift > 25) return sign;  // < 2^-25: rounds to 0
  uint32_t hm = full >> shift;
  const uint32_t rest = full & ((1u << shift) - 1u);
  const uint32_t halfway = 1u << (shift - 1);
  if (rest > halfway || (rest == halfway && (hm & 1u))) ++hm;
  return static_cast<uint16_t>(sign | hm);  // hm == 0x400 encodes the smallest normal
}

}  // namespace ccvpe
