#include "ccvpe/atomic_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>

#include "ccvpe/error.hpp"

namespace ccvpe {
namespace {
std::string errno_text() { return std::strerror(errno); }
}  // namespace

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)) {
  // An existing target that is not a regular file (/dev/null, /dev/stdout, a
  // named pipe) is written in place: renaming over it would replace the
  // device or pipe with a regular file.
  struct stat st {};
  if (::stat(path_.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) {
    if (S_ISDIR(st.st_mode)) throw Error(path_ + ": is a directory");
    const int fd = ::open(path_.c_str(), O_WRONLY | O_CLOEXEC);
    if (fd < 0) throw Error(path_ + ": cannot open for writing: " + errno_text());
    file_ = ::fdopen(fd, "wb");
    if (!file_) {
      const std::string why = errno_text();
      ::close(fd);
      throw Error(path_ + ": cannot open for writing: " + why);
    }
    return;
  }
  static std::atomic<unsigned> counter{0};
  for (int attempt = 0; attempt < 100; ++attempt) {
    std::string tmp = path_ + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter++);
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd < 0) {
      if (errno == EEXIST) continue;
      throw Error(path_ + ": cannot create temporary file " + tmp + ": " + errno_text());
    }
    file_ = ::fdopen(fd, "wb");
    if (!file_) {
      const std::string why = errno_text();
      ::close(fd);
      ::unlink(tmp.c_str());
      throw Error(path_ + ": cannot open temporary file: " + why);
    }
    tmp_ = std::move(tmp);
    return;
  }
  throw Error(path_ + ": cannot create a unique temporary file");
}

AtomicFile::~AtomicFile() {
  if (file_) std::fclose(file_);
  if (!committed_ && !tmp_.empty()) ::unlink(tmp_.c_str());
}

void AtomicFile::write(const void* data, std::size_t n) {
  if (n == 0) return;
  if (std::fwrite(data, 1, n, file_) != n) throw Error(path_ + ": write failed: " + errno_text());
  position_ += n;
}

void AtomicFile::commit() {
  std::FILE* f = file_;
  file_ = nullptr;
  if (std::fflush(f) != 0) {
    const std::string why = errno_text();
    std::fclose(f);
    throw Error(path_ + ": write failed: " + why);
  }
  if (std::fclose(f) != 0) throw Error(path_ + ": write failed: " + errno_text());
  if (!tmp_.empty() && std::rename(tmp_.c_str(), path_.c_str()) != 0)
    throw Error(path_ + ": cannot rename temporary file into place: " + errno_text());
  committed_ = true;
}

}  // namespace ccvpe
