// Hostile image files through read_image / decode_image (preprocess.hpp):
// forged headers of enormous sizes are refused before anything is decoded,
// truncated, corrupt and empty files, directories and other formats give a
// ccvpe::Error naming the file, and 16-bit, grey, alpha and palette images
// convert as documented. The files are made in a temporary directory.
#include <catch2/catch.hpp>

#include <unistd.h>
#include <zlib.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "ccvpe/error.hpp"
#include "ccvpe/image_io.hpp"

using Catch::Matchers::Contains;

namespace {

namespace fs = std::filesystem;

struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("ccvpe-hostile-" + std::to_string(::getpid()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name, const std::string& bytes) const {
    const std::string p = (path / name).string();
    std::ofstream(p, std::ios::binary) << bytes;
    return p;
  }
};

std::string be32(uint32_t v) { return {char(v >> 24), char(v >> 16), char(v >> 8), char(v)}; }
std::string le16(uint32_t v) { return {char(v), char(v >> 8)}; }
std::string le32(uint32_t v) { return le16(v) + le16(v >> 16); }

std::string chunk(const std::string& type, const std::string& body) {
  const std::string tb = type + body;
  const uLong crc = crc32(0, reinterpret_cast<const Bytef*>(tb.data()), static_cast<uInt>(tb.size()));
  return be32(static_cast<uint32_t>(body.size())) + tb + be32(static_cast<uint32_t>(crc));
}

std::string zlib(const std::string& raw) {
  uLongf n = compressBound(raw.size());
  std::string z(n, '\0');
  REQUIRE(compress(reinterpret_cast<Bytef*>(&z[0]), &n, reinterpret_cast<const Bytef*>(raw.data()), raw.size()) ==
          Z_OK);
  z.resize(n);
  return z;
}

const std::string kPngSig("\x89PNG\r\n\x1a\n", 8);

// A PNG with this IHDR (8-bit, given colour type), valid CRCs, `idat` as its
// only image data.
std::string png(uint32_t w, uint32_t h, char colour_type, const std::string& extra, const std::string& idat) {
  return kPngSig + chunk("IHDR", be32(w) + be32(h) + std::string(1, '\x08') + colour_type + std::string(3, '\0')) +
         extra + chunk("IDAT", idat) + chunk("IEND", "");
}

std::string encoded(const cv::Mat& m, const std::string& ext, const std::vector<int>& params = {}) {
  std::vector<uchar> buf;
  REQUIRE(cv::imencode(ext, m, buf, params));
  return std::string(buf.begin(), buf.end());
}

cv::Mat gradient(int h, int w) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) m.at<cv::Vec3b>(y, x) = cv::Vec3b(uchar(x * 7), uchar(y * 5), uchar(x + y));
  return m;
}

}  // namespace

TEST_CASE("hostile images: forged headers of enormous sizes are refused before decoding", "[hostile][image]") {
  const TempDir dir;
  // Each side above kMaxImageSide: refused per side.
  const std::string huge_png = dir.file("huge.png", png(100000, 100000, '\x02', "", zlib(std::string(301, '\0'))));
  REQUIRE_THROWS_WITH(ccvpe::read_image(huge_png),
                      Contains(huge_png) && Contains("PNG") && Contains("100000x100000") && Contains("65536 per side"));
  // Sides allowed, 20000 x 20000 = 4e8 pixels > 2^28: refused by the pixel limit.
  const std::string big_png = dir.file("big.png", png(20000, 20000, '\x02', "", zlib(std::string(60001, '\0'))));
  REQUIRE_THROWS_WITH(ccvpe::read_image(big_png),
                      Contains(big_png) && Contains("400000000 pixels") && Contains("268435456"));

  // A real JPEG whose SOF0 frame header is patched to 60000 x 50000.
  std::string jpg = encoded(gradient(8, 8), ".jpg");
  const std::size_t sof = jpg.find("\xff\xc0");
  REQUIRE(sof != std::string::npos);
  jpg[sof + 5] = char(50000 >> 8);
  jpg[sof + 6] = char(50000 & 0xff);
  jpg[sof + 7] = char(60000 >> 8);
  jpg[sof + 8] = char(60000 & 0xff);
  const std::string huge_jpg = dir.file("huge.jpg", jpg);
  REQUIRE_THROWS_WITH(ccvpe::read_image(huge_jpg), Contains(huge_jpg) && Contains("JPEG") &&
                                                       Contains("60000x50000") && Contains("3000000000 pixels"));

  // BMP info header: width 70000 at offset 18.
  std::string bmp = encoded(gradient(2, 3), ".bmp");
  bmp.replace(18, 4, le32(70000));
  const std::string wide_bmp = dir.file("wide.bmp", bmp);
  REQUIRE_THROWS_WITH(ccvpe::read_image(wide_bmp), Contains(wide_bmp) && Contains("BMP") && Contains("70000x2"));

  // A hand-made little-endian TIFF: one IFD with ImageWidth and ImageLength.
  const std::string tiff = std::string("II*\0", 4) + le32(8) + le16(2) + le16(256) + le16(4) + le32(1) +
                           le32(30000) + le16(257) + le16(3) + le32(1) + le16(30000) + le16(0) + le32(0);
  const std::string big_tif = dir.file("big.tif", tiff);
  REQUIRE_THROWS_WITH(ccvpe::read_image(big_tif),
                      Contains(big_tif) && Contains("TIFF") && Contains("30000x30000") && Contains("900000000"));
  // ImageLength twice, 13315 then 2 (a fuzzed file: OpenCV took the first and
  // allocated 2.6 GB): refused whichever a decoder would believe.
  const std::string twice = std::string("II*\0", 4) + le32(8) + le16(3) + le16(256) + le16(3) + le32(1) +
                            le16(820) + le16(0) + le16(257) + le16(3) + le32(1) + le16(13315) + le16(0) +
                            le16(257) + le16(3) + le32(1) + le16(2) + le16(0) + le32(0);
  const std::string twice_tif = dir.file("twice.tif", twice);
  REQUIRE_THROWS_WITH(ccvpe::read_image(twice_tif), Contains(twice_tif) && Contains("repeats tag 257"));
  // The same in big-endian order, the width 0: an empty image.
  const std::string tiff_be = std::string("MM\0*", 4) + be32(8) + std::string("\0\x02", 2) +
                              std::string("\x01\x00\x00\x04", 4) + be32(1) + be32(0) +
                              std::string("\x01\x01\x00\x04", 4) + be32(1) + be32(5) + be32(0);
  const std::string empty_tif = dir.file("empty.tif", tiff_be);
  REQUIRE_THROWS_WITH(ccvpe::read_image(empty_tif), Contains(empty_tif) && Contains("non-zero ImageWidth"));

  // WebP extended header: canvas (width - 1, height - 1) as 24-bit fields.
  const std::string vp8x = std::string("RIFF", 4) + le32(22) + "WEBPVP8X" + le32(10) + std::string(4, '\0') +
                           le32(19999).substr(0, 3) + le32(29999).substr(0, 3);
  const std::string big_webp = dir.file("big.webp", vp8x);
  REQUIRE_THROWS_WITH(ccvpe::read_image(big_webp),
                      Contains(big_webp) && Contains("WebP") && Contains("20000x30000") && Contains("600000000"));

  const std::string big_ppm = dir.file("big.ppm", "P6\n# comment\n70000 2\n255\n");
  REQUIRE_THROWS_WITH(ccvpe::read_image(big_ppm), Contains(big_ppm) && Contains("width of more than 65536"));

  // The header reader on its own reports what the header says.
  const ccvpe::ImageHeader h = ccvpe::read_image_header(jpg.data(), 40 + sof, "x.jpg");
  CHECK(h.format == "JPEG");
  CHECK(h.width == 60000);
  CHECK(h.height == 50000);
  // decode_image's limit is a parameter: an 8 x 8 JPEG is refused at 63 pixels.
  const std::string small = encoded(gradient(8, 8), ".jpg");
  REQUIRE_THROWS_WITH(ccvpe::decode_image(small.data(), small.size(), "s.jpg", 63),
                      Contains("s.jpg") && Contains("64 pixels, more than the limit of 63"));
  CHECK(ccvpe::decode_image(small.data(), small.size(), "s.jpg", 64).size() == cv::Size(8, 8));
}

TEST_CASE("hostile images: zero-size, truncated, corrupt and empty files give errors naming the file",
          "[hostile][image]") {
  const TempDir dir;
  const std::string zero_png = dir.file("zero.png", png(0, 7, '\x02', "", zlib("")));
  REQUIRE_THROWS_WITH(ccvpe::read_image(zero_png), Contains(zero_png) && Contains("empty image of 0x7"));

  const std::string full_png = encoded(gradient(32, 32), ".png", {cv::IMWRITE_PNG_COMPRESSION, 0});
  const std::string cut_png = dir.file("cut.png", full_png.substr(0, full_png.size() / 2));
  REQUIRE_THROWS_WITH(ccvpe::read_image(cut_png), Contains(cut_png) && Contains("truncated PNG (chunk IDAT"));
  const std::string header_only = dir.file("header-only.png", full_png.substr(0, 20));
  REQUIRE_THROWS_WITH(ccvpe::read_image(header_only), Contains(header_only) && Contains("truncated PNG header"));
  std::string flipped = full_png;
  flipped[full_png.size() / 2] = char(~flipped[full_png.size() / 2]);  // inside IDAT: its CRC fails
  const std::string bad_crc = dir.file("bad-crc.png", flipped);
  // Checked before libpng sees it (which would print "libpng error: ..." on stderr first).
  REQUIRE_THROWS_WITH(ccvpe::read_image(bad_crc), Contains(bad_crc) && Contains("corrupt PNG (chunk IDAT") &&
                                                       Contains("CRC mismatch"));

  // libjpeg fills a truncated scan with grey and only warns; read_image
  // refuses a JPEG without its end-of-image marker.
  const std::string full_jpg = encoded(gradient(64, 64), ".jpg");
  const std::string cut_jpg = dir.file("cut.jpg", full_jpg.substr(0, full_jpg.size() / 2));
  REQUIRE_THROWS_WITH(ccvpe::read_image(cut_jpg), Contains(cut_jpg) && Contains("truncated JPEG"));
  const std::string no_frame = dir.file("no-frame.jpg", full_jpg.substr(0, 4));
  REQUIRE_THROWS_WITH(ccvpe::read_image(no_frame), Contains(no_frame) && Contains("JPEG"));

  const std::string full_bmp = encoded(gradient(16, 16), ".bmp");
  const std::string cut_bmp = dir.file("cut.bmp", full_bmp.substr(0, full_bmp.size() - 100));
  REQUIRE_THROWS_WITH(ccvpe::read_image(cut_bmp), Contains(cut_bmp) && Contains("BMP"));
  const std::string cut_ppm = dir.file("cut.ppm", "P6\n4 4\n255\n" + std::string(20, 'x'));
  REQUIRE_THROWS_WITH(ccvpe::read_image(cut_ppm), Contains(cut_ppm) && Contains("PNM"));

  const std::string empty = dir.file("empty.png", "");
  REQUIRE_THROWS_WITH(ccvpe::read_image(empty), Contains(empty) && Contains("empty file"));
  const std::string text = dir.file("notes.png", "this is not an image\n");
  REQUIRE_THROWS_WITH(ccvpe::read_image(text), Contains(text) && Contains("not a PNG, JPEG, BMP, TIFF, WebP"));
  const std::string gif = dir.file("anim.gif", "GIF89a\x01\x00\x01\x00");
  REQUIRE_THROWS_WITH(ccvpe::read_image(gif), Contains(gif) && Contains("cannot read image"));
  REQUIRE_THROWS_WITH(ccvpe::read_image(dir.path.string()),
                      Contains(dir.path.string()) && Contains("is a directory"));
  const std::string missing = (dir.path / "missing.png").string();
  REQUIRE_THROWS_WITH(ccvpe::read_image(missing), Contains(missing) && Contains("no such file"));
  REQUIRE_THROWS_WITH(ccvpe::read_image("/dev/null"), Contains("/dev/null") && Contains("not a regular file"));
  // A sparse file one byte over the limit: refused from its size, unread.
  const std::string huge_file = dir.file("huge-file.png", kPngSig);
  fs::resize_file(huge_file, ccvpe::kMaxImageFileBytes + 1);
  REQUIRE_THROWS_WITH(ccvpe::read_image(huge_file), Contains(huge_file) && Contains("1073741825 bytes") &&
                                                        Contains("limit of 1073741824"));
  REQUIRE_THROWS_WITH(ccvpe::decode_image(nullptr, 0, "mem", 100), Contains("mem") && Contains("empty file"));
}

TEST_CASE("hostile images: 1x1, 16-bit, grey, alpha, palette and top-down files convert as documented",
          "[hostile][image]") {
  const TempDir dir;
  // 1x1 through preprocess: every output pixel is the one input pixel.
  const cv::Mat one(1, 1, CV_8UC3, cv::Scalar(10, 200, 30));  // BGR
  const cv::Mat read_one = ccvpe::read_image(dir.file("one.png", encoded(one, ".png")));
  REQUIRE(read_one.size() == cv::Size(1, 1));
  CHECK(read_one.at<cv::Vec3b>(0, 0) == cv::Vec3b(10, 200, 30));
  const ccvpe::Tensor t = ccvpe::preprocess(read_one, 3, 5);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 5; ++x) {
      CHECK(t.at(y, x, 0) == (30.0f / 255.0f - 0.485f) / 0.229f);  // R
      CHECK(t.at(y, x, 2) == (10.0f / 255.0f - 0.406f) / 0.225f);  // B
    }

  // 16-bit: PNG keeps the high byte of each sample (v >> 8: 400 -> 1,
  // 65400 -> 255); TIFF rounds v / 257 (400 -> 2, 65400 -> 254; v / 256
  // would give 255).
  const cv::Mat deep(2, 2, CV_16UC3, cv::Scalar(400, 65400, 1000));
  const cv::Mat read_deep = ccvpe::read_image(dir.file("deep.png", encoded(deep, ".png")));
  REQUIRE(read_deep.type() == CV_8UC3);
  CHECK(read_deep.at<cv::Vec3b>(1, 1) == cv::Vec3b(1, 255, 3));
  const cv::Mat read_deep_tif = ccvpe::read_image(dir.file("deep.tif", encoded(deep, ".tiff")));
  CHECK(read_deep_tif.at<cv::Vec3b>(0, 1) == cv::Vec3b(2, 254, 4));

  // Grey: three equal channels.
  const cv::Mat grey(2, 3, CV_8UC1, cv::Scalar(77));
  const cv::Mat read_grey = ccvpe::read_image(dir.file("grey.png", encoded(grey, ".png")));
  CHECK(read_grey.at<cv::Vec3b>(1, 2) == cv::Vec3b(77, 77, 77));

  // Alpha dropped, not composited: a half-transparent pixel keeps its colour.
  const cv::Mat bgra(2, 2, CV_8UC4, cv::Scalar(10, 20, 30, 128));
  const cv::Mat read_bgra = ccvpe::read_image(dir.file("alpha.png", encoded(bgra, ".png")));
  CHECK(read_bgra.at<cv::Vec3b>(0, 0) == cv::Vec3b(10, 20, 30));

  // Palette (colour type 3): entries 0 red, 1 green, 2 blue; row y, pixel x
  // holds index (x + y) % 3.
  std::string raw;
  for (int y = 0; y < 2; ++y) {
    raw += '\0';
    for (int x = 0; x < 4; ++x) raw += char((x + y) % 3);
  }
  const std::string pal = png(4, 2, '\x03', chunk("PLTE", std::string("\xff\0\0\0\xff\0\0\0\xff", 9)), zlib(raw));
  const cv::Mat read_pal = ccvpe::read_image(dir.file("palette.png", pal));
  REQUIRE(read_pal.size() == cv::Size(4, 2));
  CHECK(read_pal.at<cv::Vec3b>(0, 0) == cv::Vec3b(0, 0, 255));  // red, as BGR
  CHECK(read_pal.at<cv::Vec3b>(0, 1) == cv::Vec3b(0, 255, 0));
  CHECK(read_pal.at<cv::Vec3b>(1, 1) == cv::Vec3b(255, 0, 0));

  // A top-down BMP (negative height): the same picture as the bottom-up one.
  const cv::Mat g = gradient(3, 4);
  std::string bmp = encoded(g, ".bmp");
  const std::string bottom_up = dir.file("up.bmp", bmp);
  bmp.replace(22, 4, le32(static_cast<uint32_t>(-3)));
  const std::size_t pixels = static_cast<std::size_t>(static_cast<unsigned char>(bmp[10]));
  const std::size_t row = 12;  // 4 pixels x 3 bytes, already a multiple of 4
  std::string flipped = bmp.substr(0, pixels);
  for (int y = 2; y >= 0; --y) flipped += bmp.substr(pixels + y * row, row);
  const cv::Mat read_down = ccvpe::read_image(dir.file("down.bmp", flipped));
  CHECK(cv::norm(read_down, g, cv::NORM_INF) == 0);
  CHECK(cv::norm(ccvpe::read_image(bottom_up), g, cv::NORM_INF) == 0);
}

TEST_CASE("hostile images: every format read_image accepts reads its header and decodes", "[hostile][image]") {
  const TempDir dir;
  const cv::Mat g = gradient(5, 7);
  const std::vector<std::pair<std::string, std::string>> files = {
      {"PNG", encoded(g, ".png")},
      {"JPEG", encoded(g, ".jpg")},
      {"JPEG", encoded(g, ".jpg", {cv::IMWRITE_JPEG_PROGRESSIVE, 1})},
      {"BMP", encoded(g, ".bmp")},
      {"TIFF", encoded(g, ".tiff")},
      {"WebP", encoded(g, ".webp", {cv::IMWRITE_WEBP_QUALITY, 101})},
      {"WebP", encoded(g, ".webp", {cv::IMWRITE_WEBP_QUALITY, 50})},
      {"PNM", encoded(g, ".ppm")},
      {"PNM", encoded(g, ".ppm", {cv::IMWRITE_PXM_BINARY, 0})},
  };
  for (const auto& [format, bytes] : files) {
    INFO(format);
    const ccvpe::ImageHeader h = ccvpe::read_image_header(bytes.data(), bytes.size(), "f");
    CHECK(h.format == format);
    CHECK(h.width == 7);
    CHECK(h.height == 5);
    const cv::Mat m = ccvpe::read_image(dir.file("f", bytes));
    CHECK(m.size() == cv::Size(7, 5));
    if (format != "JPEG" && !(format == "WebP" && bytes.find("VP8L") == std::string::npos))
      CHECK(cv::norm(m, g, cv::NORM_INF) == 0);  // the lossless ones
  }
}

TEST_CASE("hostile images: ImageView pixel limit and preprocess output limit", "[hostile][preprocess]") {
  const uint8_t px[4] = {1, 2, 3, 4};
  // 20000 x 20000 passes the per-side limit but not kMaxImagePixels; refused
  // before anything is read from the (4-byte) buffer.
  const ccvpe::ImageView big{px, 20000, 20000, 60000, 3, ccvpe::ImageView::ChannelOrder::RGB};
  REQUIRE_THROWS_WITH(ccvpe::validate(big), Contains("20000x20000") && Contains("268435456 pixels"));
  const ccvpe::ImageView one{px, 1, 1, 3, 3, ccvpe::ImageView::ChannelOrder::RGB};
  REQUIRE_THROWS_WITH(ccvpe::preprocess(one, 20000, 20000), Contains("output size 20000x20000") &&
                                                                 Contains("268435456 pixels"));
}
