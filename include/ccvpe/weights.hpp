// The ccvpe weight file (format version 1, see weights_format.md): a
// generic, versioned container of typed metadata and named float tensors,
// loaded with full validation, and its writer. It knows nothing of the model:
// family.hpp says which metadata and tensors a CCVPE model needs and checks
// them through the schema hook below.
//
// WeightFile::load maps the file read-only and checks every count, length,
// offset and size against the bytes really there before it allocates or
// reads anything else; then the header CRC-32, unique keys and names,
// non-overlapping blobs and zero padding; then the caller's schema (metadata
// and tensor table, before any data are read); then the data CRC-32 and
// finally the values (no NaN / Inf). float32 tensors are used in place from
// the mapping (blob offsets are 64-byte aligned); float16 tensors are
// converted into owned, 64-byte aligned float32 buffers. Every error is a
// ccvpe::Error whose message starts with the file path and names the field or
// tensor at fault.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/tensor.hpp"

namespace ccvpe {

enum class DType : uint32_t { Float32 = 0, Float16 = 1 };

enum class MetadataType : uint32_t { Int64 = 1, Float64 = 2, String = 3, Int64Array = 4, Float64Array = 5 };
const char* metadata_type_name(MetadataType type);  // "int64", "float64", "string", "int64[]", "float64[]"

// One metadata value; the field of its type is set.
struct MetadataValue {
  MetadataType type = MetadataType::Int64;
  int64_t i = 0;
  double f = 0;
  std::string s;
  std::vector<int64_t> ints;
  std::vector<double> floats;
};
using Metadata = std::map<std::string, MetadataValue>;
// A metadata entry to write, in file order.
struct MetadataEntry {
  std::string key;
  MetadataValue value;
};
MetadataEntry metadata_int(std::string key, int64_t v);
MetadataEntry metadata_float(std::string key, double v);
MetadataEntry metadata_string(std::string key, std::string v);
MetadataEntry metadata_ints(std::string key, std::vector<int64_t> v);
MetadataEntry metadata_floats(std::string key, std::vector<double> v);

// A tensor table entry as the file declares it.
struct TensorInfo {
  std::string name;
  DType dtype = DType::Float32;
  Shape shape;
};

// What a reader requires of a file: called by load with the file's path,
// metadata and tensor table (file order) after the table has been parsed and
// before any data are read; throws ccvpe::Error to refuse the file.
using WeightSchema = std::function<void(const std::string& path, const Metadata& metadata,
                                        const std::vector<TensorInfo>& tensors)>;

class WeightFile {
 public:
  static WeightFile load(const std::string& path, const WeightSchema& schema = {});  // throws ccvpe::Error
  // The same checks up to and including the schema, without reading the
  // data section (no data CRC, no values; get() throws): what a packed-weights
  // cache of the file is keyed on (weight_cache.hpp).
  static WeightFile load_header(const std::string& path, const WeightSchema& schema = {});

  WeightFile(WeightFile&&) noexcept;
  WeightFile& operator=(WeightFile&&) noexcept;
  WeightFile(const WeightFile&) = delete;
  WeightFile& operator=(const WeightFile&) = delete;
  ~WeightFile();  // unmaps the file

  const Metadata& metadata() const;
  const std::string& path() const;
  bool has(const std::string& name) const;
  const Shape& shape_of(const std::string& name) const;  // throws if missing
  DType dtype_of(const std::string& name) const;          // as stored; throws if missing
  // float32 values of `name` (float16 tensors were converted at load), after
  // checking that its shape equals `expected`; the error names the file, the
  // tensor and both shapes. The pointer is 64-byte aligned and lives as long
  // as this WeightFile (moves keep it valid).
  const float* get(const std::string& name, const Shape& expected) const;
  std::vector<std::string> names() const;  // file (table) order
  uint32_t header_crc() const;              // the header's stored CRC-32s
  uint32_t data_crc() const;
  uint64_t file_size() const;
  std::size_t size() const;                // number of tensors
  // Bytes of float32 buffers this object owns (the converted float16
  // tensors); float32 tensors are read in place from the mapping.
  std::size_t owned_bytes() const;
  // Drops the process's resident copy of the mapped file (load() does so
  // after validating it): pointers from get() stay valid, their pages come
  // back from the page cache when read. Model's constructor calls it as it
  // repacks, so the file and the packed weights are not resident at once.
  void release_pages() const;

 private:
  struct Impl;
  explicit WeightFile(std::unique_ptr<Impl> impl);
  static std::unique_ptr<Impl> open_checked(const std::string& path, const WeightSchema& schema, bool read_data);
  std::unique_ptr<Impl> impl_;
};

// Writes a file in this format, atomically (AtomicFile): the metadata in the
// given order, the tensors in the given order, each blob at the next multiple
// of 64 with zero padding, then both CRCs. Only the layout is checked (unique
// keys and names, the format's size limits, dims >= 1, non-null data); the
// values are written as given, so tests can make files a schema must refuse.
// Throws ccvpe::Error naming the path.
struct TensorToWrite {
  std::string name;
  Shape shape;
  const float* data;
  bool as_f16 = false;
};
void write_weight_file(const std::string& path, const std::vector<MetadataEntry>& metadata,
                       const std::vector<TensorToWrite>& tensors);

}  // namespace ccvpe
