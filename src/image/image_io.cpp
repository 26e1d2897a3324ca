// Image files: header sniffing, decoding with OpenCV, cv::Mat views.
#include "ccvpe/image_io.hpp"

#include <algorithm>
#include <cstring>
#include <limits>

#include <opencv2/imgcodecs.hpp>

#include "ccvpe/byte_order.hpp"
#include "ccvpe/crc32.hpp"
#include "ccvpe/error.hpp"
#include "ccvpe/files.hpp"

namespace ccvpe {
namespace {

const char* depth_name(int depth) {
  switch (depth) {
    case CV_8U: return "8U";
    case CV_8S: return "8S";
    case CV_16U: return "16U";
    case CV_16S: return "16S";
    case CV_32S: return "32S";
    case CV_32F: return "32F";
    case CV_64F: return "64F";
    default: return "unknown";
  }
}

}  // namespace

ImageView view_of(const cv::Mat& m) {
  if (m.empty()) throw Error("image: empty cv::Mat");
  if (m.dims != 2) throw Error("image: cv::Mat with " + std::to_string(m.dims) + " dimensions; 2 expected");
  if (m.depth() != CV_8U)
    throw Error(std::string("image: cv::Mat of depth CV_") + depth_name(m.depth()) +
                " is not supported; only 8-bit images (CV_8UC1, CV_8UC3 BGR, CV_8UC4 BGRA) are");
  if (m.channels() != 1 && m.channels() != 3 && m.channels() != 4)
    throw Error("image: cv::Mat with " + std::to_string(m.channels()) + " channels; 1, 3 (BGR) or 4 (BGRA) expected");
  ImageView v;
  v.data = m.ptr<uint8_t>(0);
  v.width = m.cols;
  v.height = m.rows;
  v.row_stride_bytes = static_cast<std::ptrdiff_t>(m.step[0]);
  v.channels = m.channels();
  v.order = ImageView::ChannelOrder::BGR;
  validate(v);
  return v;
}

Tensor preprocess(const cv::Mat& image, int out_h, int out_w, const std::array<float, 3>& mean,
                  const std::array<float, 3>& std) {
  return preprocess(view_of(image), out_h, out_w, mean, std);
}

namespace {

// Little- or big-endian reads at byte offsets of a TIFF file, bounds-checked.
struct TiffBytes {
  const uint8_t* p;
  std::size_t n;
  bool big_endian;
  const std::string& what;

  void need(uint64_t at, uint64_t len) const {
    if (at > n || len > n - at)
      throw Error(what + ": cannot read image: truncated TIFF header (needs bytes up to offset " +
                  std::to_string(at + len) + ", the file has " + std::to_string(n) + ")");
  }
  uint64_t u16(uint64_t at) const {
    need(at, 2);
    return big_endian ? load_be16(p + at) : load_le16(p + at);
  }
  uint64_t u32(uint64_t at) const {
    need(at, 4);
    return big_endian ? load_be32(p + at) : load_le32(p + at);
  }
  uint64_t u64(uint64_t at) const {
    need(at, 8);
    return big_endian ? uint64_t(load_be32(p + at)) << 32 | load_be32(p + at + 4) : load_le64(p + at);
  }
};

// Image size and tile size of the first IFD (classic: 12-byte entries, 4-byte
// values; BigTIFF: 20-byte entries, 8-byte values).
void tiff_size(const TiffBytes& t, bool big_tiff, ImageHeader& h) {
  const uint64_t ifd = big_tiff ? t.u64(8) : t.u32(4);
  const uint64_t count = big_tiff ? t.u64(ifd) : t.u16(ifd);
  const uint64_t first = ifd + (big_tiff ? 8 : 2), entry = big_tiff ? 20 : 12;
  if (first > t.n || count > (t.n - first) / entry)
    throw Error(t.what + ": cannot read image: truncated TIFF header (an IFD of " + std::to_string(count) +
                " entries at offset " + std::to_string(ifd) + ", the file has " + std::to_string(t.n) + " bytes)");
  uint64_t width = 0, height = 0, tile_w = 0, tile_h = 0;
  bool seen[4] = {false, false, false, false};  // 256, 257, 322, 323
  for (uint64_t i = 0; i < count; ++i) {
    const uint64_t e = first + i * entry;
    const uint64_t tag = t.u16(e), type = t.u16(e + 2);
    const uint64_t value_at = e + (big_tiff ? 12 : 8);
    uint64_t value = 0;
    if (type == 3) value = t.u16(value_at);                  // SHORT
    else if (type == 4) value = t.u32(value_at);             // LONG
    else if (type == 16 && big_tiff) value = t.u64(value_at);  // LONG8
    else continue;  // not a size tag's type; libtiff refuses it if it is one
    // A repeated size tag: which one the decoder believes is not ours to guess
    // (a fuzzed file said 2 rows here and made OpenCV allocate 2.6 GB).
    const int k = tag == 256 ? 0 : tag == 257 ? 1 : tag == 322 ? 2 : tag == 323 ? 3 : -1;
    if (k >= 0 && seen[k])
      throw Error(t.what + ": cannot read image: corrupt TIFF (its first IFD repeats tag " + std::to_string(tag) + ")");
    if (k >= 0) seen[k] = true;
    if (tag == 256) width = value;
    else if (tag == 257) height = value;
    else if (tag == 322) tile_w = value;
    else if (tag == 323) tile_h = value;
  }
  if (width == 0 || height == 0)
    throw Error(t.what + ": cannot read image: TIFF without a non-zero ImageWidth and ImageLength in its first IFD");
  if (width > uint64_t(kMaxImageSide) || height > uint64_t(kMaxImageSide) ||
      tile_w > uint64_t(kMaxImageSide) || tile_h > uint64_t(kMaxImageSide) ||
      tile_w * tile_h > uint64_t(kMaxImagePixels))
    throw Error(t.what + ": cannot read image: TIFF of " + std::to_string(width) + "x" + std::to_string(height) +
                " (WxH) pixels, tiles " + std::to_string(tile_w) + "x" + std::to_string(tile_h) +
                ", exceeds " + std::to_string(kMaxImageSide) + " pixels per side or " +
                std::to_string(kMaxImagePixels) + " pixels per tile");
  h.width = static_cast<int>(width);
  h.height = static_cast<int>(height);
}

// Width and height of a PBM/PGM/PPM header: "P1".."P6", whitespace and
// '#' comments, then two decimal numbers.
void pnm_size(const uint8_t* p, std::size_t n, const std::string& what, ImageHeader& h) {
  std::size_t i = 2;
  int64_t v[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    for (;;) {
      while (i < n && std::isspace(p[i])) ++i;
      if (i < n && p[i] == '#') {
        while (i < n && p[i] != '\n' && p[i] != '\r') ++i;
        continue;
      }
      break;
    }
    const std::size_t start = i;
    while (i < n && p[i] >= '0' && p[i] <= '9' && v[k] <= kMaxImageSide) v[k] = v[k] * 10 + (p[i++] - '0');
    if (v[k] > kMaxImageSide)
      throw Error(what + ": cannot read image: PNM header declares a " + (k == 0 ? "width" : "height") +
                  " of more than " + std::to_string(kMaxImageSide) + " pixels");
    if (i == start || i == n || (!std::isspace(p[i]) && p[i] != '#'))
      throw Error(what + ": cannot read image: truncated or malformed PNM header");
  }
  h.width = static_cast<int>(v[0]);
  h.height = static_cast<int>(v[1]);
}

// Walks a JPEG's marker segments from SOI to the first SOS (start of scan);
// the first SOFn frame header gives width and height (-1 when there is none
// before SOS). Returns the offset of the SOS marker, or 0 when the data ends
// or breaks off before it.
std::size_t jpeg_walk(const uint8_t* p, std::size_t n, int& width, int& height) {
  width = height = -1;
  std::size_t i = 2;
  while (i < n && p[i] == 0xff) {
    while (i < n && p[i] == 0xff) ++i;  // fill bytes
    if (i >= n) return 0;
    const uint8_t m = p[i++];
    if (m == 0x01 || (m >= 0xd0 && m <= 0xd8)) continue;  // no length: TEM, RSTn, SOI
    if (m == 0xda) return i - 2;
    if (m == 0xd9 || i + 2 > n) return 0;
    const std::size_t len = load_be16(p + i);
    if (len < 2) return 0;
    const bool sof = m >= 0xc0 && m <= 0xcf && m != 0xc4 && m != 0xc8 && m != 0xcc;
    if (sof && width < 0) {
      if (len < 8 || i + 7 > n) return 0;
      height = static_cast<int>(load_be16(p + i + 3));
      width = static_cast<int>(load_be16(p + i + 5));
    }
    i += len;
  }
  return 0;
}

}  // namespace

ImageHeader read_image_header(const void* bytes, std::size_t n, const std::string& what) {
  const uint8_t* p = static_cast<const uint8_t*>(bytes);
  auto starts = [&](const char* sig, std::size_t len) { return n >= len && std::memcmp(p, sig, len) == 0; };
  auto truncated = [&](const char* format) {
    return Error(what + ": cannot read image: truncated " + std::string(format) + " header (" + std::to_string(n) +
                 " bytes)");
  };
  if (n == 0 || p == nullptr) throw Error(what + ": cannot read image: empty file");
  ImageHeader h;
  int64_t w = 0, ht = 0;
  if (starts("\x89PNG\r\n\x1a\n", 8)) {
    h.format = "PNG";
    if (n < 24) throw truncated("PNG");
    if (std::memcmp(p + 12, "IHDR", 4) != 0) throw Error(what + ": cannot read image: corrupt PNG (no IHDR chunk first)");
    w = load_be32(p + 16);
    ht = load_be32(p + 20);
  } else if (starts("\xff\xd8\xff", 3)) {
    h.format = "JPEG";
    int jw = -1, jh = -1;
    jpeg_walk(p, n, jw, jh);
    if (jw < 0) throw Error(what + ": cannot read image: corrupt or truncated JPEG (no frame header)");
    w = jw;
    ht = jh;
  } else if (starts("BM", 2)) {
    h.format = "BMP";
    if (n < 26) throw truncated("BMP");
    if (load_le32(p + 14) == 12) {  // OS/2 BITMAPCOREHEADER: 16-bit sides
      w = load_le16(p + 18);
      ht = load_le16(p + 20);
    } else {
      w = static_cast<int32_t>(load_le32(p + 18));
      ht = static_cast<int32_t>(load_le32(p + 22));
      if (ht < 0) ht = -ht;  // top-down rows
    }
  } else if (starts("II*\0", 4) || starts("MM\0*", 4) || starts("II+\0", 4) || starts("MM\0+", 4)) {
    h.format = "TIFF";
    tiff_size(TiffBytes{p, n, p[0] == 'M', what}, p[2] == '+' || p[3] == '+', h);
    w = h.width;
    ht = h.height;
  } else if (starts("RIFF", 4) && n >= 12 && std::memcmp(p + 8, "WEBP", 4) == 0) {
    h.format = "WebP";
    if (n < 30) throw truncated("WebP");
    if (std::memcmp(p + 12, "VP8X", 4) == 0) {
      w = int64_t(load_le16(p + 24) | uint32_t(p[26]) << 16) + 1;
      ht = int64_t(load_le16(p + 27) | uint32_t(p[29]) << 16) + 1;
    } else if (std::memcmp(p + 12, "VP8L", 4) == 0) {
      const uint32_t bits = load_le32(p + 21);
      w = int64_t(bits & 0x3fff) + 1;
      ht = int64_t(bits >> 14 & 0x3fff) + 1;
    } else if (std::memcmp(p + 12, "VP8 ", 4) == 0) {
      w = load_le16(p + 26) & 0x3fff;
      ht = load_le16(p + 28) & 0x3fff;
    } else {
      throw Error(what + ": cannot read image: corrupt WebP (no VP8, VP8L or VP8X chunk first)");
    }
  } else if (n >= 2 && p[0] == 'P' && p[1] >= '1' && p[1] <= '6') {
    h.format = "PNM";
    pnm_size(p, n, what, h);
    w = h.width;
    ht = h.height;
  } else {
    throw Error(what + ": cannot read image: not a PNG, JPEG, BMP, TIFF, WebP or PBM/PGM/PPM file");
  }
  if (w <= 0 || ht <= 0)
    throw Error(what + ": cannot read image: " + h.format + " header declares an empty image of " + std::to_string(w) +
                "x" + std::to_string(ht) + " (WxH) pixels");
  if (w > kMaxImageSide || ht > kMaxImageSide)
    throw Error(what + ": cannot read image: " + h.format + " header declares " + std::to_string(w) + "x" +
                std::to_string(ht) + " (WxH) pixels, more than " + std::to_string(kMaxImageSide) + " per side");
  h.width = static_cast<int>(w);
  h.height = static_cast<int>(ht);
  return h;
}

namespace {
// Every chunk of a PNG up to IEND, its CRC-32 checked: libpng would print
// "libpng error: ..." on stderr before failing, and a broken stream is told
// here, naming the chunk, instead.
void check_png_chunks(const uint8_t* p, std::size_t size, const std::string& what) {
  std::size_t at = 8;  // after the signature
  while (at + 12 <= size) {
    const uint32_t length = static_cast<uint32_t>(p[at]) << 24 | static_cast<uint32_t>(p[at + 1]) << 16 |
                            static_cast<uint32_t>(p[at + 2]) << 8 | p[at + 3];
    const std::string type(reinterpret_cast<const char*>(p + at + 4), 4);
    if (length > size - at - 12)
      throw Error(what + ": cannot read image: truncated PNG (chunk " + type + " at byte " + std::to_string(at) +
                  " runs past the end)");
    const uint32_t stored = static_cast<uint32_t>(p[at + 8 + length]) << 24 |
                            static_cast<uint32_t>(p[at + 9 + length]) << 16 |
                            static_cast<uint32_t>(p[at + 10 + length]) << 8 | p[at + 11 + length];
    if (crc32(0, p + at + 4, uint64_t{length} + 4) != stored)
      throw Error(what + ": cannot read image: corrupt PNG (chunk " + type + " at byte " + std::to_string(at) +
                  ": CRC mismatch)");
    if (type == "IEND") return;
    at += std::size_t{length} + 12;
  }
  throw Error(what + ": cannot read image: truncated PNG (no IEND chunk)");
}
}  // namespace

cv::Mat decode_image(const void* bytes, std::size_t size, const std::string& what, std::int64_t max_pixels) {
  const ImageHeader h = read_image_header(bytes, size, what);
  const int64_t pixels = int64_t{h.width} * h.height;
  if (pixels > max_pixels)
    throw Error(what + ": cannot read image: " + h.format + " header declares " + std::to_string(h.width) + "x" +
                std::to_string(h.height) + " (WxH) = " + std::to_string(pixels) + " pixels, more than the limit of " +
                std::to_string(max_pixels));
  if (size > static_cast<std::size_t>(std::numeric_limits<int>::max()))
    throw Error(what + ": cannot read image: " + std::to_string(size) + " bytes are more than cv::imdecode takes");
  if (h.format == "JPEG") {
    // libjpeg fills a truncated scan with grey and only warns (Pillow refuses
    // it): ask for the end-of-image marker after the first scan.
    const uint8_t* p = static_cast<const uint8_t*>(bytes);
    int jw = -1, jh = -1;
    const std::size_t sos = jpeg_walk(p, size, jw, jh);
    bool eoi = false;
    for (std::size_t i = size; sos != 0 && !eoi && i-- > sos + 1;) eoi = p[i - 1] == 0xff && p[i] == 0xd9;
    if (!eoi) throw Error(what + ": cannot read image: truncated JPEG (no end-of-image marker after the scan)");
  }
  if (h.format == "PNG") check_png_chunks(static_cast<const uint8_t*>(bytes), size, what);
  // imdecode does not write to the buffer.
  const cv::Mat buf(1, static_cast<int>(size), CV_8U, const_cast<void*>(bytes));
  cv::Mat m;
  try {
    m = cv::imdecode(buf, cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION);
  } catch (const cv::Exception& e) {
    throw Error(what + ": cannot read image: " + h.format + " decoder failed: " + e.what());
  }
  if (m.empty()) throw Error(what + ": cannot read image: corrupt or truncated " + h.format + " data");
  if (m.cols != h.width || m.rows != h.height || m.type() != CV_8UC3)
    throw Error(what + ": cannot read image: " + h.format + " decoded to " + std::to_string(m.cols) + "x" +
                std::to_string(m.rows) + " (WxH), the header declares " + std::to_string(h.width) + "x" +
                std::to_string(h.height));
  return m;
}

ImageHeader read_image_file_header(const std::string& path) {
  constexpr std::size_t kFirst = std::size_t{1} << 20;
  std::string bytes = read_file_prefix(path, kMaxImageFileBytes, kFirst, "cannot read image: ", false);
  ImageHeader h;
  try {
    h = read_image_header(bytes.data(), bytes.size(), path);
  } catch (const Error&) {
    if (bytes.size() < kFirst) throw;
    bytes = read_file(path, kMaxImageFileBytes, "cannot read image: ", false);  // a frame header further in
    h = read_image_header(bytes.data(), bytes.size(), path);
  }
  if (static_cast<std::int64_t>(h.width) * h.height > kMaxImagePixels)
    throw Error(path + ": cannot read image: " + std::to_string(h.width) + "x" + std::to_string(h.height) +
                " pixels are more than " + std::to_string(kMaxImagePixels));
  return h;
}

cv::Mat read_image(const std::string& path) {
  const std::string bytes = read_file(path, kMaxImageFileBytes, "cannot read image: ", false);
  return decode_image(bytes.data(), bytes.size(), path);
}

}  // namespace ccvpe
