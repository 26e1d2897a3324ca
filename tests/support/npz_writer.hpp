// Writing .npz archives: test support (the seeded weights, the fuzz seeds and
// the tests' own archives), built only with CCVPE_BUILD_TESTS. The library
// itself only reads .npz (npy.hpp).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "ccvpe/npy.hpp"

namespace ccvpe {

// One member to write: `data` points at product(shape) elements of `dtype`
// (float or int64_t), C order; it is only read during write_npz.
struct NpzMember {
  std::string name;  // without ".npy"; non-empty, unique in the archive
  Shape shape;
  NpyDtype dtype = NpyDtype::Float32;
  const void* data = nullptr;
};

// Writes an uncompressed .npz (zip method "stored", CRC-32 per member, zip64
// records where a size, offset or count exceeds the 32/16-bit zip fields),
// readable by np.load and Python's zipfile. Members are written in the given
// order, each as a version 1.0 .npy ('<f4' or '<i8', C order). Timestamps are
// fixed (1980-01-01 00:00) so equal inputs give identical files. Atomic like
// write_npy.
void write_npz(const std::string& path, const std::vector<NpzMember>& members);

// Convenience: float32 members, in the map's (sorted) order.
void write_npz(const std::string& path, const std::map<std::string, NpyArray>& members);

}  // namespace ccvpe
