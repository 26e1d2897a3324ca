// The weight file: tensor sets, round trips and the loader's refusals.
//
// Broken files are made by RawFile, a serializer written here from
// weights_format.md independently of src/format/weight_file.cpp and
// weight_writer.cpp, so every field can be set to a wrong value. Its data
// section is a sparse run of zeros (plus a few patched bytes) with a CRC
// computed by zlib's crc32_combine, so a full 230 MB VIGOR-family file costs
// a few kB of disk writes; only the two round trips write real data.
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "ccvpe/family.hpp"
#include "ccvpe/half.hpp"
#include "ccvpe/weights.hpp"

#if defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#endif

namespace fs = std::filesystem;
using namespace ccvpe;

namespace {

// ------------------------------------------------------------ temp files

class TempDir {
 public:
  TempDir() {
    long pid = 0;
#if defined(__unix__) || defined(__APPLE__)
    pid = static_cast<long>(getpid());
#endif
    dir_ = fs::temp_directory_path() / ("ccvpe-weights-test-" + std::to_string(pid));
    fs::create_directories(dir_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  std::string file(const std::string& name) const { return (dir_ / name).string(); }

 private:
  fs::path dir_;
};

const TempDir& temp() {
  static TempDir dir;
  return dir;
}

// Removes the file when the test case ends.
struct ScopedFile {
  std::string path;
  explicit ScopedFile(const std::string& name) : path(temp().file(name)) {}
  ~ScopedFile() {
    std::error_code ec;
    fs::remove(path, ec);
  }
};

// ------------------------------------------------------------ byte helpers

using Bytes = std::vector<unsigned char>;

void put32(Bytes& b, uint32_t v) {
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<unsigned char>(v >> (8 * i)));
}
void put64(Bytes& b, uint64_t v) {
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<unsigned char>(v >> (8 * i)));
}
void put_f64(Bytes& b, double d) {
  uint64_t u;
  std::memcpy(&u, &d, 8);
  put64(b, u);
}
void put_str(Bytes& b, const std::string& s) {
  put32(b, static_cast<uint32_t>(s.size()));
  b.insert(b.end(), s.begin(), s.end());
}

uint64_t rd_u64(const std::vector<char>& b, size_t at) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = v << 8 | static_cast<unsigned char>(b[at + static_cast<size_t>(i)]);
  return v;
}

uint32_t crc_of(const Bytes& b) {
  return static_cast<uint32_t>(crc32(crc32(0L, Z_NULL, 0), b.data(), static_cast<uInt>(b.size())));
}

// CRC-32 of n zero bytes, in O(n / 64 KiB) combines instead of reading them.
uint32_t crc_zeros(uint64_t n) {
  static const std::vector<unsigned char> zero(1 << 16, 0);
  static const uLong block = crc32(crc32(0L, Z_NULL, 0), zero.data(), static_cast<uInt>(zero.size()));
  uLong crc = crc32(0L, Z_NULL, 0);
  for (; n >= zero.size(); n -= zero.size()) crc = crc32_combine(crc, block, static_cast<z_off_t>(zero.size()));
  return static_cast<uint32_t>(crc32(crc, zero.data(), static_cast<uInt>(n)));
}

// ------------------------------------------------------------ RawFile

struct RawMeta {
  std::string key;
  uint32_t type;
  Bytes value;
};

RawMeta meta_int(const std::string& k, int64_t v) {
  Bytes b;
  put64(b, static_cast<uint64_t>(v));
  return {k, 1, b};
}
RawMeta meta_f64(const std::string& k, double v) {
  Bytes b;
  put_f64(b, v);
  return {k, 2, b};
}
RawMeta meta_str(const std::string& k, const std::string& v) {
  Bytes b;
  put_str(b, v);
  return {k, 3, b};
}
RawMeta meta_ints(const std::string& k, const std::vector<int64_t>& v) {
  Bytes b;
  put64(b, v.size());
  for (int64_t x : v) put64(b, static_cast<uint64_t>(x));
  return {k, 4, b};
}
RawMeta meta_f64s(const std::string& k, const std::vector<double>& v) {
  Bytes b;
  put64(b, v.size());
  for (double x : v) put_f64(b, x);
  return {k, 5, b};
}

struct RawTensor {
  std::string name;
  uint32_t dtype;
  std::vector<uint64_t> dims;
  uint64_t offset, nbytes;
};

struct RawFile {
  std::string magic = "CCVPEWTS";
  uint32_t version = 1, flags = 0;
  std::vector<RawMeta> meta;
  std::vector<RawTensor> tensors;
  Bytes header_tail;         // bytes after the tensor table (zero padding follows)
  uint64_t data_bytes = 0;   // length of the data section written
  std::map<uint64_t, Bytes> patches;  // data-section offset -> bytes
  // Overrides of computed fields.
  std::optional<uint64_t> metadata_count, tensor_count, data_offset, data_size;
  std::optional<uint32_t> header_crc, data_crc;
  bool data_crc_ignores_patches = false;  // CRC as if the patches were not there

  RawMeta& find_meta(const std::string& key) {
    for (RawMeta& m : meta)
      if (m.key == key) return m;
    FAIL("no metadata " << key);
    throw 0;
  }
  RawTensor& find(const std::string& name) {
    for (RawTensor& t : tensors)
      if (t.name == name) return t;
    FAIL("no tensor " << name);
    throw 0;
  }
  size_t index_of(const std::string& name) const {
    for (size_t i = 0; i < tensors.size(); ++i)
      if (tensors[i].name == name) return i;
    FAIL("no tensor " << name);
    return 0;
  }
  void remove_meta(const std::string& key) {
    meta.erase(std::remove_if(meta.begin(), meta.end(), [&](const RawMeta& m) { return m.key == key; }), meta.end());
  }
  void remove_tensor(const std::string& name) { tensors.erase(tensors.begin() + static_cast<long>(index_of(name))); }
  void put_float(const std::string& name, uint64_t element, float v) {
    const RawTensor& t = find(name);
    Bytes b(4);
    std::memcpy(b.data(), &v, 4);
    patches[t.offset + element * 4] = b;
  }

  Bytes region() const {
    Bytes r;
    for (const RawMeta& m : meta) {
      put_str(r, m.key);
      put32(r, m.type);
      r.insert(r.end(), m.value.begin(), m.value.end());
    }
    for (const RawTensor& t : tensors) {
      put_str(r, t.name);
      put32(r, t.dtype);
      put32(r, static_cast<uint32_t>(t.dims.size()));
      for (uint64_t d : t.dims) put64(r, d);
      put64(r, t.offset);
      put64(r, t.nbytes);
    }
    r.insert(r.end(), header_tail.begin(), header_tail.end());
    return r;
  }

  uint32_t computed_data_crc() const {
    uLong crc = crc32(0L, Z_NULL, 0);
    uint64_t at = 0;
    if (!data_crc_ignores_patches) {
      for (const auto& [off, bytes] : patches) {
        crc = crc32_combine(crc, crc_zeros(off - at), static_cast<z_off_t>(off - at));
        crc = crc32(crc, bytes.data(), static_cast<uInt>(bytes.size()));
        at = off + bytes.size();
      }
    }
    return static_cast<uint32_t>(crc32_combine(crc, crc_zeros(data_bytes - at), static_cast<z_off_t>(data_bytes - at)));
  }

  void write(const std::string& path) const {
    Bytes r = region();
    const uint64_t doff = data_offset ? *data_offset : (56 + r.size() + 63) / 64 * 64;
    r.resize(static_cast<size_t>(doff - 56), 0);  // pad, or cut when data_offset is overridden
    Bytes h(magic.begin(), magic.end());
    h.resize(8, 0);
    put32(h, version);
    put32(h, flags);
    put64(h, metadata_count ? *metadata_count : meta.size());
    put64(h, tensor_count ? *tensor_count : tensors.size());
    put64(h, doff);
    put64(h, data_size ? *data_size : data_bytes);
    put32(h, header_crc ? *header_crc : crc_of(r));
    put32(h, data_crc ? *data_crc : computed_data_crc());
    {
      std::ofstream out(path, std::ios::binary | std::ios::trunc);
      out.write(reinterpret_cast<const char*>(h.data()), static_cast<std::streamsize>(h.size()));
      out.write(reinterpret_cast<const char*>(r.data()), static_cast<std::streamsize>(r.size()));
      REQUIRE(out.good());
    }
    fs::resize_file(path, doff + data_bytes);  // sparse zeros
    if (!patches.empty()) {
      std::fstream io(path, std::ios::binary | std::ios::in | std::ios::out);
      for (const auto& [off, bytes] : patches) {
        io.seekp(static_cast<std::streamoff>(doff + off));
        io.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
      }
      REQUIRE(io.good());
    }
  }
};

std::vector<RawMeta> raw_metadata(const ModelConfig& c) {
  return {
      meta_str("family", c.family_name),
      meta_int("ground_height", c.ground_height),
      meta_int("ground_width", c.ground_width),
      meta_int("aerial_size", c.aerial_size),
      meta_str("ground_padding", c.ground_circular ? "circular" : "zero"),
      meta_int("orientations", c.orientations),
      meta_ints("roll_steps", std::vector<int64_t>(c.roll_steps.begin(), c.roll_steps.end())),
      meta_ints("descriptor_channels", std::vector<int64_t>(c.descriptor_channels.begin(), c.descriptor_channels.end())),
      meta_int("aerial_descriptor_length", c.aerial_descriptor_length),
      meta_ints("ground_feature_size", {c.ground_feature_height, c.ground_feature_width}),
      meta_str("matching_window", c.window == MatchingWindow::Front ? "front" : "centre"),
      meta_str("angle_convention", c.angle_convention == AngleConvention::CcwPanoCentre ? "ccw_pano_centre" : "cw_camera"),
      meta_int("orientation_channel_sign", c.orientation_channel_sign),
      meta_f64s("normalize_mean", {c.normalize_mean[0], c.normalize_mean[1], c.normalize_mean[2]}),
      meta_f64s("normalize_std", {c.normalize_std[0], c.normalize_std[1], c.normalize_std[2]}),
      meta_f64("metres_per_pixel", c.metres_per_pixel),
      meta_str("converter", c.converter),
      meta_str("source", c.source),
  };
}

// A complete, valid file of this family: all tensors, zero values.
RawFile zero_file(Family family, uint32_t dtype = 0, const std::optional<ModelConfig>& cfg = std::nullopt) {
  RawFile f;
  f.meta = raw_metadata(cfg ? *cfg : default_config(family));
  uint64_t at = 0;
  const uint64_t elem = dtype == 0 ? 4 : 2;
  for (const auto& [name, shape] : expected_tensors(family)) {
    RawTensor t{name, dtype, {}, 0, 0};
    uint64_t n = 1;
    for (int64_t d : shape) {
      t.dims.push_back(static_cast<uint64_t>(d));
      n *= static_cast<uint64_t>(d);
    }
    at = (at + 63) / 64 * 64;
    t.offset = at;
    t.nbytes = n * elem;
    at += t.nbytes;
    f.tensors.push_back(t);
  }
  f.data_bytes = at;
  return f;
}

// The message of the Error that loading `path` throws (FAIL if it loads).
std::string load_error(const std::string& path) {
  try {
    load_model_file(path);
  } catch (const Error& e) {
    const std::string msg = e.what();
    if (std::getenv("CCVPE_PRINT_ERRORS")) std::fprintf(stderr, "%s\n", msg.c_str());
    INFO("message: " << msg);
    CHECK(msg.rfind(path + ": ", 0) == 0);  // starts with the file path
    return msg;
  }
  FAIL("loaded " << path << " without an error");
  return "";
}

std::string rejected(const RawFile& f) {
  ScopedFile file("broken.ccvpe");
  f.write(file.path);
  return load_error(file.path);
}

#define CHECK_HAS(msg, part)                         \
  do {                                               \
    const std::string check_has_msg_ = (msg);        \
    INFO("message: " << check_has_msg_);             \
    CHECK_THAT(check_has_msg_, Catch::Contains(part)); \
  } while (0)

void check_config_equal(const ModelConfig& a, const ModelConfig& b) {
  CHECK(a.family == b.family);
  CHECK(a.family_name == b.family_name);
  CHECK(a.ground_height == b.ground_height);
  CHECK(a.ground_width == b.ground_width);
  CHECK(a.aerial_size == b.aerial_size);
  CHECK(a.ground_circular == b.ground_circular);
  CHECK(a.orientations == b.orientations);
  CHECK(a.roll_steps == b.roll_steps);
  CHECK(a.descriptor_channels == b.descriptor_channels);
  CHECK(a.aerial_descriptor_length == b.aerial_descriptor_length);
  CHECK(a.ground_feature_height == b.ground_feature_height);
  CHECK(a.ground_feature_width == b.ground_feature_width);
  CHECK(a.window == b.window);
  CHECK(a.angle_convention == b.angle_convention);
  CHECK(a.orientation_channel_sign == b.orientation_channel_sign);
  CHECK(a.normalize_mean == b.normalize_mean);
  CHECK(a.normalize_std == b.normalize_std);
  CHECK(a.metres_per_pixel == b.metres_per_pixel);
  CHECK(a.converter == b.converter);
  CHECK(a.source == b.source);
}

uint64_t elements(const Shape& s) {
  uint64_t n = 1;
  for (int64_t d : s) n *= static_cast<uint64_t>(d);
  return n;
}

// Deterministic values over many binades (2^-26 .. 2^4), both signs, some
// zeros: float16 subnormals, underflow and rounding all occur.
float pattern(size_t tensor, uint64_t i) {
  uint64_t h = (i + 1) * 0x9E3779B97F4A7C15ull ^ (tensor + 1) * 0xC2B2AE3D27D4EB4Full;
  h ^= h >> 29;
  if ((h & 63) == 0) return 0.0f;
  const uint32_t bits = uint32_t(h >> 63) << 31 | uint32_t(101 + (h >> 32) % 30) << 23 | uint32_t(h >> 6) & 0x7fffffu;
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

}  // namespace

// ============================================================ tensor sets

TEST_CASE("weights: expected_tensors matches the published manifests", "[weights]") {
  for (Family family : {Family::Vigor, Family::Kitti, Family::Oxford}) {
    const std::string name = family_name(family);
    INFO("family " << name);
    std::ifstream in(std::string(CCVPE_TEST_DATA) + "/manifest-" + name + ".json");
    REQUIRE(in.good());
    const nlohmann::ordered_json manifest = nlohmann::ordered_json::parse(in);
    REQUIRE(manifest.size() == 818);
    std::vector<std::pair<std::string, Shape>> want;
    for (const auto& [key, value] : manifest.items()) {
      if (key.size() >= 20 && key.compare(key.size() - 20, 20, ".num_batches_tracked") == 0) continue;
      if (key.find("._fc.") != std::string::npos) continue;
      CHECK(value.at("dtype") == "float32");
      want.emplace_back(key, value.at("shape").get<Shape>());
    }
    const auto got = expected_tensors(family);
    REQUIRE(want.size() == 716);
    REQUIRE(got.size() == want.size());
    for (size_t i = 0; i < got.size(); ++i) {
      INFO("entry " << i);
      CHECK(got[i].first == want[i].first);
      CHECK(shape_string(got[i].second) == shape_string(want[i].second));
    }
  }
}

TEST_CASE("weights: default_config carries the family table (docs/reference.md section 1)", "[weights]") {
  const ModelConfig v = default_config(Family::Vigor), k = default_config(Family::Kitti),
                    o = default_config(Family::Oxford);
  CHECK(v.family_name == "vigor");
  CHECK((v.ground_height == 320 && v.ground_width == 640 && v.ground_circular));
  CHECK((v.ground_feature_height == 10 && v.ground_feature_width == 20));
  CHECK((k.ground_height == 256 && k.ground_width == 1024 && !k.ground_circular));
  CHECK((k.orientations == 16 && k.orientation_channel_sign == -1 && k.aerial_descriptor_length == 2048));
  CHECK(k.roll_steps == std::array<int, 6>{128, 64, 32, 16, 8, 8});
  CHECK((o.ground_height == 154 && o.ground_width == 231 && o.ground_feature_width == 7));
  CHECK(o.window == MatchingWindow::Centre);
  CHECK(o.angle_convention == AngleConvention::CwCamera);
  CHECK(v.angle_convention == AngleConvention::CcwPanoCentre);
  CHECK(k.metres_per_pixel == Approx(0.1960).epsilon(1e-3));
}

// ============================================================ float16

TEST_CASE("weights: float16 conversion handles subnormals and infinities and NaN", "[weights]") {
  CHECK(half_to_float(0x0000) == 0.0f);
  CHECK(std::signbit(half_to_float(0x8000)));
  CHECK(half_to_float(0x0001) == std::ldexp(1.0f, -24));   // smallest subnormal
  CHECK(half_to_float(0x03ff) == std::ldexp(1023.0f, -24));  // largest subnormal
  CHECK(half_to_float(0x0400) == std::ldexp(1.0f, -14));   // smallest normal
  CHECK(half_to_float(0x3c00) == 1.0f);
  CHECK(half_to_float(0xc000) == -2.0f);
  CHECK(half_to_float(0x7bff) == 65504.0f);
  CHECK(half_to_float(0x7c00) == std::numeric_limits<float>::infinity());
  CHECK(half_to_float(0xfc00) == -std::numeric_limits<float>::infinity());
  CHECK(std::isnan(half_to_float(0x7e00)));
  CHECK(std::isnan(half_to_float(0x7c01)));  // signalling NaN stays NaN
  CHECK(std::isnan(half_to_float(0xfe00)));

  // Every finite half survives half -> float -> half; every NaN stays NaN.
  int mismatches = 0;
  for (uint32_t h = 0; h < 65536; ++h) {
    const float f = half_to_float(static_cast<uint16_t>(h));
    const bool nan = (h & 0x7c00u) == 0x7c00u && (h & 0x3ffu) != 0;
    if (nan) {
      mismatches += !std::isnan(f) || (float_to_half(f) & 0x7fffu) <= 0x7c00u;
    } else {
      mismatches += float_to_half(f) != h;
    }
  }
  CHECK(mismatches == 0);

  // Rounding: nearest, ties to even; overflow to Inf; underflow through subnormals.
  CHECK(float_to_half(1.0f + std::ldexp(1.0f, -11)) == 0x3c00);      // tie -> even
  CHECK(float_to_half(1.0f + 3 * std::ldexp(1.0f, -11)) == 0x3c02);  // tie -> even (up)
  CHECK(float_to_half(1.0f + std::ldexp(1.0f, -11) + std::ldexp(1.0f, -20)) == 0x3c01);
  CHECK(float_to_half(65519.0f) == 0x7bff);
  CHECK(float_to_half(65520.0f) == 0x7c00);
  CHECK(float_to_half(-1e10f) == 0xfc00);
  CHECK(float_to_half(std::ldexp(1.0f, -25)) == 0x0000);  // half of the smallest subnormal: tie -> 0
  CHECK(float_to_half(std::ldexp(1.5f, -25)) == 0x0001);
  CHECK(float_to_half(std::ldexp(3.0f, -25)) == 0x0002);  // 1.5 units: tie -> even (2)
  CHECK(float_to_half(std::ldexp(1023.5f, -24)) == 0x0400);  // rounds up into the normals
  CHECK(float_to_half(std::ldexp(1.0f, -30)) == 0x0000);
  CHECK(float_to_half(-std::ldexp(1.0f, -30)) == 0x8000);
  CHECK(float_to_half(std::numeric_limits<float>::denorm_min()) == 0x0000);
  CHECK(float_to_half(std::numeric_limits<float>::infinity()) == 0x7c00);
  const uint16_t qnan = float_to_half(std::numeric_limits<float>::quiet_NaN());
  CHECK((qnan & 0x7c00u) == 0x7c00u);
  CHECK((qnan & 0x3ffu) != 0);
}

// ============================================================ files that load

TEST_CASE("weights: a complete zero file of every family loads", "[weights]") {
  for (Family family : {Family::Vigor, Family::Kitti, Family::Oxford}) {
    INFO("family " << family_name(family));
    ScopedFile file(std::string("zero-") + family_name(family) + ".ccvpe");
    zero_file(family).write(file.path);
    const ModelFile m = load_model_file(file.path);
    const WeightFile& w = m.weights;
    check_config_equal(m.config, default_config(family));
    CHECK(w.path() == file.path);
    const auto want = expected_tensors(family);
    REQUIRE(w.size() == want.size());
    const auto names = w.names();
    for (size_t i = 0; i < want.size(); ++i) {
      CHECK(names[i] == want[i].first);
      CHECK(w.shape_of(want[i].first) == want[i].second);
    }
    CHECK(w.owned_bytes() == 0);
    const float* p = w.get("deconv1.bias", {16});
    CHECK(reinterpret_cast<uintptr_t>(p) % 64 == 0);
    CHECK(std::all_of(p, p + 16, [](float v) { return v == 0.0f; }));
  }
}

TEST_CASE("weights: a VIGOR limited field-of-view config loads", "[weights]") {
  ModelConfig c = default_config(Family::Vigor);
  c.ground_circular = false;
  c.ground_width = 320;  // 180 deg
  c.ground_feature_width = 10;
  ScopedFile file("vigor-fov.ccvpe");
  zero_file(Family::Vigor, 0, c).write(file.path);
  const ModelFile m = load_model_file(file.path);
  const WeightFile& w = m.weights;
  check_config_equal(m.config, c);

  RawFile f = zero_file(Family::Vigor, 0, c);
  f.find_meta("ground_feature_size") = meta_ints("ground_feature_size", {10, 20});
  CHECK_HAS(rejected(f), "ground_feature_size");
}

TEST_CASE("weights: get checks the shape and WeightFile moves", "[weights]") {
  ScopedFile file("get.ccvpe");
  zero_file(Family::Kitti).write(file.path);
  WeightFile w = load_model_file(file.path).weights;
  CHECK(w.has("conv1.2.bias"));
  CHECK_FALSE(w.has("grd_efficientnet._fc.weight"));
  CHECK(w.dtype_of("conv1.2.bias") == DType::Float32);
  try {
    w.get("deconv6.weight", {1281, 1024, 2, 2});
    FAIL("no error");
  } catch (const Error& e) {
    const std::string msg = e.what();
    CHECK(msg.rfind(file.path, 0) == 0);
    CHECK_HAS(msg, "'deconv6.weight'");
    CHECK_HAS(msg, "[2049, 1024, 2, 2]");
    CHECK_HAS(msg, "[1281, 1024, 2, 2]");
  }
  CHECK_THROWS_WITH(w.get("nope.weight", {1}), Catch::Contains("nope.weight") && Catch::StartsWith(file.path));
  CHECK_THROWS_WITH(w.shape_of("nope.weight"), Catch::Contains("nope.weight"));
  const float* before = w.get("conv1.2.bias", {1});
  WeightFile moved(std::move(w));
  CHECK(moved.get("conv1.2.bias", {1}) == before);
  CHECK(*before == 0.0f);
  WeightFile other = WeightFile::load(file.path);
  other = std::move(moved);
  CHECK(other.get("conv1.2.bias", {1}) == before);
  CHECK(load_model_file(file.path).config.family == Family::Kitti);
}

// ============================================================ round trips

// Pattern values for a whole tensor set without 230 MB of them: one buffer
// as long as the largest tensor (plus a shift per tensor), tensor t reading
// from its own offset in it.
struct PatternSet {
  std::vector<std::pair<std::string, Shape>> tensors;
  std::vector<float> buffer;
  std::vector<size_t> start;
  explicit PatternSet(Family family) : tensors(expected_tensors(family)) {
    uint64_t largest = 0;
    for (const auto& t : tensors) largest = std::max(largest, elements(t.second));
    buffer.resize(static_cast<size_t>(largest) + 67 * tensors.size());
    for (size_t i = 0; i < buffer.size(); ++i) buffer[i] = pattern(0, i);
    for (size_t t = 0; t < tensors.size(); ++t) start.push_back(67 * t);
  }
  const float* data(size_t t) const { return buffer.data() + start[t]; }
};

TEST_CASE("weights: float32 round trip through write_weight_file", "[weights]") {
  const Family family = Family::Vigor;
  ModelConfig cfg = default_config(family);
  cfg.converter = "test 1";
  cfg.source = "seeded-vigor.pt";
  cfg.metres_per_pixel = 0.118141 * 640.0 / 512.0;
  cfg.normalize_mean = {0.5f, 0.25f, 0.125f};
  const PatternSet values(family);
  std::vector<TensorToWrite> out;
  for (size_t t = 0; t < values.tensors.size(); ++t)
    out.push_back({values.tensors[t].first, values.tensors[t].second, values.data(t), false});
  ScopedFile file("roundtrip-f32.ccvpe");
  write_model_file(file.path, cfg, out);
  const ModelFile m = load_model_file(file.path);
  const WeightFile& w = m.weights;
  check_config_equal(m.config, cfg);
  CHECK(w.owned_bytes() == 0);  // float32 is read in place from the mapping
  REQUIRE(w.names().size() == values.tensors.size());
  const std::vector<std::string> names = w.names();
  size_t wrong = 0, misaligned = 0;
  for (size_t t = 0; t < values.tensors.size(); ++t) {
    const auto& [name, shape] = values.tensors[t];
    CHECK(names[t] == name);
    const float* p = w.get(name, shape);
    misaligned += reinterpret_cast<uintptr_t>(p) % 64 != 0;
    wrong += std::memcmp(p, values.data(t), static_cast<size_t>(elements(shape)) * 4) != 0;
  }
  CHECK(misaligned == 0);
  CHECK(wrong == 0);
}

TEST_CASE("weights: float16 round trip through write_weight_file", "[weights]") {
  const Family family = Family::Oxford;
  const ModelConfig cfg = default_config(family);
  const PatternSet values(family);
  std::vector<float> halved(values.buffer.size());
  size_t subnormals = 0;
  for (size_t i = 0; i < halved.size(); ++i) {
    halved[i] = half_to_float(float_to_half(values.buffer[i]));
    subnormals += halved[i] != 0 && std::fabs(halved[i]) < 6.103515625e-05f;  // 2^-14
  }
  CHECK(subnormals > 0);
  std::vector<TensorToWrite> out;
  size_t owned = 0;
  for (size_t t = 0; t < values.tensors.size(); ++t) {
    const bool half = t != 3;  // one float32 tensor among the float16 ones
    out.push_back({values.tensors[t].first, values.tensors[t].second, values.data(t), half});
    if (half) owned += (static_cast<size_t>(elements(values.tensors[t].second)) * 4 + 63) / 64 * 64;
  }
  ScopedFile file("roundtrip-f16.ccvpe");
  write_model_file(file.path, cfg, out);
  CHECK(fs::file_size(file.path) < owned / 2 + 200000);
  const ModelFile m = load_model_file(file.path);
  const WeightFile& w = m.weights;
  check_config_equal(m.config, cfg);
  CHECK(w.owned_bytes() == owned);
  CHECK(w.dtype_of(values.tensors[0].first) == DType::Float16);
  CHECK(w.dtype_of(values.tensors[3].first) == DType::Float32);
  size_t wrong = 0, misaligned = 0;
  for (size_t t = 0; t < values.tensors.size(); ++t) {
    const auto& [name, shape] = values.tensors[t];
    const float* p = w.get(name, shape);
    misaligned += reinterpret_cast<uintptr_t>(p) % 64 != 0;
    const float* want = t == 3 ? values.data(t) : halved.data() + values.start[t];
    wrong += std::memcmp(p, want, static_cast<size_t>(elements(shape)) * 4) != 0;
  }
  CHECK(misaligned == 0);
  CHECK(wrong == 0);
}

TEST_CASE("weights: write_weight_file output equals the independent serializer's", "[weights]") {
  // A part of the KITTI set (the layout is not the loader's business here),
  // float32 and float16 mixed, pattern values: the files must be identical.
  ModelConfig cfg = default_config(Family::Kitti);
  cfg.source = "kitti.pt";
  const auto all = expected_tensors(Family::Kitti);
  RawFile raw;
  raw.meta = raw_metadata(cfg);
  std::vector<std::vector<float>> values;
  std::vector<TensorToWrite> out;
  uint64_t at = 0;
  for (size_t t = 0; t < 120; ++t) {
    const auto& [name, shape] = all[t * 5];
    const uint64_t n = elements(shape);
    const bool half = t % 3 == 1;
    values.emplace_back(static_cast<size_t>(n));
    for (uint64_t i = 0; i < n; ++i) values.back()[i] = pattern(t, i);
    out.push_back({name, shape, values.back().data(), half});
    RawTensor rt{name, half ? 1u : 0u, {}, (at + 63) / 64 * 64, n * (half ? 2 : 4)};
    for (int64_t d : shape) rt.dims.push_back(static_cast<uint64_t>(d));
    Bytes blob;
    for (float v : values.back()) {
      uint32_t u;
      std::memcpy(&u, &v, 4);
      if (half) u = float_to_half(v);
      for (int k = 0; k < (half ? 2 : 4); ++k) blob.push_back(static_cast<unsigned char>(u >> (8 * k)));
    }
    raw.patches[rt.offset] = blob;
    at = rt.offset + rt.nbytes;
    raw.tensors.push_back(rt);
  }
  raw.data_bytes = at;
  ScopedFile a("writer.ccvpe"), b("raw.ccvpe");
  write_model_file(a.path, cfg, out);
  raw.write(b.path);
  auto slurp = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::vector<char>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  };
  const std::vector<char> fa = slurp(a.path), fb = slurp(b.path);
  REQUIRE(fa.size() == fb.size());
  CHECK(fa.size() > 100000);
  size_t first_difference = fa.size();
  for (size_t i = 0; i < fa.size() && first_difference == fa.size(); ++i)
    if (fa[i] != fb[i]) first_difference = i;
  CHECK(first_difference == fa.size());
  // The partial set is refused by name.
  CHECK_HAS(load_error(a.path), "missing");
}

// ============================================================ refusals: framing

TEST_CASE("weights: rejects a bad magic", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.magic = "CCVPEWTX";
  CHECK_HAS(rejected(f), "magic");
}

TEST_CASE("weights: rejects a future version", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.version = 2;
  CHECK_HAS(rejected(f), "version 2");
}

TEST_CASE("weights: rejects nonzero flags", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.flags = 4;
  CHECK_HAS(rejected(f), "flags");
}

TEST_CASE("weights: rejects a truncated fixed header", "[weights]") {
  ScopedFile file("short.ccvpe");
  zero_file(Family::Vigor).write(file.path);
  fs::resize_file(file.path, 40);
  CHECK_HAS(load_error(file.path), "truncated fixed header");
  fs::resize_file(file.path, 0);
  CHECK_HAS(load_error(file.path), "truncated fixed header");
}

TEST_CASE("weights: rejects truncated metadata", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.tensor_count = 0;
  f.data_offset = 320;  // cuts the metadata entries short
  f.data_bytes = 0;
  f.tensors.clear();
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "truncated metadata");
}

TEST_CASE("weights: rejects counts the header bytes cannot hold or over the limits", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.tensor_count = 4096;
  CHECK_HAS(rejected(f), "tensor_count 4096");
  f.tensor_count = 4097;
  CHECK_HAS(rejected(f), "tensor_count 4097 exceeds");
  f.tensor_count.reset();
  f.metadata_count = 257;
  CHECK_HAS(rejected(f), "metadata_count 257 exceeds");
  f.metadata_count = 19;  // one entry more than there is: the table's first entry is read as metadata
  CHECK_HAS(rejected(f), "unknown metadata type 0");
}

TEST_CASE("weights: rejects a truncated data section and trailing bytes", "[weights]") {
  ScopedFile file("cut.ccvpe");
  zero_file(Family::Vigor).write(file.path);
  const auto size = fs::file_size(file.path);
  fs::resize_file(file.path, size - 1000);
  std::string msg = load_error(file.path);
  CHECK_HAS(msg, "truncated data section");
  CHECK_HAS(msg, "data_size");
  fs::resize_file(file.path, size + 64);
  CHECK_HAS(load_error(file.path), "trailing bytes");
}

TEST_CASE("weights: rejects a bad data_offset", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  const uint64_t doff = (56 + f.region().size() + 63) / 64 * 64;
  f.data_offset = doff + 8;
  CHECK_HAS(rejected(f), "data_offset");
  f.data_offset = doff + 64;  // aligned, but then data_size no longer reaches the end
  f.data_size = f.data_bytes + 64;
  CHECK_HAS(rejected(f), "data_size");
}

TEST_CASE("weights: rejects a header CRC mismatch", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.header_crc = crc_of([&] {
                   Bytes r = f.region();
                   r.resize((56 + r.size() + 63) / 64 * 64 - 56, 0);
                   return r;
                 }()) ^ 0x10u;
  CHECK_HAS(rejected(f), "header_crc32");
}

TEST_CASE("weights: rejects a data CRC mismatch", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.put_float("conv6.0.weight", 12345, 0.5f);
  f.data_crc_ignores_patches = true;  // a changed byte the CRC does not cover
  CHECK_HAS(rejected(f), "data_crc32");
}

// ============================================================ refusals: table

TEST_CASE("weights: rejects an offset out of range", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.find("conv1_ori.2.bias").offset = (f.data_bytes + 63) / 64 * 64 + 64;
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "'conv1_ori.2.bias'");
  CHECK_HAS(msg, "outside the data section");

  RawFile g = zero_file(Family::Vigor);
  g.find("sat_efficientnet._conv_stem.weight").offset = 0xffffffffffffffc0ull;  // offset + nbytes overflows
  CHECK_HAS(rejected(g), "'sat_efficientnet._conv_stem.weight'");
}

TEST_CASE("weights: rejects an unaligned offset", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.find("deconv3.bias").offset += 4;
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "'deconv3.bias'");
  CHECK_HAS(msg, "multiple of 64");
}

TEST_CASE("weights: rejects overlapping blobs", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  const size_t i = f.index_of("conv5.2.weight");
  f.tensors[i + 1].offset = f.tensors[i].offset + 64;  // conv5.2.bias inside conv5.2.weight
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "overlap");
  CHECK_HAS(msg, "'conv5.2.weight'");
  CHECK_HAS(msg, "'conv5.2.bias'");
}

TEST_CASE("weights: rejects a duplicate tensor", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.find("conv4.0.bias").name = "conv4.0.weight";
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "'conv4.0.weight' appears twice");
}

TEST_CASE("weights: rejects a bad nbytes or ndim or dimension", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.find("conv2.0.bias").nbytes += 4;
  std::string msg = rejected(f);
  CHECK_HAS(msg, "'conv2.0.bias'");
  CHECK_HAS(msg, "nbytes");

  f = zero_file(Family::Vigor);
  f.find("conv2.0.bias").dims = std::vector<uint64_t>(9, 1);
  msg = rejected(f);
  CHECK_HAS(msg, "'conv2.0.bias'");
  CHECK_HAS(msg, "ndim 9");

  f = zero_file(Family::Vigor);
  f.find("conv2.0.bias").dims = {40, 0};
  msg = rejected(f);
  CHECK_HAS(msg, "'conv2.0.bias'");
  CHECK_HAS(msg, "dimension 1 is 0");

  f = zero_file(Family::Vigor);  // product of dims overflows 64 bits
  f.find("conv2.0.bias").dims = {1ull << 40, 1ull << 40, 1ull << 40};
  msg = rejected(f);
  CHECK_HAS(msg, "'conv2.0.bias'");
  CHECK_HAS(msg, "more bytes than the data section");
}

TEST_CASE("weights: rejects an unknown dtype", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.find("conv3.2.bias").dtype = 7;
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "'conv3.2.bias'");
  CHECK_HAS(msg, "dtype 7");
}

TEST_CASE("weights: rejects over-long strings and a non-zero header tail", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.tensors.back().name = std::string(300, 'x');
  CHECK_HAS(rejected(f), "length 300 exceeds");

  f = zero_file(Family::Vigor);
  f.find_meta("source") = meta_str("source", std::string(5000, 's'));
  std::string msg = rejected(f);
  CHECK_HAS(msg, "'source'");
  CHECK_HAS(msg, "length 5000 exceeds");

  f = zero_file(Family::Vigor);
  f.header_tail = {0, 0, 7};
  CHECK_HAS(rejected(f), "non-zero byte");
}

TEST_CASE("weights: rejects non-zero bytes between blobs", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  const RawTensor& t = f.find("conv1.2.bias");  // 4 bytes, then padding up to 64
  f.patches[t.offset + 8] = {1};
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "non-zero padding");
  CHECK_HAS(msg, "'conv1.2.bias'");
}

// ============================================================ refusals: tensor set

TEST_CASE("weights: rejects a missing tensor", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.remove_tensor("conv6.2.bias");
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "missing");
  CHECK_HAS(msg, "'conv6.2.bias'");
}

TEST_CASE("weights: rejects an extra tensor", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.tensors.push_back({"grd_efficientnet._fc.bias", 0, {1000}, (f.data_bytes + 63) / 64 * 64, 4000});
  f.data_bytes = f.tensors.back().offset + 4000;
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "extra");
  CHECK_HAS(msg, "'grd_efficientnet._fc.bias'");
}

TEST_CASE("weights: rejects a wrong shape", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.find("deconv1.weight").dims = {16, 41, 2, 2};  // same byte count, transposed
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "mis-shaped");
  CHECK_HAS(msg, "'deconv1.weight' is [16, 41, 2, 2], expected [41, 16, 2, 2]");
}

TEST_CASE("weights: rejects the wrong family (kitti metadata on VIGOR tensors)", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.meta = raw_metadata(default_config(Family::Kitti));
  const std::string msg = rejected(f);
  CHECK_HAS(msg, "kitti");
  CHECK_HAS(msg, "'grd_feature_to_descriptor1.0.weight' is [64, 1280, 1, 1], expected [16, 1280, 1, 1]");
}

// ============================================================ refusals: metadata

TEST_CASE("weights: rejects a missing metadata key", "[weights]") {
  for (const char* key : {"family", "orientations", "roll_steps", "normalize_std", "source"}) {
    RawFile f = zero_file(Family::Vigor);
    f.remove_meta(key);
    const std::string msg = rejected(f);
    CHECK_HAS(msg, std::string("'") + key + "'");
    CHECK_HAS(msg, "missing");
  }
}

TEST_CASE("weights: rejects a wrong metadata type", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.find_meta("orientations") = meta_f64("orientations", 20.0);
  std::string msg = rejected(f);
  CHECK_HAS(msg, "'orientations' has type float64, expected int64");

  f = zero_file(Family::Vigor);
  f.find_meta("metres_per_pixel") = meta_f64s("metres_per_pixel", {0.14});
  msg = rejected(f);
  CHECK_HAS(msg, "'metres_per_pixel' has type float64[]");

  f = zero_file(Family::Vigor);
  f.find_meta("converter").type = 9;
  msg = rejected(f);
  CHECK_HAS(msg, "'converter'");
  CHECK_HAS(msg, "unknown metadata type 9");
}

TEST_CASE("weights: rejects duplicate metadata keys", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.meta.push_back(meta_int("orientations", 20));
  CHECK_HAS(rejected(f), "'orientations' appears twice");
}

TEST_CASE("weights: unknown metadata keys are ignored", "[weights]") {
  RawFile f = zero_file(Family::Oxford);
  f.meta.insert(f.meta.begin() + 3, meta_str("comment", "added by a later writer"));
  f.meta.push_back(meta_ints("future_numbers", {1, 2, 3}));
  ScopedFile file("extra-keys.ccvpe");
  f.write(file.path);
  CHECK(load_model_file(file.path).config.family == Family::Oxford);
}

TEST_CASE("weights: rejects metadata values that do not fit the family", "[weights]") {
  struct Case {
    Family family;
    RawMeta meta;
    const char* expect;
  };
  const std::vector<Case> cases = {
      {Family::Vigor, meta_str("family", "mars"), "'family'"},
      {Family::Vigor, meta_int("ground_height", 0), "'ground_height'"},
      {Family::Vigor, meta_int("ground_height", 256), "'ground_height'"},
      {Family::Kitti, meta_int("ground_width", 640), "'ground_width'"},
      {Family::Vigor, meta_int("aerial_size", 640), "'aerial_size'"},
      {Family::Kitti, meta_str("ground_padding", "circular"), "'ground_padding'"},
      {Family::Vigor, meta_str("ground_padding", "reflect"), "'ground_padding'"},
      {Family::Vigor, meta_int("orientations", 16), "'orientations'"},
      {Family::Kitti, meta_ints("roll_steps", {128, 64, 32, 16, 8, 4}), "'roll_steps'"},
      {Family::Vigor, meta_ints("roll_steps", {64, 32, 16, 8, 4}), "'roll_steps' has 5 values"},
      {Family::Oxford, meta_ints("descriptor_channels", {64, 32, 16, 8, 4, 2}), "'descriptor_channels'"},
      {Family::Kitti, meta_int("aerial_descriptor_length", 1280), "'aerial_descriptor_length'"},
      {Family::Oxford, meta_ints("ground_feature_size", {5, 8}), "'ground_feature_size'"},
      {Family::Oxford, meta_str("matching_window", "front"), "'matching_window'"},
      {Family::Vigor, meta_str("matching_window", "middle"), "'matching_window'"},
      {Family::Kitti, meta_str("angle_convention", "ccw_pano_centre"), "'angle_convention'"},
      {Family::Kitti, meta_int("orientation_channel_sign", 1), "'orientation_channel_sign'"},
      {Family::Vigor, meta_int("orientation_channel_sign", 2), "'orientation_channel_sign'"},
      {Family::Vigor, meta_f64s("normalize_std", {0.229, 0.0, 0.225}), "'normalize_std'"},
      {Family::Vigor, meta_f64s("normalize_mean", {0.485, 0.456}), "'normalize_mean'"},
      {Family::Vigor, meta_f64("metres_per_pixel", -1.0), "'metres_per_pixel'"},
      {Family::Vigor, meta_f64("metres_per_pixel", std::nan("")), "'metres_per_pixel'"},
  };
  for (const Case& c : cases) {
    INFO("family " << family_name(c.family) << ", " << c.meta.key);
    RawFile f = zero_file(c.family);
    f.find_meta(c.meta.key) = c.meta;
    CHECK_HAS(rejected(f), c.expect);
  }
}

// ============================================================ refusals: values

TEST_CASE("weights: rejects NaN and Inf in a tensor", "[weights]") {
  RawFile f = zero_file(Family::Vigor);
  f.put_float("sat_feature_to_descriptors.1.bias", 5, std::numeric_limits<float>::quiet_NaN());
  std::string msg = rejected(f);
  CHECK_HAS(msg, "'sat_feature_to_descriptors.1.bias'");
  CHECK_HAS(msg, "NaN");
  CHECK_HAS(msg, "element 5");

  // float16 file: Inf in a half tensor.
  RawFile h = zero_file(Family::Kitti, 1);
  h.patches[h.find("conv3.0.bias").offset + 2 * 7] = {0x00, 0x7c};  // +Inf, little-endian
  msg = rejected(h);
  CHECK_HAS(msg, "'conv3.0.bias'");
  CHECK_HAS(msg, "+Inf");
  CHECK_HAS(msg, "element 7");
}

// ============================================================ robustness

TEST_CASE("weights: truncations and random header corruption are refused cleanly", "[weights]") {
  // A small file (metadata plus three tensors): every variant must end in a
  // ccvpe::Error, never in a crash, another exception or a huge allocation.
  RawFile f;
  f.meta = raw_metadata(default_config(Family::Oxford));
  f.tensors = {{"conv1.2.bias", 0, {1}, 0, 4}, {"conv1.2.weight", 1, {1, 16, 3, 3}, 64, 288},
               {"deconv1.bias", 0, {16}, 384, 64}};
  f.data_bytes = 448;
  ScopedFile file("fuzz.ccvpe");
  f.write(file.path);
  std::vector<char> good;
  {
    std::ifstream in(file.path, std::ios::binary);
    good.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  CHECK_HAS(load_error(file.path), "missing");
  auto put = [&](const std::vector<char>& bytes) {
    std::ofstream out(file.path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  };
  auto refused = [&]() {
    try {
      load_model_file(file.path);
    } catch (const Error& e) {
      return std::string(e.what()).rfind(file.path + ": ", 0) == 0;
    }
    return false;
  };
  size_t bad = 0;
  for (size_t n = 0; n < good.size(); n += 7) {
    put(std::vector<char>(good.begin(), good.begin() + static_cast<long>(n)));
    bad += !refused();
  }
  CHECK(bad == 0);

  const uint64_t doff = rd_u64(good, 32);
  uint64_t state = 12345;
  auto next = [&] {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return state >> 33;
  };
  for (int iter = 0; iter < 3000; ++iter) {
    std::vector<char> v = good;
    const int edits = 1 + static_cast<int>(next() % 4);
    for (int e = 0; e < edits; ++e) {
      const size_t at = iter % 3 == 0 ? next() % 56 : 56 + next() % (doff - 56);
      v[at] = static_cast<char>(next() % 4 == 0 ? 0xff : next() & 0xff);
    }
    // Make the header CRC right so that the parser really reads the garbage.
    Bytes region(v.begin() + 56, v.begin() + static_cast<long>(doff));
    const uint32_t crc = crc_of(region);
    for (int k = 0; k < 4; ++k) v[48 + static_cast<size_t>(k)] = static_cast<char>(crc >> (8 * k));
    put(v);
    bad += !refused();
  }
  CHECK(bad == 0);
}

// char is unsigned on ARM Linux and signed on x86: strings with bytes >= 0x80
// in metadata keys, values and tensor names must load (or be refused) the same,
// and tensor data with high bytes must read back bit for bit.
TEST_CASE("weights: bytes >= 0x80 in metadata and names read the same on every host", "[weights][portable]") {
  const std::string source = "caf\xc3\xa9/\xff\x80.npz";
  RawFile f = zero_file(Family::Kitti);
  f.find_meta("source") = meta_str("source", source);
  f.meta.push_back(meta_str("\xe2\x82\xac-comment", "\xfe\xfd"));  // unknown key: ignored
  f.put_float("deconv1.bias", 3, -1.5f);                           // bytes 00 00 c0 bf
  f.put_float("deconv1.bias", 5, -0.0f);                           // bytes 00 00 00 80
  ScopedFile file("high-bytes.ccvpe");
  f.write(file.path);
  const ModelFile m = load_model_file(file.path);
  const WeightFile& w = m.weights;
  CHECK(m.config.source == source);
  CHECK(m.config.family == Family::Kitti);
  const float* p = w.get("deconv1.bias", {16});
  CHECK(p[3] == -1.5f);
  CHECK(std::signbit(p[5]));
  CHECK(p[4] == 0.0f);

  RawFile g = zero_file(Family::Kitti);
  g.tensors.back().name = "deconv1.b\xc3\xaf" "as";
  // Named with its bytes >= 0x80 escaped, as \xNN, whatever char's signedness.
  CHECK_HAS(rejected(g), "extra (not used by the model): 'deconv1.b\\xc3\\xafas'");
}
