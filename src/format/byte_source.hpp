// Sequential readers of a known number of bytes, from memory, from a range
// of a file (optionally CRC-32'd) or inflated from a range of a file: what the
// .npy parser reads from, whether the .npy is a file, a buffer or a zip
// member. Internal to the format layer.
#pragma once

#include <zlib.h>

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <sys/stat.h>

#include "ccvpe/crc32.hpp"
#include "ccvpe/error.hpp"

namespace ccvpe {

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};
using FilePtr = std::unique_ptr<std::FILE, FileCloser>;

inline FilePtr open_for_reading(const std::string& path) {
  FilePtr f(std::fopen(path.c_str(), "rb"));
  if (!f) throw Error(path + ": cannot open for reading: " + std::strerror(errno));
  struct stat st{};
  if (fstat(fileno(f.get()), &st) == 0 && S_ISDIR(st.st_mode)) throw Error(path + ": is a directory");
  return f;
}

inline uint64_t file_size(std::FILE* f, const std::string& path) {
  if (fseeko(f, 0, SEEK_END) != 0) throw Error(path + ": cannot seek: " + std::strerror(errno));
  const off_t end = ftello(f);
  if (end < 0) throw Error(path + ": cannot tell size: " + std::strerror(errno));
  if (fseeko(f, 0, SEEK_SET) != 0) throw Error(path + ": cannot seek: " + std::strerror(errno));
  return static_cast<uint64_t>(end);
}

inline void read_at(std::FILE* f, uint64_t offset, void* dst, std::size_t n, const std::string& what) {
  if (offset > static_cast<uint64_t>(std::numeric_limits<off_t>::max()) ||
      fseeko(f, static_cast<off_t>(offset), SEEK_SET) != 0)
    throw Error(what + ": cannot seek to offset " + std::to_string(offset));
  if (n != 0 && std::fread(dst, 1, n, f) != n)
    throw Error(what + ": unexpected end of file or read error at offset " + std::to_string(offset));
}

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
  uint32_t crc() const { return crc_; }

 private:
  void update_crc(const void* p, std::size_t n) { crc_ = crc32(crc_, p, n); }
  std::FILE* f_;
  uint64_t left_;
  std::string what_;
  bool with_crc_;
  uint32_t crc_ = 0;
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
      crc_ = crc32(crc_, out, produced);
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
  uint32_t crc_ = 0;
};

}  // namespace ccvpe
