// A file's bytes, read-only: mmap on POSIX (an owned, 64-byte aligned copy
// elsewhere). Internal to the format layer (the weight file reader).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

namespace ccvpe {

class FileMapping {
 public:
  FileMapping() = default;
  FileMapping(const FileMapping&) = delete;
  FileMapping& operator=(const FileMapping&) = delete;
  ~FileMapping();

  const unsigned char* data() const { return static_cast<const unsigned char*>(addr_); }
  uint64_t size() const { return size_; }

  // Opens `path` (a regular file); if it has fewer than `min_size` bytes,
  // returns with size() set and no mapping, so the caller can report the
  // truncation. Throws ccvpe::Error naming the path.
  void open(const std::string& path, uint64_t min_size);

  // Drops this process's resident pages of the mapping; reads fault them
  // back in from the page cache (the mapping is read-only, so nothing is lost).
  void release_resident() const;

 private:
  void* addr_ = nullptr;
  uint64_t size_ = 0;
  struct FreeBytes {
    void operator()(unsigned char* p) const;
  };
  std::unique_ptr<unsigned char, FreeBytes> owned_;  // without mmap
};

}  // namespace ccvpe
