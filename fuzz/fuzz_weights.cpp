// WeightFile::load on arbitrary bytes. Both CRC-32 fields are rewritten with
// the CRCs of the input (where data_offset lies inside it), so mutations get
// past the checksum checks into the metadata, tensor-set and value checks;
// the mismatch paths themselves are covered by tests/test_weights.cpp.
#include <zlib.h>

#include <cstring>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/family.hpp"
#include "memfd.hpp"

namespace {

void put32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}

uint64_t get64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = v << 8 | p[i];
  return v;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<uint8_t> bytes(data, data + size);
  if (size >= 56) {
    const uint64_t data_offset = get64(&bytes[32]);
    if (data_offset >= 56 && data_offset <= size) {
      const uInt header_len = static_cast<uInt>(data_offset - 56);
      const uInt data_len = static_cast<uInt>(size - data_offset);
      put32(&bytes[48], static_cast<uint32_t>(crc32(crc32(0L, Z_NULL, 0), bytes.data() + 56, header_len)));
      put32(&bytes[52], static_cast<uint32_t>(crc32(crc32(0L, Z_NULL, 0), bytes.data() + data_offset, data_len)));
    }
  }
  const MemFile file(bytes.data(), bytes.size());
  try {
    const ccvpe::ModelFile m = ccvpe::load_model_file(file.path());
    const ccvpe::WeightFile& w = m.weights;
    for (const std::string& name : w.names()) {
      const float* p = w.get(name, w.shape_of(name));
      volatile float first = p[0];
      (void)first;
    }
  } catch (const ccvpe::Error&) {
  }
  return 0;
}
