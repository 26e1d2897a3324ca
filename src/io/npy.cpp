// .npy / .npz reading and writing; see include/ccvpe/npy.hpp.
#include "ccvpe/npy.hpp"

#include <sys/stat.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <set>
#include <utility>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/error.hpp"

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "ccvpe's .npy code assumes a little-endian host"
#endif

namespace ccvpe {
namespace {

constexpr int kMaxRank = 64;                           // numpy 2's NPY_MAXDIMS
constexpr uint32_t kMaxHeaderLength = 1u << 20;        // numpy itself caps at 10000 by default
constexpr uint64_t kZip32Limit = 0x7FFFFFFFull;        // as Python's zipfile (ZIP64_LIMIT)
constexpr uint64_t kZipCountLimit = 0xFFFFull;         // ZIP_FILECOUNT_LIMIT + 1
constexpr uint64_t kMaxDeflateRatio = 1032;            // deflate cannot compress better
constexpr const char kMagic[6] = {'\x93', 'N', 'U', 'M', 'P', 'Y'};

std::string errno_text() { return std::strerror(errno); }

// ---------------------------------------------------------------- files ---

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};
using FilePtr = std::unique_ptr<std::FILE, FileCloser>;

FilePtr open_for_reading(const std::string& path) {
  FilePtr f(std::fopen(path.c_str(), "rb"));
  if (!f) throw Error(path + ": cannot open for reading: " + errno_text());
  struct stat st{};
  if (fstat(fileno(f.get()), &st) == 0 && S_ISDIR(st.st_mode)) throw Error(path + ": is a directory");
  return f;
}

uint64_t file_size(std::FILE* f, const std::string& path) {
  if (fseeko(f, 0, SEEK_END) != 0) throw Error(path + ": cannot seek: " + errno_text());
  const off_t end = ftello(f);
  if (end < 0) throw Error(path + ": cannot tell size: " + errno_text());
  if (fseeko(f, 0, SEEK_SET) != 0) throw Error(path + ": cannot seek: " + errno_text());
  return static_cast<uint64_t>(end);
}

void read_at(std::FILE* f, uint64_t offset, void* dst, std::size_t n, const std::string& what) {
  if (offset > static_cast<uint64_t>(std::numeric_limits<off_t>::max()) ||
      fseeko(f, static_cast<off_t>(offset), SEEK_SET) != 0)
    throw Error(what + ": cannot seek to offset " + std::to_string(offset));
  if (n != 0 && std::fread(dst, 1, n, f) != n)
    throw Error(what + ": unexpected end of file or read error at offset " + std::to_string(offset));
}

// -------------------------------------------------------- byte sources ---

// Sequential reader of a known number of bytes (an .npy image).
class ByteSource {
 public:
  virtual ~ByteSource() = default;
  // Reads exactly n bytes or throws.
  virtual void read(void* dst, std::size_t n) = 0;
  virtual uint64_t remaining() const = 0;
};

class MemorySource : public ByteSource {
 public:
  MemorySource(const void* p, std::size_t n, std::string what)
      : p_(static_cast<const unsigned char*>(p)), n_(n), what_(std::move(what)) {}
  void read(void* dst, std::size_t n) override {
    if (n > n_ - pos_) throw Error(what_ + ": truncated (unexpected end of data)");
    if (n) std::memcpy(dst, p_ + pos_, n);
    pos_ += n;
  }
  uint64_t remaining() const override { return n_ - pos_; }

 private:
  const unsigned char* p_;
  std::size_t n_;
  std::size_t pos_ = 0;
  std::string what_;
};

// Bytes [offset, offset + size) of a file, optionally CRC-32'd as they pass.
class FileRangeSource : public ByteSource {
 public:
  FileRangeSource(std::FILE* f, uint64_t offset, uint64_t size, std::string what, bool with_crc)
      : f_(f), left_(size), what_(std::move(what)), with_crc_(with_crc) {
    if (offset > static_cast<uint64_t>(std::numeric_limits<off_t>::max()) ||
        fseeko(f_, static_cast<off_t>(offset), SEEK_SET) != 0)
      throw Error(what_ + ": cannot seek to offset " + std::to_string(offset));
  }
  void read(void* dst, std::size_t n) override {
    if (n > left_) throw Error(what_ + ": truncated (unexpected end of data)");
    if (n != 0 && std::fread(dst, 1, n, f_) != n)
      throw Error(what_ + ": unexpected end of file or read error");
    left_ -= n;
    if (with_crc_) update_crc(dst, n);
  }
  uint64_t remaining() const override { return left_; }
  uint32_t crc() const { return static_cast<uint32_t>(crc_); }

 private:
  void update_crc(const void* p, std::size_t n) {
    const Bytef* b = static_cast<const Bytef*>(p);
    while (n > 0) {
      const uInt chunk = static_cast<uInt>(std::min<std::size_t>(n, 1u << 30));
      crc_ = ::crc32(crc_, b, chunk);
      b += chunk;
      n -= chunk;
    }
  }
  std::FILE* f_;
  uint64_t left_;
  std::string what_;
  bool with_crc_;
  uLong crc_ = ::crc32(0L, Z_NULL, 0);
};

// Raw deflate data in bytes [offset, offset + csize) of a file that must
// inflate to exactly usize bytes.
class InflateSource : public ByteSource {
 public:
  InflateSource(std::FILE* f, uint64_t offset, uint64_t csize, uint64_t usize, std::string what)
      : f_(f), cleft_(csize), uleft_(usize), what_(std::move(what)), buf_(1 << 16) {
    if (offset > static_cast<uint64_t>(std::numeric_limits<off_t>::max()) ||
        fseeko(f_, static_cast<off_t>(offset), SEEK_SET) != 0)
      throw Error(what_ + ": cannot seek to offset " + std::to_string(offset));
    std::memset(&z_, 0, sizeof z_);
    if (inflateInit2(&z_, -MAX_WBITS) != Z_OK) throw Error(what_ + ": zlib inflateInit2 failed");
  }
  ~InflateSource() override { inflateEnd(&z_); }

  void read(void* dst, std::size_t n) override {
    if (n > uleft_) throw Error(what_ + ": truncated (unexpected end of data)");
    unsigned char* out = static_cast<unsigned char*>(dst);
    std::size_t left = n;
    while (left > 0) {
      const uInt chunk = static_cast<uInt>(std::min<std::size_t>(left, 1u << 30));
      const std::size_t produced = inflate_some(out, chunk);
      if (produced == 0 && ended_)
        throw Error(what_ + ": deflate stream ends before the declared size");
      crc_ = ::crc32(crc_, out, static_cast<uInt>(produced));
      out += produced;
      left -= produced;
    }
    uleft_ -= n;
  }
  uint64_t remaining() const override { return uleft_; }
  uint32_t crc() const { return static_cast<uint32_t>(crc_); }

  // After all declared bytes were read: the stream must end right here.
  void finish() {
    unsigned char extra;
    while (!ended_) {
      if (inflate_some(&extra, 1) != 0)
        throw Error(what_ + ": deflate stream holds more data than the declared size");
    }
  }

 private:
  // Inflates into out[0, cap); returns the bytes produced (0 only at the end).
  std::size_t inflate_some(unsigned char* out, uInt cap) {
    z_.next_out = out;
    z_.avail_out = cap;
    while (z_.avail_out == cap && !ended_) {
      if (z_.avail_in == 0 && cleft_ > 0) {
        const std::size_t n = static_cast<std::size_t>(std::min<uint64_t>(cleft_, buf_.size()));
        if (std::fread(buf_.data(), 1, n, f_) != n)
          throw Error(what_ + ": unexpected end of file or read error");
        cleft_ -= n;
        z_.next_in = buf_.data();
        z_.avail_in = static_cast<uInt>(n);
      }
      const int rc = ::inflate(&z_, Z_NO_FLUSH);
      if (rc == Z_STREAM_END) {
        ended_ = true;
      } else if (rc == Z_BUF_ERROR) {
        if (z_.avail_in == 0 && cleft_ == 0) throw Error(what_ + ": truncated deflate stream");
      } else if (rc != Z_OK) {
        throw Error(what_ + ": corrupt deflate data (" + std::string(z_.msg ? z_.msg : "zlib error") + ")");
      }
    }
    return cap - z_.avail_out;
  }

  std::FILE* f_;
  uint64_t cleft_;
  uint64_t uleft_;
  std::string what_;
  std::vector<unsigned char> buf_;
  z_stream z_;
  bool ended_ = false;
  uLong crc_ = ::crc32(0L, Z_NULL, 0);
};

// -------------------------------------------------------- .npy header ---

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
    hlen = static_cast<uint32_t>(b[0]) | (static_cast<uint32_t>(b[1]) << 8);
  } else {
    unsigned char b[4];
    if (src.remaining() < 4) throw Error(what + ": truncated .npy header");
    src.read(b, 4);
    hlen = static_cast<uint32_t>(b[0]) | (static_cast<uint32_t>(b[1]) << 8) |
           (static_cast<uint32_t>(b[2]) << 16) | (static_cast<uint32_t>(b[3]) << 24);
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

uint64_t checked_count(const Shape& shape, const std::string& what) {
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

// The complete version 1.0 header (magic to '\n'), padded to 64 bytes.
std::string make_npy_header(NpyDtype dtype, const Shape& shape) {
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

uint32_t crc32_of(uint32_t crc, const void* p, uint64_t n) {
  const Bytef* b = static_cast<const Bytef*>(p);
  uLong c = crc;
  while (n > 0) {
    const uInt chunk = static_cast<uInt>(std::min<uint64_t>(n, 1u << 30));
    c = ::crc32(c, b, chunk);
    b += chunk;
    n -= chunk;
  }
  return static_cast<uint32_t>(c);
}

// ----------------------------------------------------------- zip bytes ---

void put16(std::string& s, uint64_t v) {
  s += static_cast<char>(v & 0xFF);
  s += static_cast<char>((v >> 8) & 0xFF);
}
void put32(std::string& s, uint64_t v) {
  put16(s, v & 0xFFFF);
  put16(s, (v >> 16) & 0xFFFF);
}
void put64(std::string& s, uint64_t v) {
  put32(s, v & 0xFFFFFFFFull);
  put32(s, v >> 32);
}
uint64_t get16(const unsigned char* p) { return static_cast<uint64_t>(p[0]) | (static_cast<uint64_t>(p[1]) << 8); }
uint64_t get32(const unsigned char* p) { return get16(p) | (get16(p + 2) << 16); }
uint64_t get64(const unsigned char* p) { return get32(p) | (get32(p + 4) << 32); }

constexpr uint32_t kSigLocal = 0x04034b50;
constexpr uint32_t kSigCentral = 0x02014b50;
constexpr uint32_t kSigEnd = 0x06054b50;
constexpr uint32_t kSigEnd64 = 0x06064b50;
constexpr uint32_t kSigLocator64 = 0x07064b50;
constexpr uint64_t kDosDate = (0 << 9) | (1 << 5) | 1;  // 1980-01-01
constexpr uint64_t kDosTime = 0;

struct ZipEntry {
  std::string name;
  uint64_t method = 0;
  uint64_t flags = 0;
  uint32_t crc = 0;
  uint64_t csize = 0;
  uint64_t usize = 0;
  uint64_t local_offset = 0;
};

bool has_non_ascii(const std::string& s) {
  return std::any_of(s.begin(), s.end(), [](char c) { return static_cast<unsigned char>(c) >= 0x80; });
}

}  // namespace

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
  const uint64_t count = checked_count(shape, path);
  if (count > 0 && !data) throw Error(path + ": write_npy given null data for shape " + shape_string(shape));
  const std::string header = make_npy_header(NpyDtype::Float32, shape);
  AtomicFile out(path);
  out.write(header);
  out.write(data, static_cast<std::size_t>(count * 4));
  out.commit();
}

// ================================================================ .npz ===

std::map<std::string, NpyArray> read_npz(const std::string& path) {
  FilePtr fp = open_for_reading(path);
  std::FILE* f = fp.get();
  const uint64_t fsize = file_size(f, path);
  if (fsize < 22) throw Error(path + ": not a zip/.npz archive (too short)");

  // End of central directory: the last signature whose comment length fits.
  const uint64_t tail_len = std::min<uint64_t>(fsize, 22 + 0xFFFF);
  std::vector<unsigned char> tail(static_cast<std::size_t>(tail_len));
  read_at(f, fsize - tail_len, tail.data(), tail.size(), path);
  int64_t eocd = -1;
  for (int64_t i = static_cast<int64_t>(tail_len) - 22; i >= 0; --i) {
    const unsigned char* p = tail.data() + i;
    if (get32(p) == kSigEnd && get16(p + 20) == tail_len - static_cast<uint64_t>(i) - 22) {
      eocd = i;
      break;
    }
  }
  if (eocd < 0) throw Error(path + ": not a zip/.npz archive (no end-of-central-directory record)");
  const unsigned char* e = tail.data() + eocd;
  const uint64_t eocd_pos = fsize - tail_len + static_cast<uint64_t>(eocd);
  uint64_t disk = get16(e + 4), cd_disk = get16(e + 6);
  uint64_t entries_disk = get16(e + 8), entries = get16(e + 10);
  uint64_t cd_size = get32(e + 12), cd_offset = get32(e + 16);
  uint64_t cd_end = eocd_pos;  // where the central directory should end

  if (eocd_pos >= 20) {
    unsigned char loc[20];
    read_at(f, eocd_pos - 20, loc, 20, path);
    if (get32(loc) == kSigLocator64) {
      const uint64_t rec_pos = get64(loc + 8);
      if (get32(loc + 4) != 0 || get32(loc + 16) > 1) throw Error(path + ": multi-disk zip archives are not supported");
      if (rec_pos > eocd_pos - 20 || eocd_pos - 20 - rec_pos < 56)
        throw Error(path + ": corrupt zip64 end-of-central-directory locator");
      unsigned char rec[56];
      read_at(f, rec_pos, rec, 56, path);
      if (get32(rec) != kSigEnd64) throw Error(path + ": corrupt zip64 end-of-central-directory record");
      disk = get32(rec + 16);
      cd_disk = get32(rec + 20);
      entries_disk = get64(rec + 24);
      entries = get64(rec + 32);
      cd_size = get64(rec + 40);
      cd_offset = get64(rec + 48);
      // Data may legally sit between the zip64 record and the locator; the
      // central directory ends where the record begins.
      cd_end = rec_pos;
    }
  }
  if (disk != 0 || cd_disk != 0 || entries_disk != entries)
    throw Error(path + ": multi-disk zip archives are not supported");
  if (cd_size > cd_end || cd_offset > cd_end - cd_size)
    throw Error(path + ": corrupt zip archive (central directory outside the file)");
  // Bytes prepended to the archive shift every offset (as Python's zipfile allows).
  const uint64_t concat = cd_end - cd_size - cd_offset;
  const uint64_t cd_pos = cd_offset + concat;
  if (entries > cd_size / 46) throw Error(path + ": corrupt zip archive (entry count exceeds central directory)");

  std::vector<unsigned char> cd(static_cast<std::size_t>(cd_size));
  read_at(f, cd_pos, cd.data(), cd.size(), path);
  std::vector<ZipEntry> list;
  std::size_t p = 0;
  for (uint64_t i = 0; i < entries; ++i) {
    if (cd.size() - p < 46 || get32(&cd[p]) != kSigCentral)
      throw Error(path + ": corrupt zip central directory (entry " + std::to_string(i) + ")");
    const unsigned char* c = &cd[p];
    ZipEntry z;
    z.flags = get16(c + 8);
    z.method = get16(c + 10);
    z.crc = static_cast<uint32_t>(get32(c + 16));
    z.csize = get32(c + 20);
    z.usize = get32(c + 24);
    const std::size_t nlen = get16(c + 28), xlen = get16(c + 30), clen = get16(c + 32);
    uint64_t start_disk = get16(c + 34);
    z.local_offset = get32(c + 42);
    if (cd.size() - p - 46 < nlen + xlen + clen)
      throw Error(path + ": corrupt zip central directory (entry " + std::to_string(i) + " overruns it)");
    z.name.assign(reinterpret_cast<const char*>(c + 46), nlen);
    // zip64 extra: the fields whose 32-bit (16-bit) value is saturated, in order.
    const unsigned char* x = c + 46 + nlen;
    std::size_t xp = 0;
    bool got64 = false;
    while (xlen - xp >= 4) {
      const uint64_t id = get16(x + xp), len = get16(x + xp + 2);
      if (len > xlen - xp - 4) throw Error(path + ": corrupt extra field of member '" + z.name + "'");
      if (id == 0x0001 && !got64) {
        got64 = true;
        const unsigned char* q = x + xp + 4;
        uint64_t left = len;
        auto take = [&](uint64_t& v, uint64_t saturated, const char* field) {
          if (v != saturated) return;
          if (left < 8) throw Error(path + ": zip64 extra of member '" + z.name + "' lacks the " + field);
          v = get64(q);
          q += 8;
          left -= 8;
        };
        take(z.usize, 0xFFFFFFFFull, "uncompressed size");
        take(z.csize, 0xFFFFFFFFull, "compressed size");
        take(z.local_offset, 0xFFFFFFFFull, "header offset");
        if (start_disk == 0xFFFF && left >= 4) start_disk = get32(q);
      }
      xp += 4 + len;
    }
    if ((z.usize == 0xFFFFFFFFull || z.csize == 0xFFFFFFFFull || z.local_offset == 0xFFFFFFFFull) && !got64)
      throw Error(path + ": member '" + z.name + "' needs a zip64 extra field that is missing");
    if (start_disk != 0) throw Error(path + ": multi-disk zip archives are not supported");
    list.push_back(std::move(z));
    p += 46 + nlen + xlen + clen;
  }

  std::map<std::string, NpyArray> out;
  for (const ZipEntry& z : list) {
    const std::string what = path + ": member '" + z.name + "'";
    if (z.flags & 0x41) throw Error(what + " is encrypted (not supported)");
    if (z.method != 0 && z.method != 8)
      throw Error(what + " uses zip compression method " + std::to_string(z.method) +
                  " (only stored and deflated are supported)");
    if (z.name.size() < 4 || z.name.compare(z.name.size() - 4, 4, ".npy") != 0)
      throw Error(what + " is not an .npy array");
    const std::string key = z.name.substr(0, z.name.size() - 4);
    if (out.count(key)) throw Error(what + " appears twice");
    if (z.method == 0 && z.csize != z.usize)
      throw Error(what + ": stored member with compressed size " + std::to_string(z.csize) +
                  " != uncompressed size " + std::to_string(z.usize));
    if (z.method == 8 && z.usize / kMaxDeflateRatio > z.csize + 1)
      throw Error(what + ": implausible size " + std::to_string(z.usize) + " for " + std::to_string(z.csize) +
                  " deflated bytes");
    // Local header: its name and extra lengths locate the data.
    const uint64_t lh = z.local_offset + concat;
    if (lh > cd_pos || cd_pos - lh < 30) throw Error(what + ": local header offset outside the archive");
    unsigned char l[30];
    read_at(f, lh, l, 30, what);
    if (get32(l) != kSigLocal) throw Error(what + ": bad local header signature");
    const uint64_t lnlen = get16(l + 26), lxlen = get16(l + 28);
    const uint64_t data_pos = lh + 30 + lnlen + lxlen;
    if (data_pos > cd_pos || z.csize > cd_pos - data_pos) throw Error(what + ": data runs past the central directory");
    std::string lname(static_cast<std::size_t>(lnlen), '\0');
    read_at(f, lh + 30, &lname[0], lname.size(), what);
    if (lname != z.name) throw Error(what + ": local header names '" + lname + "' instead");

    NpyArray a;
    if (z.method == 0) {
      FileRangeSource src(f, data_pos, z.csize, what, true);
      const NpyHeader h = read_npy_header(src, true, what);
      a = read_npy_body(src, h, what);
      if (src.crc() != z.crc) throw Error(what + ": CRC-32 mismatch (corrupt data)");
    } else {
      InflateSource src(f, data_pos, z.csize, z.usize, what);
      const NpyHeader h = read_npy_header(src, true, what);
      a = read_npy_body(src, h, what);
      src.finish();
      if (src.crc() != z.crc) throw Error(what + ": CRC-32 mismatch (corrupt data)");
    }
    out.emplace(key, std::move(a));
  }
  return out;
}

void write_npz(const std::string& path, const std::vector<NpzMember>& members) {
  // Validate everything before creating the file.
  std::set<std::string> names;
  std::vector<std::pair<std::string, uint64_t>> headers;  // npy header, data bytes
  for (const NpzMember& m : members) {
    const std::string what = path + ": member '" + m.name + "'";
    if (m.name.empty()) throw Error(path + ": npz member with an empty name");
    if (m.name.find('\0') != std::string::npos) throw Error(what + ": name contains a NUL byte");
    if (m.name.size() + 4 > 0xFFFF) throw Error(what + ": name too long");
    if (!names.insert(m.name).second) throw Error(what + " given twice");
    if (m.dtype != NpyDtype::Float32 && m.dtype != NpyDtype::Int64) throw Error(what + ": unsupported dtype");
    const uint64_t count = checked_count(m.shape, what);
    if (count > 0 && !m.data) throw Error(what + ": null data for shape " + shape_string(m.shape));
    headers.emplace_back(make_npy_header(m.dtype, m.shape), count * (m.dtype == NpyDtype::Float32 ? 4 : 8));
  }

  AtomicFile out(path);
  std::string central;
  for (std::size_t i = 0; i < members.size(); ++i) {
    const NpzMember& m = members[i];
    const std::string name = m.name + ".npy";
    const std::string& header = headers[i].first;
    const uint64_t nbytes = headers[i].second;
    const uint64_t size = header.size() + nbytes;
    const uint64_t offset = out.position();
    const uint32_t crc = crc32_of(crc32_of(0, header.data(), header.size()), m.data, nbytes);
    const uint64_t flags = has_non_ascii(name) ? 0x800 : 0;  // UTF-8 name
    const bool big = size > kZip32Limit;
    const bool far = offset > kZip32Limit;

    std::string local;
    put32(local, kSigLocal);
    put16(local, big ? 45 : 20);
    put16(local, flags);
    put16(local, 0);  // stored
    put16(local, kDosTime);
    put16(local, kDosDate);
    put32(local, crc);
    put32(local, big ? 0xFFFFFFFFull : size);
    put32(local, big ? 0xFFFFFFFFull : size);
    put16(local, name.size());
    put16(local, big ? 20 : 0);
    local += name;
    if (big) {
      put16(local, 0x0001);
      put16(local, 16);
      put64(local, size);
      put64(local, size);
    }
    out.write(local);
    out.write(header);
    out.write(m.data, static_cast<std::size_t>(nbytes));

    std::string extra;
    if (big || far) {
      std::string fields;
      if (big) {
        put64(fields, size);
        put64(fields, size);
      }
      if (far) put64(fields, offset);
      put16(extra, 0x0001);
      put16(extra, fields.size());
      extra += fields;
    }
    const uint64_t version = (big || far) ? 45 : 20;
    put32(central, kSigCentral);
    put16(central, version);  // made by: MS-DOS attributes, spec version
    put16(central, version);  // needed to extract
    put16(central, flags);
    put16(central, 0);
    put16(central, kDosTime);
    put16(central, kDosDate);
    put32(central, crc);
    put32(central, big ? 0xFFFFFFFFull : size);
    put32(central, big ? 0xFFFFFFFFull : size);
    put16(central, name.size());
    put16(central, extra.size());
    put16(central, 0);  // comment
    put16(central, 0);  // disk
    put16(central, 0);  // internal attributes
    put32(central, 0);  // external attributes
    put32(central, far ? 0xFFFFFFFFull : offset);
    central += name;
    central += extra;
  }
  const uint64_t cd_offset = out.position();
  const uint64_t cd_size = central.size();
  const uint64_t n = members.size();
  out.write(central);
  std::string end;
  if (n >= kZipCountLimit || cd_size > kZip32Limit || cd_offset > kZip32Limit) {
    const uint64_t rec_pos = out.position();
    put32(end, kSigEnd64);
    put64(end, 44);  // size of the rest of this record
    put16(end, 45);
    put16(end, 45);
    put32(end, 0);
    put32(end, 0);
    put64(end, n);
    put64(end, n);
    put64(end, cd_size);
    put64(end, cd_offset);
    put32(end, kSigLocator64);
    put32(end, 0);
    put64(end, rec_pos);
    put32(end, 1);
  }
  put32(end, kSigEnd);
  put16(end, 0);
  put16(end, 0);
  put16(end, std::min<uint64_t>(n, 0xFFFF));
  put16(end, std::min<uint64_t>(n, 0xFFFF));
  put32(end, std::min<uint64_t>(cd_size, 0xFFFFFFFFull));
  put32(end, std::min<uint64_t>(cd_offset, 0xFFFFFFFFull));
  put16(end, 0);
  out.write(end);
  out.commit();
}

void write_npz(const std::string& path, const std::map<std::string, NpyArray>& members) {
  std::vector<NpzMember> list;
  std::vector<std::vector<int64_t>> ints;  // Int64 members converted back
  ints.reserve(members.size());
  for (const auto& kv : members) {
    const NpyArray& a = kv.second;
    const uint64_t count = checked_count(a.shape, path + ": member '" + kv.first + "'");
    if (count != a.data.size())
      throw Error(path + ": member '" + kv.first + "' has " + std::to_string(a.data.size()) +
                  " values but shape " + shape_string(a.shape));
    NpzMember m;
    m.name = kv.first;
    m.shape = a.shape;
    if (a.stored_dtype == NpyDtype::Int64) {
      ints.emplace_back(a.data.size());
      for (std::size_t i = 0; i < a.data.size(); ++i) {
        const float v = a.data[i];
        if (!(v > -9.2e18f && v < 9.2e18f) || v != std::nearbyint(v))
          throw Error(path + ": int64 member '" + kv.first + "' holds the non-integer value " + std::to_string(v));
        ints.back()[i] = static_cast<int64_t>(v);
      }
      m.dtype = NpyDtype::Int64;
      m.data = ints.back().data();
    } else {
      m.dtype = NpyDtype::Float32;
      m.data = a.data.data();
    }
    list.push_back(std::move(m));
  }
  write_npz(path, list);
}

}  // namespace ccvpe
