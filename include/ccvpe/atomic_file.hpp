// Writing a file so that readers see all of it or none: the bytes go to a
// temporary file next to the target, renamed onto it by commit(); the
// destructor removes the temporary when commit() was not reached, so a
// failure leaves nothing behind and an existing target untouched. A target
// that exists and is not a regular file (/dev/null, a named pipe) is written
// in place instead.
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

namespace ccvpe {

// Throws ccvpe::Error ("OPTION OUTPUT is the same file as the input INPUT")
// when output names the same file as one of inputs: the same device and
// inode, through symbolic and hard links. An output that does not exist yet,
// "-" (stdout), an empty input and a non-regular output (/dev/null) pass.
void refuse_output_onto_inputs(const std::string& option, const std::string& output,
                               const std::vector<std::string>& inputs);
// The same, one input at a time (a list of a million images, checked as it
// is read): the output is looked at once.
class OutputGuard {
 public:
  OutputGuard(std::string option, std::string output);
  void check(const std::string& input) const;  // throws as refuse_output_onto_inputs

 private:
  std::string option_, output_;
  bool exists_ = false;
  unsigned long long device_ = 0, inode_ = 0;
};

// Installs handlers of SIGINT and SIGTERM that unlink the temporary file of
// every AtomicFile not yet committed and exit with 128 + the signal (130,
// 143). Idempotent.
void remove_temporaries_on_signals();

class AtomicFile {
 public:
  explicit AtomicFile(std::string path);  // throws ccvpe::Error naming the path
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  ~AtomicFile();

  void write(const void* data, std::size_t n);
  void write(const std::string& s) { write(s.data(), s.size()); }
  uint64_t position() const { return position_; }
  void commit();

 private:
  std::string path_;
  std::string tmp_;
  int slot_ = -1;  // in the signal handlers' table of temporaries
  std::FILE* file_ = nullptr;
  uint64_t position_ = 0;
  bool committed_ = false;
};

}  // namespace ccvpe
