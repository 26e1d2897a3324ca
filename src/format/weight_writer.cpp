// The weight file writer, format version 1 (weights_format.md).
#include <algorithm>
#include <cstring>
#include <unordered_map>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/crc32.hpp"
#include "ccvpe/half.hpp"
#include "ccvpe/byte_order.hpp"
#include "ccvpe/weights.hpp"
#include "weight_format.hpp"

namespace ccvpe {

using namespace weight_format;

namespace {

void put_string(std::string& b, const std::string& s) {
  append_le(b, s.size(), 4);
  b += s;
}

void put_f64(std::string& b, double v) {
  uint64_t u;
  std::memcpy(&u, &v, 8);
  append_le(b, u, 8);
}

void put_metadata(std::string& b, const std::string& path, const MetadataEntry& m) {
  const std::string what = path + ": metadata " + quoted(m.key);
  if (m.key.size() > kMaxKey) throw Error(what + ": key longer than " + std::to_string(kMaxKey) + " bytes");
  put_string(b, m.key);
  append_le(b, static_cast<uint32_t>(m.value.type), 4);
  switch (m.value.type) {
    case MetadataType::Int64: append_le(b, static_cast<uint64_t>(m.value.i), 8); break;
    case MetadataType::Float64: put_f64(b, m.value.f); break;
    case MetadataType::String:
      if (m.value.s.size() > kMaxString)
        throw Error(what + ": string longer than " + std::to_string(kMaxString) + " bytes");
      put_string(b, m.value.s);
      break;
    case MetadataType::Int64Array:
    case MetadataType::Float64Array: {
      const bool ints = m.value.type == MetadataType::Int64Array;
      const std::size_t n = ints ? m.value.ints.size() : m.value.floats.size();
      if (n > kMaxArray) throw Error(what + ": more than " + std::to_string(kMaxArray) + " values");
      append_le(b, n, 8);
      for (std::size_t k = 0; k < n; ++k)
        ints ? append_le(b, static_cast<uint64_t>(m.value.ints[k]), 8) : put_f64(b, m.value.floats[k]);
      break;
    }
    default: throw Error(what + ": unknown metadata type " + std::to_string(static_cast<uint32_t>(m.value.type)));
  }
}

}  // namespace

void write_weight_file(const std::string& path, const std::vector<MetadataEntry>& metadata,
                       const std::vector<TensorToWrite>& tensors) {
  if (metadata.size() > kMaxMetadata)
    throw Error(path + ": " + std::to_string(metadata.size()) + " metadata entries exceed the limit of " +
                std::to_string(kMaxMetadata));
  if (tensors.size() > kMaxTensors)
    throw Error(path + ": " + std::to_string(tensors.size()) + " tensors exceed the limit of " +
                std::to_string(kMaxTensors));
  std::string h;  // metadata and tensor table: bytes [56, data_offset)
  std::unordered_map<std::string, size_t> keys;
  for (const MetadataEntry& m : metadata) {
    if (!keys.emplace(m.key, 0).second) throw Error(path + ": metadata " + quoted(m.key) + " given twice");
    put_metadata(h, path, m);
  }

  std::vector<uint64_t> offsets(tensors.size()), counts(tensors.size());
  std::unordered_map<std::string, size_t> seen;
  uint64_t end = 0;
  for (size_t i = 0; i < tensors.size(); ++i) {
    const TensorToWrite& t = tensors[i];
    const std::string what = path + ": tensor " + quoted(t.name);
    if (t.name.size() > kMaxKey) throw Error(what + ": name longer than 256 bytes");
    if (!seen.emplace(t.name, i).second) throw Error(what + " given twice");
    if (t.shape.size() > kMaxNdim) throw Error(what + ": more than 8 dimensions");
    if (t.data == nullptr) throw Error(what + ": no data");
    uint64_t n = 1;
    for (int64_t d : t.shape) {
      if (d < 1) throw Error(what + ": dimension < 1 in " + shape_string(t.shape));
      if (static_cast<uint64_t>(d) > (uint64_t(1) << 60) / n) throw Error(what + ": too large");
      n *= static_cast<uint64_t>(d);
    }
    counts[i] = n;
    end = (end + kAlign - 1) / kAlign * kAlign;
    offsets[i] = end;
    end += n * (t.as_f16 ? 2 : 4);
    put_string(h, t.name);
    append_le(h, t.as_f16 ? 1 : 0, 4);
    append_le(h, t.shape.size(), 4);
    for (int64_t d : t.shape) append_le(h, static_cast<uint64_t>(d), 8);
    append_le(h, offsets[i], 8);
    append_le(h, n * (t.as_f16 ? 2 : 4), 8);
  }
  const uint64_t data_offset = (kFixedHeader + h.size() + kAlign - 1) / kAlign * kAlign;
  h.resize(static_cast<size_t>(data_offset - kFixedHeader), '\0');
  const uint64_t data_size = end;

  // The data section, blob by blob with its zero padding: once for the
  // CRC (which the fixed header holds), once into the file.
  auto for_each_piece = [&](auto&& emit) {
    static const unsigned char zeros[kAlign] = {};
    uint64_t at = 0;
    std::vector<uint16_t> half;
    for (size_t i = 0; i < tensors.size(); ++i) {
      emit(zeros, static_cast<size_t>(offsets[i] - at));
      const TensorToWrite& t = tensors[i];
      if (!t.as_f16) {
        emit(t.data, static_cast<size_t>(counts[i] * 4));
      } else {
        const size_t chunk = 1 << 16;
        half.resize(chunk);
        for (uint64_t s = 0; s < counts[i]; s += chunk) {
          const size_t m = static_cast<size_t>(std::min<uint64_t>(chunk, counts[i] - s));
          for (size_t k = 0; k < m; ++k) half[k] = float_to_half(t.data[s + k]);
          emit(half.data(), m * 2);
        }
      }
      at = offsets[i] + counts[i] * (t.as_f16 ? 2 : 4);
    }
  };
  uint32_t data_crc = 0;
  for_each_piece([&](const void* p, size_t n) { data_crc = crc32(data_crc, p, n); });

  std::string fixed(kMagic, kMagic + 8);
  append_le(fixed, kVersion, 4);
  append_le(fixed, 0, 4);  // flags
  append_le(fixed, metadata.size(), 8);
  append_le(fixed, tensors.size(), 8);
  append_le(fixed, data_offset, 8);
  append_le(fixed, data_size, 8);
  append_le(fixed, crc32(0, h.data(), h.size()), 4);
  append_le(fixed, data_crc, 4);

  AtomicFile out(path);
  out.write(fixed);
  out.write(h);
  for_each_piece([&](const void* p, size_t n) { out.write(p, n); });
  out.commit();
}

}  // namespace ccvpe
