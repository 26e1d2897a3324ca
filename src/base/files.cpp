#include "ccvpe/files.hpp"

#include <sys/stat.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>

#include "ccvpe/error.hpp"

namespace ccvpe {

std::string read_file_prefix(const std::string& path, std::uint64_t max_bytes, std::size_t prefix,
                             const std::string& what, bool allow_empty) {
  const std::string at = path + ": " + what;
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0)
    throw Error(at + "cannot open: " + (errno == ENOENT ? "no such file" : std::strerror(errno)));
  if (S_ISDIR(st.st_mode)) throw Error(at + "is a directory");
  if (!S_ISREG(st.st_mode)) throw Error(at + "not a regular file");
  if (st.st_size == 0 && !allow_empty) throw Error(at + "empty file");
  if (static_cast<std::uint64_t>(st.st_size) > max_bytes)
    throw Error(at + std::to_string(st.st_size) + " bytes, more than the limit of " + std::to_string(max_bytes));
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(at + "cannot open: " + std::strerror(errno));
  const bool whole = prefix >= static_cast<std::size_t>(st.st_size);
  std::string bytes(whole ? static_cast<std::size_t>(st.st_size) : prefix, '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (static_cast<std::size_t>(in.gcount()) != bytes.size() || (whole && in.peek() != std::char_traits<char>::eof()))
    throw Error(at + "read error (the file changed size while being read?)");
  return bytes;
}

std::string read_file(const std::string& path, std::uint64_t max_bytes, const std::string& what, bool allow_empty) {
  return read_file_prefix(path, max_bytes, std::numeric_limits<std::size_t>::max(), what, allow_empty);
}

}  // namespace ccvpe
