#include "ccvpe/files.hpp"

#include <sys/stat.h>

#include <cerrno>
#include <cstring>
#include <fstream>

#include "ccvpe/error.hpp"

namespace ccvpe {

std::string read_file(const std::string& path, std::uint64_t max_bytes, const std::string& what, bool allow_empty) {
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
  std::string bytes(static_cast<std::size_t>(st.st_size), '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (static_cast<std::size_t>(in.gcount()) != bytes.size() || in.peek() != std::char_traits<char>::eof())
    throw Error(at + "read error (the file changed size while being read?)");
  return bytes;
}

}  // namespace ccvpe
