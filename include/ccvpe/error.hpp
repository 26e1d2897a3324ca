// The one exception type the library throws for bad input: its message names
// the file, tensor, shape or argument at fault.
#pragma once

#include <cstdio>
#include <sstream>
#include <stdexcept>
#include <string>

namespace ccvpe {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

// A name from a file, for a message: in single quotes, bytes outside
// printable ASCII (and the quote and backslash) as \xNN, so a message stays one clean line.
inline std::string quoted(const std::string& s) {
  std::string out = "'";
  for (unsigned char c : s) {
    if (c >= 0x20 && c < 0x7f && c != '\'' && c != '\\') {
      out += static_cast<char>(c);
    } else {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    }
  }
  return out + "'";
}

// A list of values for a message: "[1, 2, 3]".
template <class List>
std::string list_text(const List& values) {
  std::ostringstream s;
  s << '[';
  const char* sep = "";
  for (const auto& v : values) s << sep << v, sep = ", ";
  s << ']';
  return s.str();
}

// A number for a message: up to 10 significant digits ("%.10g").
inline std::string number_text(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

}  // namespace ccvpe
