// Reading zip archives as numpy writes .npz files: stored and deflated
// members, zip64 records and extras, bytes prepended to the archive (as
// Python's zipfile allows). Multi-disk archives are refused. Internal to the
// format layer (read_npz).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "byte_source.hpp"

namespace ccvpe {

struct ZipMember {
  std::string name;
  uint64_t method = 0;
  uint64_t flags = 0;
  uint32_t crc = 0;
  uint64_t csize = 0;
  uint64_t usize = 0;
  uint64_t local_offset = 0;
};

class ZipArchive {
 public:
  // Opens `path` and reads its central directory; throws ccvpe::Error naming
  // the path on anything but a well-formed single-disk archive.
  explicit ZipArchive(const std::string& path);

  const std::vector<ZipMember>& members() const { return members_; }

  // Reads member m: read(source) consumes its uncompressed bytes, then the
  // CRC-32 (and, deflated, the end of the stream) is checked. Refuses
  // encrypted members and methods other than stored and deflate; `what`
  // names the member in errors.
  void read_member(const ZipMember& m, const std::string& what, const std::function<void(ByteSource&)>& read) const;

 private:
  FilePtr file_;
  uint64_t concat_ = 0;  // bytes prepended to the archive
  uint64_t cd_pos_ = 0;  // where the central directory starts
  std::vector<ZipMember> members_;
};

}  // namespace ccvpe
