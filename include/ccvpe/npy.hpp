// NumPy .npy / .npz files: the golden tensors, --dump and the seeded test
// weights. Writing .npz is test support (tests/support/npz_writer.hpp).
//
// Reading is strict. A .npy file must be format version 1.0, 2.0 or 3.0 with a
// header dictionary holding exactly 'descr', 'fortran_order' and 'shape';
// descr must be '<f4' (little-endian float32), fortran_order False (C order).
// Big-endian data, Fortran order and every other dtype are refused with a
// ccvpe::Error naming the file. The number of data bytes must equal
// product(shape) * 4 exactly (no truncation, no trailing bytes); this is
// checked before anything of that size is allocated.
//
// .npz files are zip archives of .npy members, as np.savez (method "stored")
// and np.savez_compressed (method "deflate") write them, zip64 included.
// Member names lose their ".npy" suffix, as np.load reports them. CRC-32s are
// checked. Encrypted, multi-disk or otherwise-compressed archives, members not
// ending in ".npy" and duplicate names are refused.
//
// The host must be little-endian (checked at compile time).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "ccvpe/tensor.hpp"

namespace ccvpe {

// Element type of an .npy array as stored in the file.
enum class NpyDtype {
  Float32,  // '<f4'
  Int64,    // '<i8' (accepted only inside .npz archives, see read_npz)
};

struct NpyArray {
  Shape shape;              // [] for a 0-d array (one element)
  std::vector<float> data;  // product(shape) values, C order
  // What the file held. read_npy only returns Float32; read_npz reports Int64
  // for members it converted (see there).
  NpyDtype stored_dtype = NpyDtype::Float32;

  int64_t size() const { return static_cast<int64_t>(data.size()); }
};

// Reads a float32 .npy file. Throws ccvpe::Error (message names `path`) on
// I/O errors and on anything but a '<f4', C-order array whose data length
// matches its shape.
NpyArray read_npy(const std::string& path);

// Parses an in-memory .npy image; `what` names it in error messages.
NpyArray parse_npy(const void* bytes, std::size_t size, const std::string& what);

// Writes `data` (product(shape) float32 values, C order) as a version 1.0
// '<f4' C-order .npy. Atomic: the bytes go to a temporary file next to `path`
// that is renamed onto `path` only when complete; on failure nothing is left
// behind and an existing `path` is untouched. Throws ccvpe::Error.
void write_npy(const std::string& path, const float* data, const Shape& shape);

// Reads every member of an .npz archive (stored or deflated), keyed by member
// name without ".npy". float32 members are returned as they are. int64
// members (e.g. BatchNorm num_batches_tracked counters) are converted to
// float32 (values beyond +-2^24 are rounded to the nearest float) and
// flagged with stored_dtype = Int64. Any other dtype is an error naming the
// member and the archive.
std::map<std::string, NpyArray> read_npz(const std::string& path);

// The element count of an array of this shape (at most 64 dimensions, none
// negative, small enough for int64 byte counts); an Error naming `what`
// otherwise.
uint64_t npy_element_count(const Shape& shape, const std::string& what);

// The complete version 1.0 .npy header ('<f4' or '<i8', C order), magic to
// '\n', padded to a multiple of 64 bytes.
std::string npy_header(NpyDtype dtype, const Shape& shape);

}  // namespace ccvpe
