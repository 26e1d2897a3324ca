#include "file_mapping.hpp"

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <limits>

#include "ccvpe/error.hpp"

#if defined(__unix__) || defined(__APPLE__)
#define CCVPE_MMAP 1
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#else
#define CCVPE_MMAP 0
#include <fstream>
#endif

namespace ccvpe {

void FileMapping::FreeBytes::operator()(unsigned char* p) const { std::free(p); }

FileMapping::~FileMapping() {
#if CCVPE_MMAP
  if (addr_ != nullptr) munmap(addr_, static_cast<size_t>(size_));
#endif
}

void FileMapping::release_resident() const {
#if CCVPE_MMAP
  if (addr_ != nullptr) madvise(addr_, static_cast<size_t>(size_), MADV_DONTNEED);
#endif
}

void FileMapping::open(const std::string& path, uint64_t min_size) {
#if CCVPE_MMAP
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(path + ": cannot open: " + std::strerror(errno));
  struct stat st;
  if (fstat(fd, &st) != 0) {
    const int e = errno;
    ::close(fd);
    throw Error(path + ": cannot stat: " + std::strerror(e));
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd);
    throw Error(path + ": not a regular file");
  }
  size_ = static_cast<uint64_t>(st.st_size);
  if (size_ < min_size) {
    ::close(fd);
    return;
  }
  if (size_ > static_cast<uint64_t>(std::numeric_limits<size_t>::max())) {
    ::close(fd);
    throw Error(path + ": file too large to map");
  }
  void* p = mmap(nullptr, static_cast<size_t>(size_), PROT_READ, MAP_PRIVATE, fd, 0);
  const int e = errno;
  ::close(fd);
  if (p == MAP_FAILED) throw Error(path + ": cannot map: " + std::strerror(e));
  addr_ = p;
#else
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw Error(path + ": cannot open");
  size_ = static_cast<uint64_t>(in.tellg());
  if (size_ < min_size) return;
  owned_.reset(static_cast<unsigned char*>(std::aligned_alloc(64, (size_ + 63) / 64 * 64)));
  if (!owned_) throw Error(path + ": out of memory reading the file");
  in.seekg(0);
  if (!in.read(reinterpret_cast<char*>(owned_.get()), static_cast<std::streamsize>(size_)))
    throw Error(path + ": read error");
  addr_ = owned_.get();
#endif
}

}  // namespace ccvpe
