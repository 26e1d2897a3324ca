#include "zip.hpp"

#include <algorithm>

#include "ccvpe/byte_order.hpp"

namespace ccvpe {
namespace {

constexpr uint64_t kMaxDeflateRatio = 1032;  // deflate cannot compress better
constexpr uint32_t kSigLocal = 0x04034b50;
constexpr uint32_t kSigCentral = 0x02014b50;
constexpr uint32_t kSigEnd = 0x06054b50;
constexpr uint32_t kSigEnd64 = 0x06064b50;
constexpr uint32_t kSigLocator64 = 0x07064b50;

}  // namespace

ZipArchive::ZipArchive(const std::string& path) : file_(open_for_reading(path)) {
  std::FILE* f = file_.get();
  const uint64_t fsize = file_size(f, path);
  if (fsize < 22) throw Error(path + ": not a zip/.npz archive (too short)");

  // End of central directory: the last signature whose comment length fits.
  const uint64_t tail_len = std::min<uint64_t>(fsize, 22 + 0xFFFF);
  std::vector<unsigned char> tail(static_cast<std::size_t>(tail_len));
  read_at(f, fsize - tail_len, tail.data(), tail.size(), path);
  int64_t eocd = -1;
  for (int64_t i = static_cast<int64_t>(tail_len) - 22; i >= 0; --i) {
    const unsigned char* p = tail.data() + i;
    if (load_le32(p) == kSigEnd && load_le16(p + 20) == tail_len - static_cast<uint64_t>(i) - 22) {
      eocd = i;
      break;
    }
  }
  if (eocd < 0) throw Error(path + ": not a zip/.npz archive (no end-of-central-directory record)");
  const unsigned char* e = tail.data() + eocd;
  const uint64_t eocd_pos = fsize - tail_len + static_cast<uint64_t>(eocd);
  uint64_t disk = load_le16(e + 4), cd_disk = load_le16(e + 6);
  uint64_t entries_disk = load_le16(e + 8), entries = load_le16(e + 10);
  uint64_t cd_size = load_le32(e + 12), cd_offset = load_le32(e + 16);
  uint64_t cd_end = eocd_pos;  // where the central directory should end

  if (eocd_pos >= 20) {
    unsigned char loc[20];
    read_at(f, eocd_pos - 20, loc, 20, path);
    if (load_le32(loc) == kSigLocator64) {
      const uint64_t rec_pos = load_le64(loc + 8);
      if (load_le32(loc + 4) != 0 || load_le32(loc + 16) > 1) throw Error(path + ": multi-disk zip archives are not supported");
      if (rec_pos > eocd_pos - 20 || eocd_pos - 20 - rec_pos < 56)
        throw Error(path + ": corrupt zip64 end-of-central-directory locator");
      unsigned char rec[56];
      read_at(f, rec_pos, rec, 56, path);
      if (load_le32(rec) != kSigEnd64) throw Error(path + ": corrupt zip64 end-of-central-directory record");
      disk = load_le32(rec + 16);
      cd_disk = load_le32(rec + 20);
      entries_disk = load_le64(rec + 24);
      entries = load_le64(rec + 32);
      cd_size = load_le64(rec + 40);
      cd_offset = load_le64(rec + 48);
      // Data may legally sit between the zip64 record and the locator; the
      // central directory ends where the record begins.
      cd_end = rec_pos;
    }
  }
  if (disk != 0 || cd_disk != 0 || entries_disk != entries)
    throw Error(path + ": multi-disk zip archives are not supported");
  if (cd_size > cd_end || cd_offset > cd_end - cd_size)
    throw Error(path + ": corrupt zip archive (central directory outside the file)");
  // Bytes prepended to the archive shift every offset (as Python's zipfile allows).
  const uint64_t concat = cd_end - cd_size - cd_offset;
  const uint64_t cd_pos = cd_offset + concat;
  concat_ = concat;
  cd_pos_ = cd_pos;
  if (entries > cd_size / 46) throw Error(path + ": corrupt zip archive (entry count exceeds central directory)");

  std::vector<unsigned char> cd(static_cast<std::size_t>(cd_size));
  read_at(f, cd_pos, cd.data(), cd.size(), path);
  std::size_t p = 0;
  for (uint64_t i = 0; i < entries; ++i) {
    if (cd.size() - p < 46 || load_le32(&cd[p]) != kSigCentral)
      throw Error(path + ": corrupt zip central directory (entry " + std::to_string(i) + ")");
    const unsigned char* c = &cd[p];
    ZipMember z;
    z.flags = load_le16(c + 8);
    z.method = load_le16(c + 10);
    z.crc = static_cast<uint32_t>(load_le32(c + 16));
    z.csize = load_le32(c + 20);
    z.usize = load_le32(c + 24);
    const std::size_t nlen = load_le16(c + 28), xlen = load_le16(c + 30), clen = load_le16(c + 32);
    uint64_t start_disk = load_le16(c + 34);
    z.local_offset = load_le32(c + 42);
    if (cd.size() - p - 46 < nlen + xlen + clen)
      throw Error(path + ": corrupt zip central directory (entry " + std::to_string(i) + " overruns it)");
    z.name.assign(reinterpret_cast<const char*>(c + 46), nlen);
    // zip64 extra: the fields whose 32-bit (16-bit) value is saturated, in order.
    const unsigned char* x = c + 46 + nlen;
    std::size_t xp = 0;
    bool got64 = false;
    while (xlen - xp >= 4) {
      const uint64_t id = load_le16(x + xp), len = load_le16(x + xp + 2);
      if (len > xlen - xp - 4) throw Error(path + ": corrupt extra field of member '" + z.name + "'");
      if (id == 0x0001 && !got64) {
        got64 = true;
        const unsigned char* q = x + xp + 4;
        uint64_t left = len;
        auto take = [&](uint64_t& v, uint64_t saturated, const char* field) {
          if (v != saturated) return;
          if (left < 8) throw Error(path + ": zip64 extra of member '" + z.name + "' lacks the " + field);
          v = load_le64(q);
          q += 8;
          left -= 8;
        };
        take(z.usize, 0xFFFFFFFFull, "uncompressed size");
        take(z.csize, 0xFFFFFFFFull, "compressed size");
        take(z.local_offset, 0xFFFFFFFFull, "header offset");
        if (start_disk == 0xFFFF && left >= 4) start_disk = load_le32(q);
      }
      xp += 4 + len;
    }
    if ((z.usize == 0xFFFFFFFFull || z.csize == 0xFFFFFFFFull || z.local_offset == 0xFFFFFFFFull) && !got64)
      throw Error(path + ": member '" + z.name + "' needs a zip64 extra field that is missing");
    if (start_disk != 0) throw Error(path + ": multi-disk zip archives are not supported");
    members_.push_back(std::move(z));
    p += 46 + nlen + xlen + clen;
  }
}

void ZipArchive::read_member(const ZipMember& z, const std::string& what,
                             const std::function<void(ByteSource&)>& read) const {
  std::FILE* f = file_.get();
  const uint64_t concat = concat_, cd_pos = cd_pos_;
  if (z.flags & 0x41) throw Error(what + " is encrypted (not supported)");
  if (z.method != 0 && z.method != 8)
    throw Error(what + " uses zip compression method " + std::to_string(z.method) +
                " (only stored and deflated are supported)");
  if (z.method == 0 && z.csize != z.usize)
    throw Error(what + ": stored member with compressed size " + std::to_string(z.csize) +
                " != uncompressed size " + std::to_string(z.usize));
  if (z.method == 8 && z.usize / kMaxDeflateRatio > z.csize + 1)
    throw Error(what + ": implausible size " + std::to_string(z.usize) + " for " + std::to_string(z.csize) +
                " deflated bytes");
  // Local header: its name and extra lengths locate the data.
  const uint64_t lh = z.local_offset + concat;
  if (lh > cd_pos || cd_pos - lh < 30) throw Error(what + ": local header offset outside the archive");
  unsigned char l[30];
  read_at(f, lh, l, 30, what);
  if (load_le32(l) != kSigLocal) throw Error(what + ": bad local header signature");
  const uint64_t lnlen = load_le16(l + 26), lxlen = load_le16(l + 28);
  const uint64_t data_pos = lh + 30 + lnlen + lxlen;
  if (data_pos > cd_pos || z.csize > cd_pos - data_pos) throw Error(what + ": data runs past the central directory");
  std::string lname(static_cast<std::size_t>(lnlen), '\0');
  read_at(f, lh + 30, &lname[0], lname.size(), what);
  if (lname != z.name) throw Error(what + ": local header names '" + lname + "' instead");

  if (z.method == 0) {
    FileRangeSource src(f, data_pos, z.csize, what, true);
    read(src);
    if (src.crc() != z.crc) throw Error(what + ": CRC-32 mismatch (corrupt data)");
  } else {
    InflateSource src(f, data_pos, z.csize, z.usize, what);
    read(src);
    src.finish();
    if (src.crc() != z.crc) throw Error(what + ": CRC-32 mismatch (corrupt data)");
  }
}

}  // namespace ccvpe
