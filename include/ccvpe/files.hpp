// Reading a whole file, with the checks every reader of user files needs: a
// regular file (not a directory, device or pipe), its size capped before
// anything is allocated.
#pragma once

#include <cstdint>
#include <string>

namespace ccvpe {

// The bytes of the regular file `path`, at most max_bytes of them (and at
// least one unless allow_empty). A ccvpe::Error otherwise, its message
// "PATH: " + what + the problem: "cannot open: no such file" (or the system's
// reason), "is a directory", "not a regular file", "empty file", "N bytes,
// more than the limit of M", "read error (...)". `what` gives the reader's
// context, e.g. "cannot read image: ".
std::string read_file(const std::string& path, std::uint64_t max_bytes, const std::string& what = "",
                      bool allow_empty = true);
// The first `prefix` bytes (all of a shorter file), after the same checks of
// the whole file as read_file.
std::string read_file_prefix(const std::string& path, std::uint64_t max_bytes, std::size_t prefix,
                             const std::string& what = "", bool allow_empty = true);

}  // namespace ccvpe
