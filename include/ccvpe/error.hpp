// The one exception type the library throws for bad input: its message names
// the file, tensor, shape or argument at fault.
#pragma once

#include <stdexcept>
#include <string>

namespace ccvpe {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace ccvpe
