// The ccvpe weight file, format version 1 (weights_format.md).
#include "ccvpe/weights.hpp"

#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <future>
#include <map>
#include <sstream>
#include <thread>
#include <unordered_map>

#if defined(__unix__) || defined(__APPLE__)
#define CCVPE_WEIGHTS_MMAP 1
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#else
#define CCVPE_WEIGHTS_MMAP 0
#include <fstream>
#endif

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "ccvpe weight files are little-endian and float32 blobs are used in place: little-endian hosts only"
#endif

namespace ccvpe {

namespace {

constexpr char kMagic[8] = {'C', 'C', 'V', 'P', 'E', 'W', 'T', 'S'};
constexpr uint32_t kVersion = 1;
constexpr uint64_t kFixedHeader = 56;
constexpr uint64_t kMaxMetadata = 256;
constexpr uint64_t kMaxTensors = 4096;
constexpr uint64_t kAlign = 64;
constexpr uint32_t kMaxKey = 256;      // keys and tensor names
constexpr uint32_t kMaxString = 4096;  // string values
constexpr uint64_t kMaxArray = 64;
constexpr uint32_t kMaxNdim = 8;
// Smallest possible records, for checking counts against the bytes there.
constexpr uint64_t kMinMetaEntry = 4 + 4 + 4;         // empty key, string, empty value
constexpr uint64_t kMinTensorEntry = 4 + 4 + 4 + 8 + 8;  // empty name, ndim 0

enum MetaType : uint32_t { kInt64 = 1, kFloat64 = 2, kString = 3, kInt64Array = 4, kFloat64Array = 5 };

const char* meta_type_name(uint32_t t) {
  switch (t) {
    case kInt64: return "int64";
    case kFloat64: return "float64";
    case kString: return "string";
    case kInt64Array: return "int64[]";
    case kFloat64Array: return "float64[]";
    default: return "unknown";
  }
}

// ---------------------------------------------------------------- families

struct FamilyNumbers {
  int ground_height, ground_width;
  int feature_height, feature_width;
  std::array<int, 6> channels;
  int descriptor_length;  // D
  int orientations;       // R
  std::array<int, 6> roll_steps;
  MatchingWindow window;
  AngleConvention angle;
  int channel_sign;
  double metres_per_pixel;
  // Localization decoder widths: conv6, deconv5, conv5, deconv4, conv4,
  // deconv3, conv3, deconv2, conv2.
  std::array<int, 9> decoder;
};

const FamilyNumbers& numbers(Family f) {
  static const FamilyNumbers vigor{320, 640, 10, 20, {64, 32, 16, 8, 4, 2}, 1280, 20,
                                   {64, 32, 16, 8, 4, 2}, MatchingWindow::Front,
                                   AngleConvention::CcwPanoCentre, +1, 0.113248 * 640.0 / 512.0,
                                   {640, 320, 320, 160, 160, 80, 80, 40, 40}};
  static const FamilyNumbers kitti{256, 1024, 8, 32, {16, 8, 4, 2, 1, 1}, 2048, 16,
                                   {128, 64, 32, 16, 8, 8}, MatchingWindow::Front,
                                   AngleConvention::CwCamera, -1,
                                   156543.03392 * std::cos(49.015 * 3.14159265358979323846 / 180.0) / 262144.0 / 2.0,
                                   {512, 256, 256, 128, 128, 64, 128, 32, 32}};
  static const FamilyNumbers oxford{154, 231, 4, 7, {32, 16, 8, 4, 2, 1}, 1280, 20,
                                    {64, 32, 16, 8, 4, 2}, MatchingWindow::Centre,
                                    AngleConvention::CwCamera, +1, 0.092404 * 800.0 / 512.0,
                                    {640, 320, 320, 160, 160, 80, 80, 40, 40}};
  switch (f) {
    case Family::Vigor: return vigor;
    case Family::Kitti: return kitti;
    case Family::Oxford: return oxford;
  }
  throw Error("unknown ccvpe::Family value");
}

// The encoder's five stride-2 stages with the static-same padding of spec
// section 2 all give floor(n / 2).
int feature_size(int n) {
  for (int i = 0; i < 5; ++i) n /= 2;
  return n;
}

template <class A>
std::string list_string(const A& a) {
  std::ostringstream s;
  s << '[';
  bool first = true;
  for (const auto& v : a) {
    s << (first ? "" : ", ") << v;
    first = false;
  }
  s << ']';
  return s.str();
}

std::string hex32(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "0x%08x", v);
  return buf;
}

std::string quoted(const std::string& s) {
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

uint32_t crc32_of(const unsigned char* p, uint64_t n) {
  uLong crc = crc32(0L, Z_NULL, 0);
  while (n > 0) {
    const uInt chunk = static_cast<uInt>(std::min<uint64_t>(n, 1u << 30));
    crc = crc32(crc, p, chunk);
    p += chunk;
    n -= chunk;
  }
  return static_cast<uint32_t>(crc);
}

// The same CRC over up to 4 parts on their own threads, joined with
// crc32_combine: checking a 250 MB file is most of opening it.
uint32_t crc32_parallel(const unsigned char* p, uint64_t n) {
  const uint64_t parts = std::min<uint64_t>({4, std::max(1u, std::thread::hardware_concurrency()), n / (16u << 20) + 1});
  if (parts <= 1) return crc32_of(p, n);
  const uint64_t step = n / parts, last = n - (parts - 1) * step;  // the last part takes the remainder
  std::vector<std::future<uint32_t>> crcs;
  for (uint64_t i = 1; i < parts; ++i)
    crcs.push_back(std::async(std::launch::async, crc32_of, p + i * step, i + 1 == parts ? last : step));
  uLong crc = crc32_of(p, step);
  for (uint64_t i = 1; i < parts; ++i)
    crc = crc32_combine(crc, crcs[i - 1].get(), static_cast<z_off_t>(i + 1 == parts ? last : step));
  return static_cast<uint32_t>(crc);
}

uint32_t rd32(const unsigned char* p) {
  return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24;
}
uint64_t rd64(const unsigned char* p) { return uint64_t(rd32(p)) | uint64_t(rd32(p + 4)) << 32; }

// Bounds-checked little-endian reader over [pos, end) of the header region.
class Reader {
 public:
  Reader(const std::string& path, const unsigned char* base, uint64_t pos, uint64_t end)
      : path_(path), base_(base), pos_(pos), end_(end) {}
  uint64_t pos() const { return pos_; }
  uint64_t left() const { return end_ - pos_; }

  const unsigned char* take(uint64_t n, const std::string& what) {
    if (n > left()) {
      throw Error(path_ + ": truncated " + what + ": needs " + std::to_string(n) + " bytes at offset " +
                  std::to_string(pos_) + ", only " + std::to_string(left()) +
                  " left before data_offset " + std::to_string(end_));
    }
    const unsigned char* p = base_ + pos_;
    pos_ += n;
    return p;
  }
  uint32_t u32(const std::string& what) { return rd32(take(4, what)); }
  uint64_t u64(const std::string& what) { return rd64(take(8, what)); }
  int64_t i64(const std::string& what) {
    const uint64_t v = u64(what);
    int64_t r;
    std::memcpy(&r, &v, 8);
    return r;
  }
  double f64(const std::string& what) {
    const uint64_t v = u64(what);
    double r;
    std::memcpy(&r, &v, 8);
    return r;
  }
  std::string str(uint32_t max_len, const std::string& what) {
    const uint32_t n = u32(what + " length");
    if (n > max_len) {
      throw Error(path_ + ": " + what + " length " + std::to_string(n) + " exceeds the limit of " +
                  std::to_string(max_len) + " bytes (offset " + std::to_string(pos_ - 4) + ")");
    }
    const unsigned char* p = take(n, what);
    return std::string(reinterpret_cast<const char*>(p), n);
  }

 private:
  const std::string& path_;
  const unsigned char* base_;
  uint64_t pos_, end_;
};

struct MetaValue {
  uint32_t type = 0;
  int64_t i = 0;
  double f = 0;
  std::string s;
  std::vector<int64_t> ia;
  std::vector<double> fa;
};

struct Entry {
  std::string name;
  DType dtype = DType::Float32;
  Shape shape;
  uint64_t elements = 0;
  uint64_t offset = 0;  // from data_offset
  uint64_t nbytes = 0;
  const float* data = nullptr;
};

// Byte source: the read-only mapping (or, without POSIX, an owned copy).
class Mapping {
 public:
  Mapping() = default;
  Mapping(const Mapping&) = delete;
  Mapping& operator=(const Mapping&) = delete;
  ~Mapping() {
#if CCVPE_WEIGHTS_MMAP
    if (addr_ != nullptr) munmap(addr_, size_);
#endif
  }
  const unsigned char* data() const { return static_cast<const unsigned char*>(addr_); }
  uint64_t size() const { return size_; }

  // Drops this process's resident pages of the mapping; reads fault them
  // back in from the page cache (the mapping is read-only, so nothing is lost).
  void release_resident() const {
#if CCVPE_WEIGHTS_MMAP
    if (addr_ != nullptr) madvise(addr_, static_cast<size_t>(size_), MADV_DONTNEED);
#endif
  }

  // Opens `path`; if it has fewer than `min_size` bytes, returns with size()
  // set and no mapping, so the caller can report the truncation.
  void open(const std::string& path, uint64_t min_size) {
#if CCVPE_WEIGHTS_MMAP
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw Error(path + ": cannot open: " + std::strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0) {
      const int e = errno;
      ::close(fd);
      throw Error(path + ": cannot stat: " + std::strerror(e));
    }
    if (!S_ISREG(st.st_mode)) {
      ::close(fd);
      throw Error(path + ": not a regular file");
    }
    size_ = static_cast<uint64_t>(st.st_size);
    if (size_ < min_size) {
      ::close(fd);
      return;
    }
    if (size_ > static_cast<uint64_t>(std::numeric_limits<size_t>::max())) {
      ::close(fd);
      throw Error(path + ": file too large to map");
    }
    void* p = mmap(nullptr, static_cast<size_t>(size_), PROT_READ, MAP_PRIVATE, fd, 0);
    const int e = errno;
    ::close(fd);
    if (p == MAP_FAILED) throw Error(path + ": cannot map: " + std::strerror(e));
    addr_ = p;
#else
    std::ifstream in(path, std::ios::binary | std::ios::ate);
    if (!in) throw Error(path + ": cannot open");
    size_ = static_cast<uint64_t>(in.tellg());
    if (size_ < min_size) return;
    owned_.reset(static_cast<unsigned char*>(std::aligned_alloc(64, (size_ + 63) / 64 * 64)));
    if (!owned_) throw Error(path + ": out of memory reading the file");
    in.seekg(0);
    if (!in.read(reinterpret_cast<char*>(owned_.get()), static_cast<std::streamsize>(size_)))
      throw Error(path + ": read error");
    addr_ = owned_.get();
#endif
  }

 private:
  void* addr_ = nullptr;
  uint64_t size_ = 0;
#if !CCVPE_WEIGHTS_MMAP
  struct FreeBytes {
    void operator()(unsigned char* p) const { std::free(p); }
  };
  std::unique_ptr<unsigned char, FreeBytes> owned_;
#endif
};

struct FreeFloats {
  void operator()(float* p) const { std::free(p); }
};

}  // namespace

// ---------------------------------------------------------------- names

const char* family_name(Family family) {
  switch (family) {
    case Family::Vigor: return "vigor";
    case Family::Kitti: return "kitti";
    case Family::Oxford: return "oxford";
  }
  return "unknown";
}

const char* window_name(MatchingWindow w) { return w == MatchingWindow::Front ? "front" : "centre"; }

const char* angle_convention_name(AngleConvention a) {
  return a == AngleConvention::CcwPanoCentre ? "ccw_pano_centre" : "cw_camera";
}

ModelConfig default_config(Family family) {
  const FamilyNumbers& n = numbers(family);
  ModelConfig c;
  c.family = family;
  c.family_name = family_name(family);
  c.ground_height = n.ground_height;
  c.ground_width = n.ground_width;
  c.aerial_size = 512;
  c.ground_circular = family == Family::Vigor;
  c.orientations = n.orientations;
  c.roll_steps = n.roll_steps;
  c.descriptor_channels = n.channels;
  c.aerial_descriptor_length = n.descriptor_length;
  c.ground_feature_height = n.feature_height;
  c.ground_feature_width = n.feature_width;
  c.window = n.window;
  c.angle_convention = n.angle;
  c.orientation_channel_sign = n.channel_sign;
  c.normalize_mean = {0.485f, 0.456f, 0.406f};
  c.normalize_std = {0.229f, 0.224f, 0.225f};
  c.metres_per_pixel = n.metres_per_pixel;
  c.converter = "ccvpe weights.cpp";
  return c;
}

// ---------------------------------------------------------------- tensor set

std::vector<std::pair<std::string, Shape>> expected_tensors(Family family) {
  const FamilyNumbers& n = numbers(family);
  std::vector<std::pair<std::string, Shape>> t;
  t.reserve(716);
  auto add = [&](const std::string& name, Shape s) { t.emplace_back(name, std::move(s)); };
  auto bn = [&](const std::string& p, int64_t c) {
    for (const char* f : {"weight", "bias", "running_mean", "running_var"}) add(p + "." + f, {c});
  };

  auto encoder = [&](const std::string& p) {
    add(p + "._conv_stem.weight", {32, 3, 3, 3});
    bn(p + "._bn0", 32);
    struct Stage { int repeats, kernel, stride, expand, in, out; };
    static const Stage stages[] = {{1, 3, 1, 1, 32, 16},  {2, 3, 2, 6, 16, 24},  {2, 5, 2, 6, 24, 40},
                                   {3, 3, 2, 6, 40, 80},  {3, 5, 1, 6, 80, 112}, {4, 5, 2, 6, 112, 192},
                                   {1, 3, 1, 6, 192, 320}};
    int block = 0;
    for (const Stage& st : stages) {
      for (int r = 0; r < st.repeats; ++r, ++block) {
        const int64_t in = r == 0 ? st.in : st.out;
        const int64_t c = in * st.expand;
        const int64_t squeezed = std::max<int64_t>(1, static_cast<int64_t>(static_cast<double>(in) * 0.25));
        const std::string b = p + "._blocks." + std::to_string(block);
        if (st.expand != 1) {
          add(b + "._expand_conv.weight", {c, in, 1, 1});
          bn(b + "._bn0", c);
        }
        add(b + "._depthwise_conv.weight", {c, 1, st.kernel, st.kernel});
        bn(b + "._bn1", c);
        add(b + "._se_reduce.weight", {squeezed, c, 1, 1});
        add(b + "._se_reduce.bias", {squeezed});
        add(b + "._se_expand.weight", {c, squeezed, 1, 1});
        add(b + "._se_expand.bias", {c});
        add(b + "._project_conv.weight", {st.out, c, 1, 1});
        bn(b + "._bn2", st.out);
      }
    }
    add(p + "._conv_head.weight", {1280, 320, 1, 1});
    bn(p + "._bn1", 1280);
  };

  auto conv = [&](const std::string& p, int64_t out, int64_t in, int64_t k) {
    add(p + ".weight", {out, in, k, k});
    add(p + ".bias", {out});
  };
  auto deconv = [&](const std::string& p, int64_t in, int64_t out) {
    add(p + ".weight", {in, out, 2, 2});
    add(p + ".bias", {out});
  };
  auto dconv = [&](const std::string& p, int64_t out, int64_t in) {
    conv(p + ".0", out, in, 3);
    conv(p + ".2", out, out, 3);
  };

  encoder("grd_efficientnet");
  for (int k = 1; k <= 6; ++k) {
    const std::string p = "grd_feature_to_descriptor" + std::to_string(k);
    conv(p + ".0", n.channels[static_cast<size_t>(k - 1)], 1280, 1);
    conv(p + ".2", 1, n.feature_height, 1);
  }
  encoder("sat_efficientnet");
  add("sat_feature_to_descriptors.1.weight", {n.descriptor_length, 5120});
  add("sat_feature_to_descriptors.1.bias", {n.descriptor_length});

  // Skip connections from the aerial encoder: blocks 15, 10, 4, 2, 0.
  const int64_t skip[5] = {320, 112, 40, 24, 16};
  const auto& w = n.decoder;  // c6, d5, c5, d4, c4, d3, c3, d2, c2
  const int64_t D = n.descriptor_length, R = n.orientations;
  deconv("deconv6", D + 1, 1024);
  dconv("conv6", w[0], 1024 + skip[0]);
  deconv("deconv5", w[0] + 1, w[1]);
  dconv("conv5", w[2], w[1] + skip[1]);
  deconv("deconv4", w[2] + 1, w[3]);
  dconv("conv4", w[4], w[3] + skip[2]);
  deconv("deconv3", w[4] + 1, w[5]);
  dconv("conv3", w[6], w[5] + skip[3]);
  deconv("deconv2", w[6] + 1, w[7]);
  dconv("conv2", w[8], w[7] + skip[4]);
  deconv("deconv1", w[8] + 1, 16);
  conv("conv1.0", 16, 16, 3);
  conv("conv1.2", 1, 16, 3);

  deconv("deconv6_ori", D + R, 1024);
  dconv("conv6_ori", w[0], 1024 + skip[0]);
  deconv("deconv5_ori", w[0], 256);
  dconv("conv5_ori", 256, 256 + skip[1]);
  deconv("deconv4_ori", 256, 128);
  dconv("conv4_ori", 128, 128 + skip[2]);
  deconv("deconv3_ori", 128, 64);
  dconv("conv3_ori", 64, 64 + skip[3]);
  deconv("deconv2_ori", 64, 32);
  dconv("conv2_ori", 32, 32 + skip[4]);
  deconv("deconv1_ori", 32, 16);
  conv("conv1_ori.0", 16, 16, 3);
  conv("conv1_ori.2", 2, 16, 3);
  return t;
}

// ---------------------------------------------------------------- float16

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1fu;
  uint32_t mant = h & 0x3ffu;
  uint32_t bits;
  if (exp == 0) {
    if (mant == 0) {
      bits = sign;  // +-0
    } else {        // subnormal: mant * 2^-24, renormalise
      int e = -14;
      while ((mant & 0x400u) == 0) {
        mant <<= 1;
        --e;
      }
      mant &= 0x3ffu;
      bits = sign | uint32_t(e + 127) << 23 | mant << 13;
    }
  } else if (exp == 31) {
    bits = sign | 0x7f800000u | mant << 13;  // Inf, or NaN with its payload
  } else {
    bits = sign | (exp - 15 + 127) << 23 | mant << 13;
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

uint16_t float_to_half(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  const uint16_t sign = static_cast<uint16_t>((x >> 16) & 0x8000u);
  const uint32_t exp = (x >> 23) & 0xffu;
  const uint32_t mant = x & 0x7fffffu;
  if (exp == 255) {
    if (mant == 0) return sign | 0x7c00u;
    return static_cast<uint16_t>(sign | 0x7e00u | (mant >> 13));  // quiet NaN, payload kept
  }
  if (exp == 0) return sign;  // float32 zero or subnormal (< 2^-126): rounds to +-0
  const int e = static_cast<int>(exp) - 127;
  if (e >= -14) {  // half normal range (or overflow)
    uint32_t he = static_cast<uint32_t>(e + 15);
    if (he >= 31) return sign | 0x7c00u;
    uint32_t hm = mant >> 13;
    const uint32_t rest = mant & 0x1fffu;
    if (rest > 0x1000u || (rest == 0x1000u && (hm & 1u))) {
      if (++hm == 0x400u) {
        hm = 0;
        if (++he >= 31) return sign | 0x7c00u;
      }
    }
    return static_cast<uint16_t>(sign | he << 10 | hm);
  }
  // half subnormal: value / 2^-24 = full * 2^(e + 1), full = 1.mant in 24 bits
  const uint32_t full = mant | 0x800000u;
  const int shift = -(e + 1);  // >= 14
  if (shift > 25) return sign;  // < 2^-25: rounds to 0
  uint32_t hm = full >> shift;
  const uint32_t rest = full & ((1u << shift) - 1u);
  const uint32_t halfway = 1u << (shift - 1);
  if (rest > halfway || (rest == halfway && (hm & 1u))) ++hm;
  return static_cast<uint16_t>(sign | hm);  // hm == 0x400 encodes the smallest normal
}

// ---------------------------------------------------------------- WeightFile

struct WeightFile::Impl {
  std::string path;
  ModelConfig config;
  Mapping map;
  std::vector<Entry> entries;
  std::unordered_map<std::string, size_t> index;
  std::unique_ptr<float, FreeFloats> owned;  // converted float16 tensors
  size_t owned_bytes = 0;

  [[noreturn]] void fail(const std::string& msg) const { throw Error(path + ": " + msg); }
  const Entry& entry(const std::string& name) const {
    auto it = index.find(name);
    if (it == index.end()) fail("no tensor " + quoted(name) + " in the file");
    return entries[it->second];
  }
  void parse_and_check();
  void validate_metadata(const std::map<std::string, MetaValue>& meta);
  void check_tensor_set();
  void load_values(const unsigned char* data);
};

namespace {

const MetaValue& require(const std::string& path, const std::map<std::string, MetaValue>& meta,
                         const std::string& key, uint32_t type) {
  auto it = meta.find(key);
  if (it == meta.end())
    throw Error(path + ": metadata " + quoted(key) + " is missing (required, type " + meta_type_name(type) + ")");
  if (it->second.type != type)
    throw Error(path + ": metadata " + quoted(key) + " has type " + meta_type_name(it->second.type) + ", expected " +
                meta_type_name(type));
  return it->second;
}

}  // namespace

void WeightFile::Impl::parse_and_check() {
  const unsigned char* base = map.data();
  const uint64_t file_size = map.size();

  // Fixed header.
  if (std::memcmp(base, kMagic, 8) != 0)
    fail("bad magic " + quoted(std::string(reinterpret_cast<const char*>(base), 8)) +
         ", expected 'CCVPEWTS' (not a ccvpe weight file)");
  const uint32_t version = rd32(base + 8);
  if (version != kVersion)
    fail("format version " + std::to_string(version) + " is not supported (this reader reads version " +
         std::to_string(kVersion) + ")");
  const uint32_t flags = rd32(base + 12);
  if (flags != 0) fail("flags = " + hex32(flags) + ", must be 0 (reserved)");
  const uint64_t metadata_count = rd64(base + 16);
  const uint64_t tensor_count = rd64(base + 24);
  const uint64_t data_offset = rd64(base + 32);
  const uint64_t data_size = rd64(base + 40);
  const uint32_t header_crc = rd32(base + 48);
  const uint32_t data_crc = rd32(base + 52);
  if (metadata_count > kMaxMetadata)
    fail("metadata_count " + std::to_string(metadata_count) + " exceeds the limit of " + std::to_string(kMaxMetadata));
  if (tensor_count > kMaxTensors)
    fail("tensor_count " + std::to_string(tensor_count) + " exceeds the limit of " + std::to_string(kMaxTensors));
  if (data_offset % kAlign != 0)
    fail("data_offset " + std::to_string(data_offset) + " is not a multiple of " + std::to_string(kAlign));
  if (data_offset < kFixedHeader) fail("data_offset " + std::to_string(data_offset) + " is inside the fixed header");
  if (data_offset > file_size)
    fail("truncated: data_offset " + std::to_string(data_offset) + " lies beyond the end of the file (" +
         std::to_string(file_size) + " bytes)");
  if (data_size != file_size - data_offset) {
    const bool short_file = data_size > file_size - data_offset;
    fail(std::string(short_file ? "truncated data section: data_size " : "trailing bytes after the data section: data_size ") +
         std::to_string(data_size) + " at data_offset " + std::to_string(data_offset) + " needs a file of " +
         (short_file ? "more than " + std::to_string(file_size) : std::to_string(data_offset + data_size)) +
         " bytes, the file has " + std::to_string(file_size));
  }
  const uint64_t region = data_offset - kFixedHeader;
  if (metadata_count * kMinMetaEntry + tensor_count * kMinTensorEntry > region)
    fail("truncated header: metadata_count " + std::to_string(metadata_count) + " and tensor_count " +
         std::to_string(tensor_count) + " need at least " +
         std::to_string(metadata_count * kMinMetaEntry + tensor_count * kMinTensorEntry) + " bytes, only " +
         std::to_string(region) + " lie before data_offset");
  const uint32_t hcrc = crc32_of(base + kFixedHeader, region);
  if (hcrc != header_crc)
    fail("header_crc32 mismatch: stored " + hex32(header_crc) + ", computed " + hex32(hcrc) +
         " over bytes [56, data_offset)");

  Reader rd(path, base, kFixedHeader, data_offset);

  // Metadata entries.
  std::map<std::string, MetaValue> meta;
  for (uint64_t i = 0; i < metadata_count; ++i) {
    const std::string where = "metadata entry " + std::to_string(i);
    std::string key = rd.str(kMaxKey, where + " key");
    const std::string what = "metadata " + quoted(key);
    MetaValue v;
    v.type = rd.u32(what + " type");
    switch (v.type) {
      case kInt64: v.i = rd.i64(what + " value"); break;
      case kFloat64: v.f = rd.f64(what + " value"); break;
      case kString: v.s = rd.str(kMaxString, what + " value"); break;
      case kInt64Array:
      case kFloat64Array: {
        const uint64_t count = rd.u64(what + " count");
        if (count > kMaxArray)
          fail(what + ": array count " + std::to_string(count) + " exceeds the limit of " + std::to_string(kMaxArray));
        if (count * 8 > rd.left()) rd.take(count * 8, what + " values");
        for (uint64_t k = 0; k < count; ++k) {
          if (v.type == kInt64Array) v.ia.push_back(rd.i64(what + " values"));
          else v.fa.push_back(rd.f64(what + " values"));
        }
        break;
      }
      default: fail(what + ": unknown metadata type " + std::to_string(v.type));
    }
    if (meta.count(key)) fail(what + " appears twice (keys are unique)");
    meta.emplace(std::move(key), std::move(v));
  }

  // Tensor table.
  entries.reserve(static_cast<size_t>(tensor_count));
  for (uint64_t i = 0; i < tensor_count; ++i) {
    Entry e;
    e.name = rd.str(kMaxKey, "tensor table entry " + std::to_string(i) + " name");
    const std::string what = "tensor " + quoted(e.name);
    const uint32_t dtype = rd.u32(what + " dtype");
    if (dtype != 0 && dtype != 1)
      fail(what + ": unknown dtype " + std::to_string(dtype) + " (0 = float32, 1 = float16)");
    e.dtype = static_cast<DType>(dtype);
    const uint64_t elem = dtype == 0 ? 4 : 2;
    const uint32_t ndim = rd.u32(what + " ndim");
    if (ndim > kMaxNdim) fail(what + ": ndim " + std::to_string(ndim) + " exceeds " + std::to_string(kMaxNdim));
    std::vector<uint64_t> dims(ndim);
    uint64_t product = 1;
    bool too_big = false;
    for (uint32_t d = 0; d < ndim; ++d) {
      dims[d] = rd.u64(what + " dims");
      if (dims[d] == 0) fail(what + ": dimension " + std::to_string(d) + " is 0 (dims must be >= 1)");
      // Each dim >= 1, so the product only grows: bound it by the data section.
      if (!too_big && dims[d] > (data_size / elem) / product) too_big = true;
      if (!too_big) product *= dims[d];
    }
    if (too_big)
      fail(what + ": shape " + list_string(dims) + " needs more bytes than the data section holds (data_size " +
           std::to_string(data_size) + ")");
    e.elements = product;
    for (uint64_t d : dims) e.shape.push_back(static_cast<int64_t>(d));
    e.offset = rd.u64(what + " offset");
    e.nbytes = rd.u64(what + " nbytes");
    if (e.offset % kAlign != 0)
      fail(what + ": offset " + std::to_string(e.offset) + " is not a multiple of " + std::to_string(kAlign));
    if (e.nbytes != product * elem)
      fail(what + ": nbytes " + std::to_string(e.nbytes) + ", but shape " + shape_string(e.shape) + " of " +
           (dtype == 0 ? "float32" : "float16") + " needs " + std::to_string(product * elem));
    if (e.offset > data_size || e.nbytes > data_size - e.offset)
      fail(what + ": blob at offset " + std::to_string(e.offset) + " (+" + std::to_string(e.nbytes) +
           " bytes) lies outside the data section (data_size " + std::to_string(data_size) + ")");
    auto [it, inserted] = index.emplace(e.name, entries.size());
    if (!inserted)
      fail(what + " appears twice in the tensor table (entries " + std::to_string(it->second) + " and " +
           std::to_string(i) + ")");
    entries.push_back(std::move(e));
  }
  for (uint64_t p = rd.pos(); p < data_offset; ++p)
    if (base[p] != 0)
      fail("non-zero byte at offset " + std::to_string(p) + " between the tensor table and data_offset " +
           std::to_string(data_offset));

  // Blobs must not overlap.
  std::vector<size_t> order(entries.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return entries[a].offset != entries[b].offset ? entries[a].offset < entries[b].offset : a < b;
  });
  for (size_t k = 1; k < order.size(); ++k) {
    const Entry& a = entries[order[k - 1]];
    const Entry& b = entries[order[k]];
    if (a.offset + a.nbytes > b.offset)
      fail("tensors " + quoted(a.name) + " [" + std::to_string(a.offset) + ", " + std::to_string(a.offset + a.nbytes) +
           ") and " + quoted(b.name) + " [" + std::to_string(b.offset) + ", " + std::to_string(b.offset + b.nbytes) +
           ") overlap in the data section");
  }

  validate_metadata(meta);
  check_tensor_set();

  const unsigned char* data = base + data_offset;
  const uint32_t dcrc = crc32_parallel(data, data_size);
  if (dcrc != data_crc)
    fail("data_crc32 mismatch: stored " + hex32(data_crc) + ", computed " + hex32(dcrc) + " over the data section");

  // Bytes between (and around) blobs are zero.
  uint64_t at = 0;
  auto check_zero = [&](uint64_t from, uint64_t to, const std::string& after) {
    for (uint64_t p = from; p < to; ++p)
      if (data[p] != 0)
        fail("non-zero padding byte at data offset " + std::to_string(p) + " (" + after + ")");
  };
  std::string prev = "before the first tensor";
  for (size_t k : order) {
    check_zero(at, entries[k].offset, prev);
    at = entries[k].offset + entries[k].nbytes;
    prev = "after tensor " + quoted(entries[k].name);
  }
  check_zero(at, data_size, prev);

  load_values(data);
}

void WeightFile::Impl::validate_metadata(const std::map<std::string, MetaValue>& meta) {
  static const std::pair<const char*, uint32_t> required[] = {
      {"family", kString},
      {"ground_height", kInt64},
      {"ground_width", kInt64},
      {"aerial_size", kInt64},
      {"ground_padding", kString},
      {"orientations", kInt64},
      {"roll_steps", kInt64Array},
      {"descriptor_channels", kInt64Array},
      {"aerial_descriptor_length", kInt64},
      {"ground_feature_size", kInt64Array},
      {"matching_window", kString},
      {"angle_convention", kString},
      {"orientation_channel_sign", kInt64},
      {"normalize_mean", kFloat64Array},
      {"normalize_std", kFloat64Array},
      {"metres_per_pixel", kFloat64},
      {"converter", kString},
      {"source", kString},
  };
  for (const auto& [key, type] : required) require(path, meta, key, type);
  auto get = [&](const char* key) -> const MetaValue& { return meta.at(key); };
  auto bad = [&](const char* key, const std::string& msg) { fail("metadata " + quoted(key) + " " + msg); };

  ModelConfig& c = config;
  const std::string& fam = get("family").s;
  if (fam == "vigor") c.family = Family::Vigor;
  else if (fam == "kitti") c.family = Family::Kitti;
  else if (fam == "oxford") c.family = Family::Oxford;
  else bad("family", "is " + quoted(fam) + ", expected 'vigor', 'kitti' or 'oxford'");
  c.family_name = fam;
  const FamilyNumbers& n = numbers(c.family);
  const std::string model = std::string(c.family == Family::Oxford ? "an " : "a ") + fam + " model";

  auto positive_int = [&](const char* key) {
    const int64_t v = get(key).i;
    if (v <= 0 || v > (1 << 20)) bad(key, "is " + std::to_string(v) + ", expected a positive size");
    return static_cast<int>(v);
  };
  auto exact = [&](const char* key, int64_t v, int64_t want) {
    if (v != want) bad(key, "is " + std::to_string(v) + ", but " + model + " has " + std::to_string(want));
  };
  auto int_array = [&](const char* key, size_t len) {
    const std::vector<int64_t>& a = get(key).ia;
    if (a.size() != len)
      bad(key, "has " + std::to_string(a.size()) + " values, expected " + std::to_string(len));
    return a;
  };
  auto exact_array = [&](const char* key, const std::array<int, 6>& want, std::array<int, 6>& out) {
    const std::vector<int64_t> a = int_array(key, 6);
    for (size_t i = 0; i < 6; ++i)
      if (a[i] != want[i]) bad(key, "is " + list_string(a) + ", but " + model + " has " + list_string(want));
    for (size_t i = 0; i < 6; ++i) out[i] = static_cast<int>(a[i]);
  };

  c.ground_height = positive_int("ground_height");
  c.ground_width = positive_int("ground_width");
  c.aerial_size = positive_int("aerial_size");
  exact("aerial_size", c.aerial_size, 512);
  exact("ground_height", c.ground_height, n.ground_height);

  const std::string& padding = get("ground_padding").s;
  if (padding == "circular") c.ground_circular = true;
  else if (padding == "zero") c.ground_circular = false;
  else bad("ground_padding", "is " + quoted(padding) + ", expected 'circular' or 'zero'");
  if (c.ground_circular && c.family != Family::Vigor)
    bad("ground_padding", "is 'circular', allowed only for vigor (360 degree panoramas); " + model + " uses 'zero'");
  // The VIGOR model also serves a limited field of view (spec section 7): a
  // narrower ground input, with zero padding.
  if (c.family == Family::Vigor && !c.ground_circular) {
    if (c.ground_width < 32 || c.ground_width > n.ground_width)
      bad("ground_width", "is " + std::to_string(c.ground_width) + ", but a vigor model takes 32 .. " +
                              std::to_string(n.ground_width) + " columns (full panorama or a limited field of view)");
  } else if (c.ground_width != n.ground_width) {
    bad("ground_width", "is " + std::to_string(c.ground_width) + ", but " + model +
                            (c.ground_circular ? " with circular padding" : "") + " has " +
                            std::to_string(n.ground_width));
  }

  exact("orientations", get("orientations").i, n.orientations);
  c.orientations = n.orientations;
  exact_array("roll_steps", n.roll_steps, c.roll_steps);
  exact_array("descriptor_channels", n.channels, c.descriptor_channels);
  exact("aerial_descriptor_length", get("aerial_descriptor_length").i, n.descriptor_length);
  c.aerial_descriptor_length = n.descriptor_length;

  const std::vector<int64_t> gf = int_array("ground_feature_size", 2);
  const int64_t want_w = feature_size(c.ground_width);
  if (gf[0] != n.feature_height || gf[1] != want_w)
    bad("ground_feature_size", "is " + list_string(gf) + ", but " + model + " with a " +
                                   std::to_string(c.ground_height) + " x " + std::to_string(c.ground_width) +
                                   " ground input has [" + std::to_string(n.feature_height) + ", " +
                                   std::to_string(want_w) + "]");
  c.ground_feature_height = n.feature_height;
  c.ground_feature_width = static_cast<int>(want_w);

  const std::string& window = get("matching_window").s;
  if (window == "front") c.window = MatchingWindow::Front;
  else if (window == "centre") c.window = MatchingWindow::Centre;
  else bad("matching_window", "is " + quoted(window) + ", expected 'front' or 'centre'");
  if (c.window != n.window)
    bad("matching_window", "is " + quoted(window) + ", but " + model + " uses '" + window_name(n.window) + "'");

  const std::string& angle = get("angle_convention").s;
  if (angle == "ccw_pano_centre") c.angle_convention = AngleConvention::CcwPanoCentre;
  else if (angle == "cw_camera") c.angle_convention = AngleConvention::CwCamera;
  else bad("angle_convention", "is " + quoted(angle) + ", expected 'ccw_pano_centre' or 'cw_camera'");
  if (c.angle_convention != n.angle)
    bad("angle_convention",
        "is " + quoted(angle) + ", but " + model + " uses '" + angle_convention_name(n.angle) + "'");

  const int64_t sign = get("orientation_channel_sign").i;
  if (sign != 1 && sign != -1) bad("orientation_channel_sign", "is " + std::to_string(sign) + ", expected +1 or -1");
  exact("orientation_channel_sign", sign, n.channel_sign);
  c.orientation_channel_sign = static_cast<int>(sign);

  for (const bool is_std : {false, true}) {
    const char* key = is_std ? "normalize_std" : "normalize_mean";
    const std::vector<double>& a = get(key).fa;
    if (a.size() != 3) bad(key, "has " + std::to_string(a.size()) + " values, expected 3 (R, G, B)");
    std::array<float, 3>& out = is_std ? c.normalize_std : c.normalize_mean;
    for (size_t i = 0; i < 3; ++i) {
      if (!std::isfinite(a[i]) || (is_std && !(a[i] > 0)))
        bad(key, "is " + list_string(a) + ", expected finite values" + (is_std ? " > 0" : ""));
      out[i] = static_cast<float>(a[i]);
    }
  }
  c.metres_per_pixel = get("metres_per_pixel").f;
  if (!std::isfinite(c.metres_per_pixel) || !(c.metres_per_pixel > 0))
    bad("metres_per_pixel", "is " + std::to_string(c.metres_per_pixel) + ", expected a finite value > 0");
  c.converter = get("converter").s;
  c.source = get("source").s;
}

void WeightFile::Impl::check_tensor_set() {
  const auto expected = expected_tensors(config.family);
  std::vector<std::string> missing, misshaped, extra;
  std::unordered_map<std::string, const Shape*> want;
  want.reserve(expected.size());
  for (const auto& [name, shape] : expected) {
    want.emplace(name, &shape);
    auto it = index.find(name);
    if (it == index.end()) {
      missing.push_back(quoted(name));
    } else if (entries[it->second].shape != shape) {
      misshaped.push_back(quoted(name) + " is " + shape_string(entries[it->second].shape) + ", expected " +
                          shape_string(shape));
    }
  }
  for (const Entry& e : entries)
    if (!want.count(e.name)) extra.push_back(quoted(e.name));
  if (missing.empty() && misshaped.empty() && extra.empty()) return;

  auto part = [](const char* label, const std::vector<std::string>& items) {
    if (items.empty()) return std::string();
    std::string s = std::string("; ") + std::to_string(items.size()) + " " + label + ": ";
    const size_t show = std::min<size_t>(items.size(), 8);
    for (size_t i = 0; i < show; ++i) s += (i ? ", " : "") + items[i];
    if (items.size() > show) s += ", ... (" + std::to_string(items.size() - show) + " more)";
    return s;
  };
  fail("the tensors do not match the " + config.family_name + " model (family from the metadata)" +
       part("mis-shaped", misshaped) + part("missing", missing) + part("extra (not used by the model)", extra));
}

namespace {
// All 65536 conversions, made once by half_to_float: the loader's float16
// path is then one load per element.
const float* half_table() {
  static const std::vector<float> table = [] {
    std::vector<float> t(65536);
    for (uint32_t h = 0; h < 65536; ++h) t[h] = half_to_float(static_cast<uint16_t>(h));
    return t;
  }();
  return table.data();
}
}  // namespace

void WeightFile::Impl::load_values(const unsigned char* data) {
  size_t halves = 0;
  for (const Entry& e : entries)
    if (e.dtype == DType::Float16) halves += (static_cast<size_t>(e.elements) * 4 + kAlign - 1) / kAlign * kAlign;
  if (halves > 0) {
    owned.reset(static_cast<float*>(std::aligned_alloc(kAlign, halves)));
    if (!owned) fail("out of memory converting float16 tensors (" + std::to_string(halves) + " bytes)");
    owned_bytes = halves;
  }
  float* next = owned.get();
  for (Entry& e : entries) {
    const unsigned char* blob = data + e.offset;
    const size_t n = static_cast<size_t>(e.elements);
    size_t bad = n;
    if (e.dtype == DType::Float32) {
      // Exponent all ones: Inf or NaN. Scan by chunks, locate afterwards.
      const uint32_t* u = reinterpret_cast<const uint32_t*>(blob);
      uint32_t any = 0;
      for (size_t i = 0; i < n; ++i) any |= uint32_t((u[i] & 0x7f800000u) == 0x7f800000u);
      if (any)
        for (size_t i = 0; i < n && bad == n; ++i)
          if ((u[i] & 0x7f800000u) == 0x7f800000u) bad = i;
      e.data = reinterpret_cast<const float*>(blob);
    } else {
      const uint16_t* h = reinterpret_cast<const uint16_t*>(blob);
      const float* table = half_table();
      uint32_t any = 0;
      for (size_t i = 0; i < n; ++i) {
        any |= uint32_t((h[i] & 0x7c00u) == 0x7c00u);
        next[i] = table[h[i]];
      }
      if (any)
        for (size_t i = 0; i < n && bad == n; ++i)
          if ((h[i] & 0x7c00u) == 0x7c00u) bad = i;
      e.data = next;
      next += (n * 4 + kAlign - 1) / kAlign * kAlign / 4;
    }
    if (bad != n) {
      const float v = e.data[bad];
      fail("tensor " + quoted(e.name) + " holds a non-finite value (" + (std::isnan(v) ? "NaN" : v > 0 ? "+Inf" : "-Inf") +
           ") at element " + std::to_string(bad));
    }
  }
}

WeightFile::WeightFile(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
WeightFile::WeightFile(WeightFile&&) noexcept = default;
WeightFile& WeightFile::operator=(WeightFile&&) noexcept = default;
WeightFile::~WeightFile() = default;

WeightFile WeightFile::load(const std::string& path) {
  auto impl = std::make_unique<Impl>();
  impl->path = path;
  impl->map.open(path, kFixedHeader);
  if (impl->map.size() < kFixedHeader)
    throw Error(path + ": truncated fixed header: the file has " + std::to_string(impl->map.size()) +
                " bytes, the header alone needs 56");
  impl->parse_and_check();
  impl->map.release_resident();  // validation read every byte
  return WeightFile(std::move(impl));
}

const ModelConfig& WeightFile::config() const { return impl_->config; }
const std::string& WeightFile::path() const { return impl_->path; }
bool WeightFile::has(const std::string& name) const { return impl_->index.count(name) != 0; }
const Shape& WeightFile::shape_of(const std::string& name) const { return impl_->entry(name).shape; }
DType WeightFile::dtype_of(const std::string& name) const { return impl_->entry(name).dtype; }
std::size_t WeightFile::size() const { return impl_->entries.size(); }
std::size_t WeightFile::owned_bytes() const { return impl_->owned_bytes; }
void WeightFile::release_pages() const { impl_->map.release_resident(); }

const float* WeightFile::get(const std::string& name, const Shape& expected) const {
  const Entry& e = impl_->entry(name);
  if (e.shape != expected)
    impl_->fail("tensor " + quoted(name) + " has shape " + shape_string(e.shape) + ", the model expects " +
                shape_string(expected));
  return e.data;
}

std::vector<std::string> WeightFile::names() const {
  std::vector<std::string> out;
  out.reserve(impl_->entries.size());
  for (const Entry& e : impl_->entries) out.push_back(e.name);
  return out;
}

// ---------------------------------------------------------------- writer

namespace {

struct Bytes {
  std::vector<unsigned char> b;
  void u32(uint32_t v) {
    for (int i = 0; i < 4; ++i) b.push_back(static_cast<unsigned char>(v >> (8 * i)));
  }
  void u64(uint64_t v) {
    for (int i = 0; i < 8; ++i) b.push_back(static_cast<unsigned char>(v >> (8 * i)));
  }
  void i64(int64_t v) { u64(static_cast<uint64_t>(v)); }
  void f64(double v) {
    uint64_t u;
    std::memcpy(&u, &v, 8);
    u64(u);
  }
  void str(const std::string& s) {
    u32(static_cast<uint32_t>(s.size()));
    b.insert(b.end(), s.begin(), s.end());
  }
  void key(const std::string& k, uint32_t type) {
    str(k);
    u32(type);
  }
  void meta_int(const std::string& k, int64_t v) { key(k, kInt64), i64(v); }
  void meta_f64(const std::string& k, double v) { key(k, kFloat64), f64(v); }
  void meta_str(const std::string& k, const std::string& v) { key(k, kString), str(v); }
  template <class A>
  void meta_ints(const std::string& k, const A& a) {
    key(k, kInt64Array);
    u64(a.size());
    for (auto v : a) i64(v);
  }
  template <class A>
  void meta_f64s(const std::string& k, const A& a) {
    key(k, kFloat64Array);
    u64(a.size());
    for (auto v : a) f64(static_cast<double>(v));
  }
};

class Output {
 public:
  explicit Output(const std::string& path) : path_(path), f_(std::fopen(path.c_str(), "wb")) {
    if (!f_) throw Error(path + ": cannot create: " + std::strerror(errno));
    std::setvbuf(f_, nullptr, _IOFBF, 1 << 20);
  }
  ~Output() {
    if (f_) {
      std::fclose(f_);
      std::remove(path_.c_str());  // not finished: do not leave a partial file
    }
  }
  void write(const void* p, size_t n) {
    if (n && std::fwrite(p, 1, n, f_) != n) fail("write error");
  }
  void seek(long pos) {
    if (std::fseek(f_, pos, SEEK_SET) != 0) fail("seek error");
  }
  void close() {
    FILE* f = f_;
    f_ = nullptr;
    if (std::fclose(f) != 0) {
      std::remove(path_.c_str());
      throw Error(path_ + ": write error on close");
    }
  }

 private:
  [[noreturn]] void fail(const char* what) { throw Error(path_ + ": " + what + ": " + std::strerror(errno)); }
  std::string path_;
  FILE* f_;
};

}  // namespace

void write_weight_file(const std::string& path, const ModelConfig& cfg, const std::vector<TensorToWrite>& tensors) {
  if (tensors.size() > kMaxTensors)
    throw Error(path + ": " + std::to_string(tensors.size()) + " tensors exceed the limit of " +
                std::to_string(kMaxTensors));
  Bytes h;
  h.meta_str("family", cfg.family_name.empty() ? family_name(cfg.family) : cfg.family_name);
  h.meta_int("ground_height", cfg.ground_height);
  h.meta_int("ground_width", cfg.ground_width);
  h.meta_int("aerial_size", cfg.aerial_size);
  h.meta_str("ground_padding", cfg.ground_circular ? "circular" : "zero");
  h.meta_int("orientations", cfg.orientations);
  h.meta_ints("roll_steps", cfg.roll_steps);
  h.meta_ints("descriptor_channels", cfg.descriptor_channels);
  h.meta_int("aerial_descriptor_length", cfg.aerial_descriptor_length);
  h.meta_ints("ground_feature_size", std::array<int, 2>{cfg.ground_feature_height, cfg.ground_feature_width});
  h.meta_str("matching_window", window_name(cfg.window));
  h.meta_str("angle_convention", angle_convention_name(cfg.angle_convention));
  h.meta_int("orientation_channel_sign", cfg.orientation_channel_sign);
  h.meta_f64s("normalize_mean", cfg.normalize_mean);
  h.meta_f64s("normalize_std", cfg.normalize_std);
  h.meta_f64("metres_per_pixel", cfg.metres_per_pixel);
  h.meta_str("converter", cfg.converter);
  h.meta_str("source", cfg.source);
  const uint64_t metadata_count = 18;
  if (cfg.converter.size() > kMaxString || cfg.source.size() > kMaxString || cfg.family_name.size() > kMaxString)
    throw Error(path + ": metadata string longer than " + std::to_string(kMaxString) + " bytes");

  std::vector<uint64_t> offsets(tensors.size()), counts(tensors.size());
  std::unordered_map<std::string, size_t> seen;
  uint64_t end = 0;
  for (size_t i = 0; i < tensors.size(); ++i) {
    const TensorToWrite& t = tensors[i];
    const std::string what = path + ": tensor " + quoted(t.name);
    if (t.name.size() > kMaxKey) throw Error(what + ": name longer than 256 bytes");
    if (!seen.emplace(t.name, i).second) throw Error(what + " given twice");
    if (t.shape.size() > kMaxNdim) throw Error(what + ": more than 8 dimensions");
    if (t.data == nullptr) throw Error(what + ": no data");
    uint64_t n = 1;
    for (int64_t d : t.shape) {
      if (d < 1) throw Error(what + ": dimension < 1 in " + shape_string(t.shape));
      if (static_cast<uint64_t>(d) > (uint64_t(1) << 60) / n) throw Error(what + ": too large");
      n *= static_cast<uint64_t>(d);
    }
    counts[i] = n;
    end = (end + kAlign - 1) / kAlign * kAlign;
    offsets[i] = end;
    end += n * (t.as_f16 ? 2 : 4);
    h.str(t.name);
    h.u32(t.as_f16 ? 1 : 0);
    h.u32(static_cast<uint32_t>(t.shape.size()));
    for (int64_t d : t.shape) h.u64(static_cast<uint64_t>(d));
    h.u64(offsets[i]);
    h.u64(n * (t.as_f16 ? 2 : 4));
  }
  const uint64_t data_offset = (kFixedHeader + h.b.size() + kAlign - 1) / kAlign * kAlign;
  h.b.resize(static_cast<size_t>(data_offset - kFixedHeader), 0);
  const uint64_t data_size = end;

  Bytes fixed;
  fixed.b.insert(fixed.b.end(), kMagic, kMagic + 8);
  fixed.u32(kVersion);
  fixed.u32(0);
  fixed.u64(metadata_count);
  fixed.u64(tensors.size());
  fixed.u64(data_offset);
  fixed.u64(data_size);
  fixed.u32(crc32_of(h.b.data(), h.b.size()));
  fixed.u32(0);  // data_crc32, filled in at the end

  Output out(path);
  out.write(fixed.b.data(), fixed.b.size());
  out.write(h.b.data(), h.b.size());
  uLong dcrc = crc32(0L, Z_NULL, 0);
  auto emit = [&](const void* p, size_t n) {
    out.write(p, n);
    const unsigned char* c = static_cast<const unsigned char*>(p);
    while (n > 0) {
      const uInt chunk = static_cast<uInt>(std::min<size_t>(n, 1u << 30));
      dcrc = crc32(dcrc, c, chunk);
      c += chunk;
      n -= chunk;
    }
  };
  static const unsigned char zeros[kAlign] = {};
  uint64_t at = 0;
  std::vector<uint16_t> half;
  for (size_t i = 0; i < tensors.size(); ++i) {
    emit(zeros, static_cast<size_t>(offsets[i] - at));
    const TensorToWrite& t = tensors[i];
    if (!t.as_f16) {
      emit(t.data, static_cast<size_t>(counts[i] * 4));
    } else {
      const size_t chunk = 1 << 16;
      half.resize(chunk);
      for (uint64_t s = 0; s < counts[i]; s += chunk) {
        const size_t m = static_cast<size_t>(std::min<uint64_t>(chunk, counts[i] - s));
        for (size_t k = 0; k < m; ++k) half[k] = float_to_half(t.data[s + k]);
        emit(half.data(), m * 2);
      }
    }
    at = offsets[i] + counts[i] * (t.as_f16 ? 2 : 4);
  }
  Bytes crc;
  crc.u32(static_cast<uint32_t>(dcrc));
  out.seek(52);
  out.write(crc.b.data(), 4);
  out.close();
}

}  // namespace ccvpe
