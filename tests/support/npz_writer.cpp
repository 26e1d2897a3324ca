#include "npz_writer.hpp"

#include <algorithm>
#include <cmath>
#include <set>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/byte_order.hpp"
#include "ccvpe/crc32.hpp"

namespace ccvpe {
namespace {

constexpr uint64_t kZip32Limit = 0x7FFFFFFFull;  // as Python's zipfile (ZIP64_LIMIT)
constexpr uint64_t kZipCountLimit = 0xFFFFull;   // ZIP_FILECOUNT_LIMIT + 1
constexpr uint32_t kSigLocal = 0x04034b50;
constexpr uint32_t kSigCentral = 0x02014b50;
constexpr uint32_t kSigEnd = 0x06054b50;
constexpr uint32_t kSigEnd64 = 0x06064b50;
constexpr uint32_t kSigLocator64 = 0x07064b50;
constexpr uint64_t kDosDate = (0 << 9) | (1 << 5) | 1;  // 1980-01-01
constexpr uint64_t kDosTime = 0;

void put16(std::string& s, uint64_t v) { append_le(s, v, 2); }
void put32(std::string& s, uint64_t v) { append_le(s, v, 4); }
void put64(std::string& s, uint64_t v) { append_le(s, v, 8); }

bool has_non_ascii(const std::string& s) {
  return std::any_of(s.begin(), s.end(), [](char c) { return static_cast<unsigned char>(c) >= 0x80; });
}

}  // namespace

void write_npz(const std::string& path, const std::vector<NpzMember>& members) {
  // Validate everything before creating the file.
  std::set<std::string> names;
  std::vector<std::pair<std::string, uint64_t>> headers;  // npy header, data bytes
  for (const NpzMember& m : members) {
    const std::string what = path + ": member '" + m.name + "'";
    if (m.name.empty()) throw Error(path + ": npz member with an empty name");
    if (m.name.find('\0') != std::string::npos) throw Error(what + ": name contains a NUL byte");
    if (m.name.size() + 4 > 0xFFFF) throw Error(what + ": name too long");
    if (!names.insert(m.name).second) throw Error(what + " given twice");
    if (m.dtype != NpyDtype::Float32 && m.dtype != NpyDtype::Int64) throw Error(what + ": unsupported dtype");
    const uint64_t count = npy_element_count(m.shape, what);
    if (count > 0 && !m.data) throw Error(what + ": null data for shape " + shape_string(m.shape));
    headers.emplace_back(npy_header(m.dtype, m.shape), count * (m.dtype == NpyDtype::Float32 ? 4 : 8));
  }

  AtomicFile out(path);
  std::string central;
  for (std::size_t i = 0; i < members.size(); ++i) {
    const NpzMember& m = members[i];
    const std::string name = m.name + ".npy";
    const std::string& header = headers[i].first;
    const uint64_t nbytes = headers[i].second;
    const uint64_t size = header.size() + nbytes;
    const uint64_t offset = out.position();
    const uint32_t crc = crc32(crc32(0, header.data(), header.size()), m.data, nbytes);
    const uint64_t flags = has_non_ascii(name) ? 0x800 : 0;  // UTF-8 name
    const bool big = size > kZip32Limit;
    const bool far = offset > kZip32Limit;

    std::string local;
    put32(local, kSigLocal);
    put16(local, big ? 45 : 20);
    put16(local, flags);
    put16(local, 0);  // stored
    put16(local, kDosTime);
    put16(local, kDosDate);
    put32(local, crc);
    put32(local, big ? 0xFFFFFFFFull : size);
    put32(local, big ? 0xFFFFFFFFull : size);
    put16(local, name.size());
    put16(local, big ? 20 : 0);
    local += name;
    if (big) {
      put16(local, 0x0001);
      put16(local, 16);
      put64(local, size);
      put64(local, size);
    }
    out.write(local);
    out.write(header);
    out.write(m.data, static_cast<std::size_t>(nbytes));

    std::string extra;
    if (big || far) {
      std::string fields;
      if (big) {
        put64(fields, size);
        put64(fields, size);
      }
      if (far) put64(fields, offset);
      put16(extra, 0x0001);
      put16(extra, fields.size());
      extra += fields;
    }
    const uint64_t version = (big || far) ? 45 : 20;
    put32(central, kSigCentral);
    put16(central, version);  // made by: MS-DOS attributes, spec version
    put16(central, version);  // needed to extract
    put16(central, flags);
    put16(central, 0);
    put16(central, kDosTime);
    put16(central, kDosDate);
    put32(central, crc);
    put32(central, big ? 0xFFFFFFFFull : size);
    put32(central, big ? 0xFFFFFFFFull : size);
    put16(central, name.size());
    put16(central, extra.size());
    put16(central, 0);  // comment
    put16(central, 0);  // disk
    put16(central, 0);  // internal attributes
    put32(central, 0);  // external attributes
    put32(central, far ? 0xFFFFFFFFull : offset);
    central += name;
    central += extra;
  }
  const uint64_t cd_offset = out.position();
  const uint64_t cd_size = central.size();
  const uint64_t n = members.size();
  out.write(central);
  std::string end;
  if (n >= kZipCountLimit || cd_size > kZip32Limit || cd_offset > kZip32Limit) {
    const uint64_t rec_pos = out.position();
    put32(end, kSigEnd64);
    put64(end, 44);  // size of the rest of this record
    put16(end, 45);
    put16(end, 45);
    put32(end, 0);
    put32(end, 0);
    put64(end, n);
    put64(end, n);
    put64(end, cd_size);
    put64(end, cd_offset);
    put32(end, kSigLocator64);
    put32(end, 0);
    put64(end, rec_pos);
    put32(end, 1);
  }
  put32(end, kSigEnd);
  put16(end, 0);
  put16(end, 0);
  put16(end, std::min<uint64_t>(n, 0xFFFF));
  put16(end, std::min<uint64_t>(n, 0xFFFF));
  put32(end, std::min<uint64_t>(cd_size, 0xFFFFFFFFull));
  put32(end, std::min<uint64_t>(cd_offset, 0xFFFFFFFFull));
  put16(end, 0);
  out.write(end);
  out.commit();
}

void write_npz(const std::string& path, const std::map<std::string, NpyArray>& members) {
  std::vector<NpzMember> list;
  std::vector<std::vector<int64_t>> ints;  // Int64 members converted back
  ints.reserve(members.size());
  for (const auto& kv : members) {
    const NpyArray& a = kv.second;
    const uint64_t count = npy_element_count(a.shape, path + ": member '" + kv.first + "'");
    if (count != a.data.size())
      throw Error(path + ": member '" + kv.first + "' has " + std::to_string(a.data.size()) +
                  " values but shape " + shape_string(a.shape));
    NpzMember m;
    m.name = kv.first;
    m.shape = a.shape;
    if (a.stored_dtype == NpyDtype::Int64) {
      ints.emplace_back(a.data.size());
      for (std::size_t i = 0; i < a.data.size(); ++i) {
        const float v = a.data[i];
        if (!(v > -9.2e18f && v < 9.2e18f) || v != std::nearbyint(v))
          throw Error(path + ": int64 member '" + kv.first + "' holds the non-integer value " + std::to_string(v));
        ints.back()[i] = static_cast<int64_t>(v);
      }
      m.dtype = NpyDtype::Int64;
      m.data = ints.back().data();
    } else {
      m.dtype = NpyDtype::Float32;
      m.data = a.data.data();
    }
    list.push_back(std::move(m));
  }
  write_npz(path, list);
}

}  // namespace ccvpe
