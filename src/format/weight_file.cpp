// The weight file reader, format version 1 (weights_format.md).
#include "ccvpe/weights.hpp"

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <future>
#include <sstream>
#include <thread>
#include <unordered_map>

#include "ccvpe/crc32.hpp"
#include "ccvpe/half.hpp"
#include "ccvpe/byte_order.hpp"
#include "file_mapping.hpp"
#include "weight_format.hpp"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "ccvpe weight files are little-endian and float32 blobs are used in place: little-endian hosts only"
#endif

namespace ccvpe {

using namespace weight_format;

const char* metadata_type_name(MetadataType t) {
  switch (t) {
    case MetadataType::Int64: return "int64";
    case MetadataType::Float64: return "float64";
    case MetadataType::String: return "string";
    case MetadataType::Int64Array: return "int64[]";
    case MetadataType::Float64Array: return "float64[]";
  }
  return "unknown";
}

MetadataEntry metadata_int(std::string key, int64_t v) {
  MetadataEntry e{std::move(key), {}};
  e.value.type = MetadataType::Int64, e.value.i = v;
  return e;
}
MetadataEntry metadata_float(std::string key, double v) {
  MetadataEntry e{std::move(key), {}};
  e.value.type = MetadataType::Float64, e.value.f = v;
  return e;
}
MetadataEntry metadata_string(std::string key, std::string v) {
  MetadataEntry e{std::move(key), {}};
  e.value.type = MetadataType::String, e.value.s = std::move(v);
  return e;
}
MetadataEntry metadata_ints(std::string key, std::vector<int64_t> v) {
  MetadataEntry e{std::move(key), {}};
  e.value.type = MetadataType::Int64Array, e.value.ints = std::move(v);
  return e;
}
MetadataEntry metadata_floats(std::string key, std::vector<double> v) {
  MetadataEntry e{std::move(key), {}};
  e.value.type = MetadataType::Float64Array, e.value.floats = std::move(v);
  return e;
}

namespace {

std::string hex32(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%08x", v);
  return buf;
}

// The same CRC over up to 4 parts on their own threads, joined with
// crc32_combine: checking a 250 MB file is most of opening it.
uint32_t crc32_parallel(const unsigned char* p, uint64_t n) {
  const uint64_t parts = std::min<uint64_t>({4, std::max(1u, std::thread::hardware_concurrency()), n / (16u << 20) + 1});
  if (parts <= 1) return crc32(0, p, n);
  const uint64_t step = n / parts, last = n - (parts - 1) * step;  // the last part takes the remainder
  std::vector<std::future<uint32_t>> crcs;
  for (uint64_t i = 1; i < parts; ++i)
    crcs.push_back(std::async(std::launch::async, [p, i, n = i + 1 == parts ? last : step, step] {
      return crc32(0, p + i * step, n);
    }));
  uLong crc = crc32(0, p, step);
  for (uint64_t i = 1; i < parts; ++i)
    crc = crc32_combine(crc, crcs[i - 1].get(), static_cast<z_off_t>(i + 1 == parts ? last : step));
  return static_cast<uint32_t>(crc);
}

// Bounds-checked little-endian reader over [pos, end) of the header region.
class Reader {
 public:
  Reader(const std::string& path, const unsigned char* base, uint64_t pos, uint64_t end)
      : path_(path), base_(base), pos_(pos), end_(end) {}
  uint64_t pos() const { return pos_; }
  uint64_t left() const { return end_ - pos_; }

  const unsigned char* take(uint64_t n, const std::string& what) {
    if (n > left()) {
      throw Error(path_ + ": truncated " + what + ": needs " + std::to_string(n) + " bytes at offset " +
                  std::to_string(pos_) + ", only " + std::to_string(left()) +
                  " left before data_offset " + std::to_string(end_));
    }
    const unsigned char* p = base_ + pos_;
    pos_ += n;
    return p;
  }
  uint32_t u32(const std::string& what) { return load_le32(take(4, what)); }
  uint64_t u64(const std::string& what) { return load_le64(take(8, what)); }
  int64_t i64(const std::string& what) {
    const uint64_t v = u64(what);
    int64_t r;
    std::memcpy(&r, &v, 8);
    return r;
  }
  double f64(const std::string& what) {
    const uint64_t v = u64(what);
    double r;
    std::memcpy(&r, &v, 8);
    return r;
  }
  std::string str(uint32_t max_len, const std::string& what) {
    const uint32_t n = u32(what + " length");
    if (n > max_len) {
      throw Error(path_ + ": " + what + " length " + std::to_string(n) + " exceeds the limit of " +
                  std::to_string(max_len) + " bytes (offset " + std::to_string(pos_ - 4) + ")");
    }
    const unsigned char* p = take(n, what);
    return std::string(reinterpret_cast<const char*>(p), n);
  }

 private:
  const std::string& path_;
  const unsigned char* base_;
  uint64_t pos_, end_;
};

struct Entry {
  std::string name;
  DType dtype = DType::Float32;
  Shape shape;
  uint64_t elements = 0;
  uint64_t offset = 0;  // from data_offset
  uint64_t nbytes = 0;
  const float* data = nullptr;
};

struct FreeFloats {
  void operator()(float* p) const { std::free(p); }
};

}  // namespace

struct WeightFile::Impl {
  std::string path;
  Metadata metadata;
  FileMapping map;
  std::vector<Entry> entries;
  std::unordered_map<std::string, size_t> index;
  std::unique_ptr<float, FreeFloats> owned;  // converted float16 tensors
  size_t owned_bytes = 0;
  uint32_t header_crc = 0, data_crc = 0;  // as stored
  bool data_loaded = false;

  [[noreturn]] void fail(const std::string& msg) const { throw Error(path + ": " + msg); }
  const Entry& entry(const std::string& name) const {
    auto it = index.find(name);
    if (it == index.end()) fail("no tensor " + quoted(name) + " in the file");
    return entries[it->second];
  }
  void parse_and_check(const WeightSchema& schema, bool read_data);
  void load_values(const unsigned char* data);
};

void WeightFile::Impl::parse_and_check(const WeightSchema& schema, bool read_data) {
  const unsigned char* base = map.data();
  const uint64_t file_size = map.size();

  // Fixed header.
  if (std::memcmp(base, kMagic, 8) != 0)
    fail("bad magic " + quoted(std::string(reinterpret_cast<const char*>(base), 8)) +
         ", expected 'CCVPEWTS' (not a ccvpe weight file)");
  const uint32_t version = load_le32(base + 8);
  if (version != kVersion)
    fail("format version " + std::to_string(version) + " is not supported (this reader reads version " +
         std::to_string(kVersion) + ")");
  const uint32_t flags = load_le32(base + 12);
  if (flags != 0) fail("flags = " + hex32(flags) + ", must be 0 (reserved)");
  const uint64_t metadata_count = load_le64(base + 16);
  const uint64_t tensor_count = load_le64(base + 24);
  const uint64_t data_offset = load_le64(base + 32);
  const uint64_t data_size = load_le64(base + 40);
  header_crc = load_le32(base + kHeaderCrcAt);
  data_crc = load_le32(base + kDataCrcAt);
  if (metadata_count > kMaxMetadata)
    fail("metadata_count " + std::to_string(metadata_count) + " exceeds the limit of " + std::to_string(kMaxMetadata));
  if (tensor_count > kMaxTensors)
    fail("tensor_count " + std::to_string(tensor_count) + " exceeds the limit of " + std::to_string(kMaxTensors));
  if (data_offset % kAlign != 0)
    fail("data_offset " + std::to_string(data_offset) + " is not a multiple of " + std::to_string(kAlign));
  if (data_offset < kFixedHeader) fail("data_offset " + std::to_string(data_offset) + " is inside the fixed header");
  if (data_offset > file_size)
    fail("truncated: data_offset " + std::to_string(data_offset) + " lies beyond the end of the file (" +
         std::to_string(file_size) + " bytes)");
  if (data_size != file_size - data_offset) {
    const bool short_file = data_size > file_size - data_offset;
    fail(std::string(short_file ? "truncated data section: data_size " : "trailing bytes after the data section: data_size ") +
         std::to_string(data_size) + " at data_offset " + std::to_string(data_offset) + " needs a file of " +
         (short_file ? "more than " + std::to_string(file_size) : std::to_string(data_offset + data_size)) +
         " bytes, the file has " + std::to_string(file_size));
  }
  const uint64_t region = data_offset - kFixedHeader;
  if (metadata_count * kMinMetaEntry + tensor_count * kMinTensorEntry > region)
    fail("truncated header: metadata_count " + std::to_string(metadata_count) + " and tensor_count " +
         std::to_string(tensor_count) + " need at least " +
         std::to_string(metadata_count * kMinMetaEntry + tensor_count * kMinTensorEntry) + " bytes, only " +
         std::to_string(region) + " lie before data_offset");
  const uint32_t hcrc = crc32(0, base + kFixedHeader, region);
  if (hcrc != header_crc)
    fail("header_crc32 mismatch: stored " + hex32(header_crc) + ", computed " + hex32(hcrc) +
         " over bytes [56, data_offset)");

  Reader rd(path, base, kFixedHeader, data_offset);

  // Metadata entries.
  Metadata& meta = metadata;
  for (uint64_t i = 0; i < metadata_count; ++i) {
    const std::string where = "metadata entry " + std::to_string(i);
    std::string key = rd.str(kMaxKey, where + " key");
    const std::string what = "metadata " + quoted(key);
    MetadataValue v;
    const uint32_t type = rd.u32(what + " type");
    v.type = static_cast<MetadataType>(type);
    switch (v.type) {
      case MetadataType::Int64: v.i = rd.i64(what + " value"); break;
      case MetadataType::Float64: v.f = rd.f64(what + " value"); break;
      case MetadataType::String: v.s = rd.str(kMaxString, what + " value"); break;
      case MetadataType::Int64Array:
      case MetadataType::Float64Array: {
        const uint64_t count = rd.u64(what + " count");
        if (count > kMaxArray)
          fail(what + ": array count " + std::to_string(count) + " exceeds the limit of " + std::to_string(kMaxArray));
        if (count * 8 > rd.left()) rd.take(count * 8, what + " values");
        for (uint64_t k = 0; k < count; ++k) {
          if (v.type == MetadataType::Int64Array) v.ints.push_back(rd.i64(what + " values"));
          else v.floats.push_back(rd.f64(what + " values"));
        }
        break;
      }
      default: fail(what + ": unknown metadata type " + std::to_string(type));
    }
    if (meta.count(key)) fail(what + " appears twice (keys are unique)");
    meta.emplace(std::move(key), std::move(v));
  }

  // Tensor table.
  entries.reserve(static_cast<size_t>(tensor_count));
  for (uint64_t i = 0; i < tensor_count; ++i) {
    Entry e;
    e.name = rd.str(kMaxKey, "tensor table entry " + std::to_string(i) + " name");
    const std::string what = "tensor " + quoted(e.name);
    const uint32_t dtype = rd.u32(what + " dtype");
    if (dtype != 0 && dtype != 1)
      fail(what + ": unknown dtype " + std::to_string(dtype) + " (0 = float32, 1 = float16)");
    e.dtype = static_cast<DType>(dtype);
    const uint64_t elem = dtype == 0 ? 4 : 2;
    const uint32_t ndim = rd.u32(what + " ndim");
    if (ndim > kMaxNdim) fail(what + ": ndim " + std::to_string(ndim) + " exceeds " + std::to_string(kMaxNdim));
    std::vector<uint64_t> dims(ndim);
    uint64_t product = 1;
    bool too_big = false;
    for (uint32_t d = 0; d < ndim; ++d) {
      dims[d] = rd.u64(what + " dims");
      if (dims[d] == 0) fail(what + ": dimension " + std::to_string(d) + " is 0 (dims must be >= 1)");
      // Each dim >= 1, so the product only grows: bound it by the data section.
      if (!too_big && dims[d] > (data_size / elem) / product) too_big = true;
      if (!too_big) product *= dims[d];
    }
    if (too_big)
      fail(what + ": shape " + list_text(dims) + " needs more bytes than the data section holds (data_size " +
           std::to_string(data_size) + ")");
    e.elements = product;
    for (uint64_t d : dims) e.shape.push_back(static_cast<int64_t>(d));
    e.offset = rd.u64(what + " offset");
    e.nbytes = rd.u64(what + " nbytes");
    if (e.offset % kAlign != 0)
      fail(what + ": offset " + std::to_string(e.offset) + " is not a multiple of " + std::to_string(kAlign));
    if (e.nbytes != product * elem)
      fail(what + ": nbytes " + std::to_string(e.nbytes) + ", but shape " + shape_string(e.shape) + " of " +
           (dtype == 0 ? "float32" : "float16") + " needs " + std::to_string(product * elem));
    if (e.offset > data_size || e.nbytes > data_size - e.offset)
      fail(what + ": blob at offset " + std::to_string(e.offset) + " (+" + std::to_string(e.nbytes) +
           " bytes) lies outside the data section (data_size " + std::to_string(data_size) + ")");
    auto [it, inserted] = index.emplace(e.name, entries.size());
    if (!inserted)
      fail(what + " appears twice in the tensor table (entries " + std::to_string(it->second) + " and " +
           std::to_string(i) + ")");
    entries.push_back(std::move(e));
  }
  for (uint64_t p = rd.pos(); p < data_offset; ++p)
    if (base[p] != 0)
      fail("non-zero byte at offset " + std::to_string(p) + " between the tensor table and data_offset " +
           std::to_string(data_offset));

  // Blobs must not overlap.
  std::vector<size_t> order(entries.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return entries[a].offset != entries[b].offset ? entries[a].offset < entries[b].offset : a < b;
  });
  for (size_t k = 1; k < order.size(); ++k) {
    const Entry& a = entries[order[k - 1]];
    const Entry& b = entries[order[k]];
    if (a.offset + a.nbytes > b.offset)
      fail("tensors " + quoted(a.name) + " [" + std::to_string(a.offset) + ", " + std::to_string(a.offset + a.nbytes) +
           ") and " + quoted(b.name) + " [" + std::to_string(b.offset) + ", " + std::to_string(b.offset + b.nbytes) +
           ") overlap in the data section");
  }

  if (schema) {
    std::vector<TensorInfo> table;
    table.reserve(entries.size());
    for (const Entry& e : entries) table.push_back({e.name, e.dtype, e.shape});
    schema(path, metadata, table);
  }
  if (!read_data) return;

  const unsigned char* data = base + data_offset;
  const uint32_t dcrc = crc32_parallel(data, data_size);
  if (dcrc != data_crc)
    fail("data_crc32 mismatch: stored " + hex32(data_crc) + ", computed " + hex32(dcrc) + " over the data section");

  // Bytes between (and around) blobs are zero.
  uint64_t at = 0;
  auto check_zero = [&](uint64_t from, uint64_t to, const std::string& after) {
    for (uint64_t p = from; p < to; ++p)
      if (data[p] != 0)
        fail("non-zero padding byte at data offset " + std::to_string(p) + " (" + after + ")");
  };
  std::string prev = "before the first tensor";
  for (size_t k : order) {
    check_zero(at, entries[k].offset, prev);
    at = entries[k].offset + entries[k].nbytes;
    prev = "after tensor " + quoted(entries[k].name);
  }
  check_zero(at, data_size, prev);

  load_values(data);
  data_loaded = true;
}

namespace {
// All 65536 conversions, made once by half_to_float: the loader's float16
// path is then one load per element.
const float* half_table() {
  static const std::vector<float> table = [] {
    std::vector<float> t(65536);
    for (uint32_t h = 0; h < 65536; ++h) t[h] = half_to_float(static_cast<uint16_t>(h));
    return t;
  }();
  return table.data();
}
}  // namespace

void WeightFile::Impl::load_values(const unsigned char* data) {
  size_t halves = 0;
  for (const Entry& e : entries)
    if (e.dtype == DType::Float16) halves += (static_cast<size_t>(e.elements) * 4 + kAlign - 1) / kAlign * kAlign;
  if (halves > 0) {
    owned.reset(static_cast<float*>(std::aligned_alloc(kAlign, halves)));
    if (!owned) fail("out of memory converting float16 tensors (" + std::to_string(halves) + " bytes)");
    owned_bytes = halves;
  }
  float* next = owned.get();
  for (Entry& e : entries) {
    const unsigned char* blob = data + e.offset;
    const size_t n = static_cast<size_t>(e.elements);
    size_t bad = n;
    if (e.dtype == DType::Float32) {
      // Exponent all ones: Inf or NaN. Scan by chunks, locate afterwards.
      const uint32_t* u = reinterpret_cast<const uint32_t*>(blob);
      uint32_t any = 0;
      for (size_t i = 0; i < n; ++i) any |= uint32_t((u[i] & 0x7f800000u) == 0x7f800000u);
      if (any)
        for (size_t i = 0; i < n && bad == n; ++i)
          if ((u[i] & 0x7f800000u) == 0x7f800000u) bad = i;
      e.data = reinterpret_cast<const float*>(blob);
    } else {
      const uint16_t* h = reinterpret_cast<const uint16_t*>(blob);
      const float* table = half_table();
      uint32_t any = 0;
      for (size_t i = 0; i < n; ++i) {
        any |= uint32_t((h[i] & 0x7c00u) == 0x7c00u);
        next[i] = table[h[i]];
      }
      if (any)
        for (size_t i = 0; i < n && bad == n; ++i)
          if ((h[i] & 0x7c00u) == 0x7c00u) bad = i;
      e.data = next;
      next += (n * 4 + kAlign - 1) / kAlign * kAlign / 4;
    }
    if (bad != n) {
      const float v = e.data[bad];
      fail("tensor " + quoted(e.name) + " holds a non-finite value (" + (std::isnan(v) ? "NaN" : v > 0 ? "+Inf" : "-Inf") +
           ") at element " + std::to_string(bad));
    }
  }
}

WeightFile::WeightFile(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
WeightFile::WeightFile(WeightFile&&) noexcept = default;
WeightFile& WeightFile::operator=(WeightFile&&) noexcept = default;
WeightFile::~WeightFile() = default;

std::unique_ptr<WeightFile::Impl> WeightFile::open_checked(const std::string& path, const WeightSchema& schema,
                                                          bool read_data) {
  auto impl = std::make_unique<Impl>();
  impl->path = path;
  impl->map.open(path, kFixedHeader);
  if (impl->map.size() < kFixedHeader)
    throw Error(path + ": truncated fixed header: the file has " + std::to_string(impl->map.size()) +
                " bytes, the header alone needs 56");
  impl->parse_and_check(schema, read_data);
  return impl;
}

WeightFile WeightFile::load(const std::string& path, const WeightSchema& schema) {
  auto impl = open_checked(path, schema, true);
  impl->map.release_resident();  // validation read every byte
  return WeightFile(std::move(impl));
}

WeightFile WeightFile::load_header(const std::string& path, const WeightSchema& schema) {
  return WeightFile(open_checked(path, schema, false));
}

const Metadata& WeightFile::metadata() const { return impl_->metadata; }
const std::string& WeightFile::path() const { return impl_->path; }
bool WeightFile::has(const std::string& name) const { return impl_->index.count(name) != 0; }
const Shape& WeightFile::shape_of(const std::string& name) const { return impl_->entry(name).shape; }
DType WeightFile::dtype_of(const std::string& name) const { return impl_->entry(name).dtype; }
std::size_t WeightFile::size() const { return impl_->entries.size(); }
std::size_t WeightFile::owned_bytes() const { return impl_->owned_bytes; }
void WeightFile::release_pages() const { impl_->map.release_resident(); }

uint32_t WeightFile::header_crc() const { return impl_->header_crc; }
uint32_t WeightFile::data_crc() const { return impl_->data_crc; }
uint64_t WeightFile::file_size() const { return impl_->map.size(); }

const float* WeightFile::get(const std::string& name, const Shape& expected) const {
  if (!impl_->data_loaded) impl_->fail("tensor " + quoted(name) + " asked of a file opened for its header only");
  const Entry& e = impl_->entry(name);
  if (e.shape != expected)
    impl_->fail("tensor " + quoted(name) + " has shape " + shape_string(e.shape) + ", the model expects " +
                shape_string(expected));
  return e.data;
}

std::vector<std::string> WeightFile::names() const {
  std::vector<std::string> out;
  out.reserve(impl_->entries.size());
  for (const Entry& e : impl_->entries) out.push_back(e.name);
  return out;
}

}  // namespace ccvpe
