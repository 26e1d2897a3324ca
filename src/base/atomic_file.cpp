#include "ccvpe/atomic_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>

#include "ccvpe/error.hpp"

namespace ccvpe {
namespace {
std::string errno_text() { return std::strerror(errno); }

// The temporaries of live AtomicFiles, for the signal handlers: each slot
// holds a malloc'd path or null (the handlers only load and unlink).
constexpr int kSlots = 256;
std::atomic<char*> g_temporaries[kSlots];

int register_temporary(const std::string& path) {
  char* copy = static_cast<char*>(std::malloc(path.size() + 1));
  if (!copy) return -1;
  std::memcpy(copy, path.c_str(), path.size() + 1);
  for (int i = 0; i < kSlots; ++i) {
    char* expected = nullptr;
    if (g_temporaries[i].compare_exchange_strong(expected, copy)) return i;
  }
  std::free(copy);
  return -1;  // more than kSlots files at once: this one is left to the destructor
}

void unregister_temporary(int slot) {
  if (slot >= 0) std::free(g_temporaries[slot].exchange(nullptr));
}

extern "C" void remove_temporaries_and_exit(int sig) {
  for (auto& t : g_temporaries)
    if (char* p = t.load()) ::unlink(p);
  ::_exit(128 + sig);
}
}  // namespace

void remove_temporaries_on_signals() {
  struct sigaction sa {};
  sa.sa_handler = remove_temporaries_and_exit;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

OutputGuard::OutputGuard(std::string option, std::string output)
    : option_(std::move(option)), output_(std::move(output)) {
  if (output_.empty() || output_ == "-") return;
  struct stat out {};
  if (::stat(output_.c_str(), &out) != 0 || !S_ISREG(out.st_mode)) return;
  exists_ = true, device_ = out.st_dev, inode_ = out.st_ino;
}

void OutputGuard::check(const std::string& input) const {
  struct stat st {};
  if (!exists_ || input.empty() || ::stat(input.c_str(), &st) != 0) return;
  if (st.st_dev == device_ && st.st_ino == inode_)
    throw Error(option_ + " " + output_ + " is the same file as the input " + input +
                ": writing it would destroy the input (choose another output)");
}

void refuse_output_onto_inputs(const std::string& option, const std::string& output,
                               const std::vector<std::string>& inputs) {
  const OutputGuard guard(option, output);
  for (const std::string& in : inputs) guard.check(in);
}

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
    slot_ = register_temporary(tmp_);
    return;
  }
  throw Error(path_ + ": cannot create a unique temporary file");
}

AtomicFile::~AtomicFile() {
  if (file_) std::fclose(file_);
  if (!committed_ && !tmp_.empty()) ::unlink(tmp_.c_str());
  unregister_temporary(slot_);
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
  unregister_temporary(slot_);
  slot_ = -1;
}

}  // namespace ccvpe
