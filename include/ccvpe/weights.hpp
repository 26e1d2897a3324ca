// The ccvpe weight file (format version 1, see weights_format.md): loading
// with full validation, the expected tensor set of each model family, and a
// writer.
//
// WeightFile::load maps the file read-only and checks every count, length,
// offset and size against the bytes really there before it allocates or
// reads anything else, then checks both CRC-32s, the metadata (every
// required key, its type, and the family's fixed numbers), the tensor set
// against expected_tensors(family), and finally the values (no NaN / Inf).
// float32 tensors are used in place from the mapping (blob offsets are
// 64-byte aligned); float16 tensors are converted into owned, 64-byte aligned
// float32 buffers. Every error is a ccvpe::Error whose message starts with
// the file path and names the field or tensor at fault.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/tensor.hpp"

namespace ccvpe {

enum class Family { Vigor, Kitti, Oxford };
enum class MatchingWindow { Front, Centre };
enum class AngleConvention { CcwPanoCentre, CwCamera };

const char* family_name(Family family);      // "vigor", "kitti", "oxford"
const char* window_name(MatchingWindow w);    // "front", "centre"
const char* angle_convention_name(AngleConvention a);  // "ccw_pano_centre", "cw_camera"

// The file's metadata, validated by WeightFile::load.
struct ModelConfig {
  Family family = Family::Vigor;
  std::string family_name;                  // "vigor" ...
  int ground_height = 0, ground_width = 0, aerial_size = 0;
  bool ground_circular = false;             // ground_padding "circular" (else "zero")
  int orientations = 0;                     // R
  std::array<int, 6> roll_steps{}, descriptor_channels{};
  int aerial_descriptor_length = 0;         // D
  int ground_feature_height = 0, ground_feature_width = 0;  // H', W'
  MatchingWindow window = MatchingWindow::Front;
  AngleConvention angle_convention = AngleConvention::CcwPanoCentre;
  int orientation_channel_sign = 1;         // +1 / -1
  std::array<float, 3> normalize_mean{}, normalize_std{};
  double metres_per_pixel = 0.0;
  std::string converter, source;
};

// The spec section 1 configuration of a published model of this family
// (VIGOR: full 320 x 640 panorama, circular padding, New York ground sampling
// 0.113248 * 640 / 512 m/px; KITTI 0.1960 m/px; Oxford 0.092404 * 800 / 512).
// converter = "ccvpe weights.cpp", source = "".
ModelConfig default_config(Family family);

// The tensors (name, shape) a file of this family must hold, in state_dict
// order: the published manifest less *.num_batches_tracked and *._fc.*
// (716 per family). Built from the architecture (EfficientNet-B0, spec
// section 2; descriptor and decoder widths from the family's numbers).
std::vector<std::pair<std::string, Shape>> expected_tensors(Family family);

enum class DType : uint32_t { Float32 = 0, Float16 = 1 };

class WeightFile {
 public:
  static WeightFile load(const std::string& path);  // throws ccvpe::Error

  WeightFile(WeightFile&&) noexcept;
  WeightFile& operator=(WeightFile&&) noexcept;
  WeightFile(const WeightFile&) = delete;
  WeightFile& operator=(const WeightFile&) = delete;
  ~WeightFile();  // unmaps the file

  const ModelConfig& config() const;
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
  std::unique_ptr<Impl> impl_;
};

// Writes a file in this format: the required metadata from `cfg` (the family
// string is cfg.family_name when non-empty, else family_name(cfg.family)),
// the tensors in the given order, each blob at the next multiple of 64 with
// zero padding, then both CRCs. Only the layout is checked (unique names,
// ndim <= 8, dims >= 1, non-null data); the config and values are written as
// given, so tests can make files the loader must refuse. Throws ccvpe::Error.
struct TensorToWrite {
  std::string name;
  Shape shape;
  const float* data;
  bool as_f16 = false;
};
void write_weight_file(const std::string& path, const ModelConfig& cfg,
                       const std::vector<TensorToWrite>& tensors);

// IEEE binary16 <-> binary32 by hand: subnormals, +-0, +-Inf and NaN exact;
// float_to_half rounds to nearest, ties to even, overflowing to Inf, and
// keeps NaN a (quiet) NaN.
float half_to_float(uint16_t h);
uint16_t float_to_half(float f);

}  // namespace ccvpe
