// .npy reading and writing and .npz reading; see include/ccvpe/npy.hpp.
#include "ccvpe/npy.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <utility>

#include "byte_source.hpp"
#include "ccvpe/atomic_file.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/byte_order.hpp"
#include "zip.hpp"

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "ccvpe's .npy code assumes a little-endian host"
#endif

namespace ccvpe {
namespace {

constexpr int kMaxRank = 64;                     // numpy 2's NPY_MAXDIMS
constexpr uint32_t kMaxHeaderLength = 1u << 20;  // numpy itself caps at 10000 by default
constexpr const char kMagic[6] = {'\x93', 'N', 'U', 'M', 'P', 'Y'};

struct NpyHeader {
  NpyDtype dtype = NpyDtype::Float32;
  Shape shape;
  int64_t count = 1;      // product(shape)
  uint64_t nbytes = 0;    // count * itemsize
};

// A parser for the Python literal numpy writes:
//   {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }
class HeaderParser {
 public:
  HeaderParser(const std::string& text, const std::string& what) : s_(text), what_(what) {}

  void parse(std::string& descr, bool& fortran, Shape& shape) {
    bool have_descr = false, have_fortran = false, have_shape = false;
    skip_ws();
    expect('{');
    skip_ws();
    while (peek() != '}') {
      const std::string key = parse_string();
      skip_ws();
      expect(':');
      skip_ws();
      if (key == "descr") {
        if (have_descr) fail("duplicate key 'descr'");
        have_descr = true;
        if (peek() == '[') fail("structured dtypes are not supported (expected '<f4', float32)");
        if (peek() != '\'' && peek() != '"') fail("'descr' is not a string");
        descr = parse_string();
      } else if (key == "fortran_order") {
        if (have_fortran) fail("duplicate key 'fortran_order'");
        have_fortran = true;
        fortran = parse_bool();
      } else if (key == "shape") {
        if (have_shape) fail("duplicate key 'shape'");
        have_shape = true;
        shape = parse_shape();
      } else {
        fail("unexpected key '" + key + "'");
      }
      skip_ws();
      if (peek() == ',') {
        ++pos_;
        skip_ws();
      } else if (peek() != '}') {
        fail("expected ',' or '}'");
      }
    }
    ++pos_;  // '}'
    skip_ws();
    if (pos_ != s_.size()) fail("unexpected text after the header dictionary");
    if (!have_descr) fail("missing key 'descr'");
    if (!have_fortran) fail("missing key 'fortran_order'");
    if (!have_shape) fail("missing key 'shape'");
  }

 private:
  [[noreturn]] void fail(const std::string& why) const {
    throw Error(what_ + ": invalid .npy header: " + why + " (at character " + std::to_string(pos_) + ")");
  }
  char peek() const {
    if (pos_ >= s_.size()) fail("unexpected end of header");
    return s_[pos_];
  }
  void skip_ws() {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\t' || s_[pos_] == '\n' || s_[pos_] == '\r'))
      ++pos_;
  }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++pos_;
  }
  std::string parse_string() {
    const char q = peek();
    if (q != '\'' && q != '"') fail("expected a quoted string");
    ++pos_;
    std::string out;
    while (peek() != q) {
      if (peek() == '\\') fail("escape sequences are not supported");
      out += s_[pos_++];
    }
    ++pos_;
    return out;
  }
  bool parse_bool() {
    if (s_.compare(pos_, 4, "True") == 0) {
      pos_ += 4;
      return true;
    }
    if (s_.compare(pos_, 5, "False") == 0) {
      pos_ += 5;
      return false;
    }
    fail("'fortran_order' is not True or False");
  }
  int64_t parse_int() {
    if (peek() < '0' || peek() > '9') fail("shape entries must be non-negative integers");
    if (peek() == '0' && pos_ + 1 < s_.size() && s_[pos_ + 1] >= '0' && s_[pos_ + 1] <= '9')
      fail("malformed integer in shape");
    int64_t v = 0;
    while (pos_ < s_.size() && s_[pos_] >= '0' && s_[pos_] <= '9') {
      const int d = s_[pos_++] - '0';
      if (v > (std::numeric_limits<int64_t>::max() - d) / 10) fail("shape entry too large");
      v = v * 10 + d;
    }
    return v;
  }
  Shape parse_shape() {
    if (peek() != '(') fail("'shape' is not a tuple");
    ++pos_;
    skip_ws();
    Shape shape;
    bool trailing_comma = false;
    while (peek() != ')') {
      shape.push_back(parse_int());
      if (static_cast<int>(shape.size()) > kMaxRank) fail("more than 64 dimensions");
      skip_ws();
      trailing_comma = false;
      if (peek() == ',') {
        ++pos_;
        trailing_comma = true;
        skip_ws();
      } else if (peek() != ')') {
        fail("expected ',' or ')' in shape");
      }
    }
    ++pos_;
    if (shape.size() == 1 && !trailing_comma) fail("'shape' (n) is not a tuple; a 1-d shape is written (n,)");
    return shape;
  }

  const std::string& s_;
  const std::string& what_;
  std::size_t pos_ = 0;
};

NpyDtype dtype_from_descr(const std::string& descr, bool allow_int64, const std::string& what) {
  if (descr == "<f4") return NpyDtype::Float32;
  if (allow_int64 && descr == "<i8") return NpyDtype::Int64;
  const std::string expected = allow_int64 ? "'<f4' (float32) or '<i8' (int64)" : "'<f4' (little-endian float32)";
  if (!descr.empty() && descr[0] == '>')
    throw Error(what + ": dtype '" + descr + "' is big-endian; only " + expected + " is supported");
  throw Error(what + ": dtype '" + descr + "' is not supported; expected " + expected);
}

NpyHeader read_npy_header(ByteSource& src, bool allow_int64, const std::string& what) {
  unsigned char pre[8];
  if (src.remaining() < 10) throw Error(what + ": not a .npy file (too short for the header)");
  src.read(pre, 8);
  if (std::memcmp(pre, kMagic, 6) != 0) throw Error(what + ": not a .npy file (bad magic)");
  const int major = pre[6], minor = pre[7];
  if (!((major == 1 || major == 2 || major == 3) && minor == 0))
    throw Error(what + ": unsupported .npy format version " + std::to_string(major) + "." +
                std::to_string(minor) + " (1.0, 2.0 and 3.0 are)");
  uint32_t hlen = 0;
  if (major == 1) {
    unsigned char b[2];
    src.read(b, 2);
    hlen = load_le16(b);
  } else {
    unsigned char b[4];
    if (src.remaining() < 4) throw Error(what + ": truncated .npy header");
    src.read(b, 4);
    hlen = load_le32(b);
  }
  if (hlen > kMaxHeaderLength) throw Error(what + ": .npy header length " + std::to_string(hlen) + " is implausible");
  if (hlen > src.remaining())
    throw Error(what + ": truncated .npy header (" + std::to_string(hlen) + " bytes declared, " +
                std::to_string(src.remaining()) + " present)");
  std::string text(hlen, '\0');
  src.read(&text[0], hlen);
  if (major < 3) {
    for (char c : text)
      if (static_cast<unsigned char>(c) >= 0x80)
        throw Error(what + ": invalid .npy header: non-ASCII byte in a version " + std::to_string(major) + ".0 header");
  }
  std::string descr;
  bool fortran = false;
  NpyHeader h;
  HeaderParser(text, what).parse(descr, fortran, h.shape);
  h.dtype = dtype_from_descr(descr, allow_int64, what);
  if (fortran) throw Error(what + ": fortran_order is True; only C-order arrays are supported");
  const uint64_t itemsize = h.dtype == NpyDtype::Float32 ? 4 : 8;
  uint64_t count = 1;
  const uint64_t max_count = static_cast<uint64_t>(std::numeric_limits<int64_t>::max()) / 8;
  for (int64_t d : h.shape) {
    if (d != 0 && count > max_count / static_cast<uint64_t>(d))
      throw Error(what + ": shape " + shape_string(h.shape) + " has too many elements");
    count *= static_cast<uint64_t>(d);
  }
  h.count = static_cast<int64_t>(count);
  h.nbytes = count * itemsize;
  if (h.nbytes != src.remaining())
    throw Error(what + ": data is " + std::to_string(src.remaining()) + " bytes but shape " +
                shape_string(h.shape) + " of " + (h.dtype == NpyDtype::Float32 ? "float32" : "int64") +
                " needs " + std::to_string(h.nbytes) + " bytes" +
                (src.remaining() < h.nbytes ? " (truncated)" : " (trailing bytes)"));
  return h;
}

NpyArray read_npy_body(ByteSource& src, const NpyHeader& h, const std::string& what) {
  NpyArray a;
  a.shape = h.shape;
  a.stored_dtype = h.dtype;
  try {
    a.data.resize(static_cast<std::size_t>(h.count));
  } catch (const std::bad_alloc&) {
    throw Error(what + ": out of memory for " + std::to_string(h.nbytes) + " bytes of shape " + shape_string(h.shape));
  }
  if (h.dtype == NpyDtype::Float32) {
    src.read(a.data.data(), static_cast<std::size_t>(h.nbytes));
  } else {
    std::vector<int64_t> buf(std::min<int64_t>(h.count, 1 << 16));
    for (int64_t i = 0; i < h.count;) {
      const int64_t n = std::min<int64_t>(h.count - i, static_cast<int64_t>(buf.size()));
      src.read(buf.data(), static_cast<std::size_t>(n) * 8);
      for (int64_t j = 0; j < n; ++j) a.data[static_cast<std::size_t>(i + j)] = static_cast<float>(buf[j]);
      i += n;
    }
  }
  return a;
}

std::string shape_tuple(const Shape& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) {
    if (i) s += ", ";
    s += std::to_string(shape[i]);
  }
  if (shape.size() == 1) s += ",";
  return s + ")";
}

}  // namespace

uint64_t npy_element_count(const Shape& shape, const std::string& what) {
  if (static_cast<int>(shape.size()) > kMaxRank)
    throw Error(what + ": shape " + shape_string(shape) + " has more than 64 dimensions");
  uint64_t count = 1;
  const uint64_t max_count = static_cast<uint64_t>(std::numeric_limits<int64_t>::max()) / 8;
  for (int64_t d : shape) {
    if (d < 0) throw Error(what + ": shape " + shape_string(shape) + " has a negative dimension");
    if (d != 0 && count > max_count / static_cast<uint64_t>(d))
      throw Error(what + ": shape " + shape_string(shape) + " has too many elements");
    count *= static_cast<uint64_t>(d);
  }
  return count;
}

std::string npy_header(NpyDtype dtype, const Shape& shape) {
  std::string dict = std::string("{'descr': '") + (dtype == NpyDtype::Float32 ? "<f4" : "<i8") +
                     "', 'fortran_order': False, 'shape': " + shape_tuple(shape) + ", }";
  const std::size_t unpadded = 10 + dict.size() + 1;
  dict.append((64 - unpadded % 64) % 64, ' ');
  dict += '\n';
  std::string out(kMagic, 6);
  out += '\x01';
  out += '\x00';
  out += static_cast<char>(dict.size() & 0xFF);
  out += static_cast<char>((dict.size() >> 8) & 0xFF);
  return out + dict;
}


// ================================================================ .npy ===

NpyArray parse_npy(const void* bytes, std::size_t size, const std::string& what) {
  if (!bytes && size) throw Error(what + ": null data");
  MemorySource src(bytes, size, what);
  const NpyHeader h = read_npy_header(src, false, what);
  return read_npy_body(src, h, what);
}

NpyArray read_npy(const std::string& path) {
  FilePtr f = open_for_reading(path);
  const uint64_t size = file_size(f.get(), path);
  FileRangeSource src(f.get(), 0, size, path, false);
  const NpyHeader h = read_npy_header(src, false, path);
  return read_npy_body(src, h, path);
}

void write_npy(const std::string& path, const float* data, const Shape& shape) {
  const uint64_t count = npy_element_count(shape, path);
  if (count > 0 && !data) throw Error(path + ": write_npy given null data for shape " + shape_string(shape));
  const std::string header = npy_header(NpyDtype::Float32, shape);
  AtomicFile out(path);
  out.write(header);
  out.write(data, static_cast<std::size_t>(count * 4));
  out.commit();
}

// ================================================================ .npz ===

std::map<std::string, NpyArray> read_npz(const std::string& path) {
  const ZipArchive zip(path);
  std::map<std::string, NpyArray> out;
  for (const ZipMember& z : zip.members()) {
    const std::string what = path + ": member '" + z.name + "'";
    if (z.name.size() < 4 || z.name.compare(z.name.size() - 4, 4, ".npy") != 0)
      throw Error(what + " is not an .npy array");
    const std::string key = z.name.substr(0, z.name.size() - 4);
    if (out.count(key)) throw Error(what + " appears twice");
    NpyArray a;
    zip.read_member(z, what, [&](ByteSource& src) {
      const NpyHeader h = read_npy_header(src, true, what);
      a = read_npy_body(src, h, what);
    });
    out.emplace(key, std::move(a));
  }
  return out;
}

}  // namespace ccvpe
