// Writes the seed corpus of the fuzz targets: a few small valid inputs each,
// made with the library's own writers and OpenCV's encoders.
// Usage: ccvpe-fuzz-seeds CORPUS_DIR (fuzz/corpus; the two .npz fixtures of
// tests/data/npz were copied to corpus/npz by hand).
#include <zlib.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "ccvpe/npy.hpp"
#include "npz_writer.hpp"
#include "ccvpe/family.hpp"

namespace {

std::string root;

void write(const std::string& rel, const std::string& bytes) {
  const std::filesystem::path p = std::filesystem::path(root) / rel;
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << bytes;
}

std::string path(const std::string& rel) {
  const std::filesystem::path p = std::filesystem::path(root) / rel;
  std::filesystem::create_directories(p.parent_path());
  return p.string();
}

void encode(const std::string& rel, const cv::Mat& m, const std::string& ext, std::vector<int> params = {}) {
  std::vector<uchar> buf;
  if (!cv::imencode(ext, m, buf, params)) throw std::runtime_error("cannot encode " + rel);
  write(rel, std::string(buf.begin(), buf.end()));
}

std::string be32(uint32_t v) {
  return {char(v >> 24), char(v >> 16), char(v >> 8), char(v)};
}

std::string png_chunk(const std::string& type, const std::string& body) {
  const std::string tb = type + body;
  return be32(static_cast<uint32_t>(body.size())) + tb +
         be32(static_cast<uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(tb.data()), static_cast<uInt>(tb.size()))));
}

// A 4x2 palette PNG (colour type 3, 8 bits, 3 palette entries): OpenCV
// cannot write one.
std::string palette_png() {
  std::string raw;
  for (int y = 0; y < 2; ++y) {
    raw += '\0';  // filter None
    for (int x = 0; x < 4; ++x) raw += char((x + y) % 3);
  }
  uLongf n = compressBound(raw.size());
  std::string z(n, '\0');
  compress(reinterpret_cast<Bytef*>(&z[0]), &n, reinterpret_cast<const Bytef*>(raw.data()), raw.size());
  z.resize(n);
  return std::string("\x89PNG\r\n\x1a\n", 8) + png_chunk("IHDR", be32(4) + be32(2) + std::string("\x08\x03\0\0\0", 5)) +
         png_chunk("PLTE", std::string("\xff\0\0\0\xff\0\0\0\xff", 9)) + png_chunk("IDAT", z) + png_chunk("IEND", "");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s CORPUS_DIR\n", argv[0]);
    return 2;
  }
  root = argv[1];

  const std::vector<float> six = {1, -2, 0.5f, 3, 4.25f, -0.125f};
  ccvpe::write_model_file(path("weights/vigor-two.ccvpe"), ccvpe::default_config(ccvpe::Family::Vigor),
                           {{"a", {2, 3}, six.data(), false}, {"b", {4}, six.data(), true}});
  ccvpe::write_model_file(path("weights/kitti-none.ccvpe"), ccvpe::default_config(ccvpe::Family::Kitti), {});
  ccvpe::write_model_file(path("weights/oxford-one.ccvpe"), ccvpe::default_config(ccvpe::Family::Oxford),
                           {{"sat_feature_to_descriptors.1.bias", {6}, six.data(), false}});

  ccvpe::write_npy(path("npy/scalar.npy"), six.data(), {});
  ccvpe::write_npy(path("npy/vector.npy"), six.data(), {6});
  ccvpe::write_npy(path("npy/matrix.npy"), six.data(), {2, 1, 3});
  const std::vector<int64_t> counts = {0, 7, -3};
  ccvpe::write_npz(path("npz/small.npz"), {{"w", {2, 3}, ccvpe::NpyDtype::Float32, six.data()},
                                           {"n", {3}, ccvpe::NpyDtype::Int64, counts.data()}});

  write("geo/world.pgw", std::string("\0", 1) + "0.2\n0\n0\n-0.2\n500000.1\n5300000.1\n");
  write("geo/world-crlf.jgw", std::string("\0", 1) + "  0.5\r\n0.0\r\n\r\n0.0\r\n-0.5\r\n691000\r\n5334000\r\n");
  write("geo/tile", "\x01" "48.137,11.575,19,2");
  write("geo/tile-noscale", "\x01" "-33.9,151.2,17");
  write("geo/latlon", "\x02" "40.7580,-73.9855");
  write("geo/utm", "\x03" "32N");
  write("geo/utm-south", "\x03" "56 South");

  write("csv/pairs.csv", "ground,aerial,lat,lon\n# comment\ng1.png,a1.png,48.1,11.5\n\"g,2.png\",\"a\"\"2.png\",-1e-3,  7 \n");
  write("csv/frames.csv", "frame,heading,gnss_lat\r\n0,90.5,\r\n1,-12,48.0\r\n\r\n");

  cv::Mat bgr(2, 3, CV_8UC3);
  for (int i = 0; i < 18; ++i) bgr.data[i] = static_cast<uchar>(i * 13);
  cv::Mat grey(3, 2, CV_8UC1, cv::Scalar(77));
  cv::Mat bgra(2, 2, CV_8UC4, cv::Scalar(10, 20, 30, 128));
  cv::Mat deep(2, 2, CV_16UC3, cv::Scalar(1000, 40000, 65535));
  encode("image/bgr.png", bgr, ".png");
  encode("image/grey.png", grey, ".png");
  encode("image/alpha.png", bgra, ".png");
  encode("image/16bit.png", deep, ".png");
  write("image/palette.png", palette_png());
  encode("image/bgr.jpg", bgr, ".jpg");
  encode("image/progressive.jpg", grey, ".jpg", {cv::IMWRITE_JPEG_PROGRESSIVE, 1});
  encode("image/bgr.bmp", bgr, ".bmp");
  encode("image/bgr.tif", bgr, ".tiff");
  encode("image/16bit.tif", deep, ".tiff");
  encode("image/lossy.webp", bgr, ".webp", {cv::IMWRITE_WEBP_QUALITY, 80});
  encode("image/lossless.webp", bgra, ".webp", {cv::IMWRITE_WEBP_QUALITY, 101});
  encode("image/bgr.ppm", bgr, ".ppm");
  encode("image/grey.pgm", grey, ".pgm", {cv::IMWRITE_PXM_BINARY, 0});

  std::string px;
  for (int i = 0; i < 96; ++i) px += char(i * 37 + 11);
  write("preprocess/rgb-5x4-to-9x3", std::string("\x04\x03\x01\x00\x02\x02\x08\x00", 8) + std::string(4, '\0') + px);
  write("preprocess/grey-stride", std::string("\x06\x02\x00\x01\x05\x10\x01\x00", 8) + std::string(4, '\0') + px);
  write("preprocess/bgra-down", std::string("\x2f\x20\x02\x01\x00\x03\x04\x00", 8) + std::string(4, '\0') + px);
  write("preprocess/raw-sizes", std::string("\x00\x00\x01\x00\xfe\x00\x00\x80\x05\x07\xfc\x09", 12) + px);
  return 0;
}
