// Image files and OpenCV images: the header sniffing that sizes a file before
// it is decoded, decoding with OpenCV, and views of cv::Mat for preprocess.hpp.
// The model and runtime layers take ImageView only; this is the image layer.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

#include "ccvpe/preprocess.hpp"

namespace ccvpe {

// OpenCV images: CV_8UC3 (BGR), CV_8UC1 (grey) or CV_8UC4 (BGRA), any row
// stride. Other depths (16-bit, float) and channel counts are refused with
// a ccvpe::Error; convert them yourself if that is what you mean.
ImageView view_of(const cv::Mat& image);
Tensor preprocess(const cv::Mat& image, int out_h, int out_w,
                  const std::array<float, 3>& mean = kImageNetMean,
                  const std::array<float, 3>& std = kImageNetStd);

// The format and size an image file's header declares, read without
// decoding: PNG (IHDR), JPEG (the first SOFn frame header), BMP (info or
// core header; a negative, top-down height counts as its magnitude), TIFF and
// BigTIFF (first IFD, both byte orders), WebP (VP8, VP8L or VP8X) and
// PBM/PGM/PPM (P1..P6). These are the formats read_image decodes; anything
// else, a truncated header, a zero side or a side above kMaxImageSide is a
// ccvpe::Error naming `what` (the file) and the problem.
struct ImageHeader {
  std::string format;  // "PNG", "JPEG", "BMP", "TIFF", "WebP", "PNM"
  int width = 0;
  int height = 0;
};
ImageHeader read_image_header(const void* bytes, std::size_t size, const std::string& what);

// Decodes an in-memory image file as read_image does: the header is checked
// first (read_image_header, then width x height <= max_pixels), and only then
// does cv::imdecode run. A decoder failure (corrupt or truncated data) or a
// decoded size other than the header's is a ccvpe::Error naming `what`.
cv::Mat decode_image(const void* bytes, std::size_t size, const std::string& what,
                     std::int64_t max_pixels = kMaxImagePixels);

// Loads an image file as 8-bit BGR: the whole file is read (a regular file of
// 1 .. kMaxImageFileBytes bytes), then decode_image with cv::imdecode(
// IMREAD_COLOR | IMREAD_IGNORE_ORIENTATION). Documented conversions: grey
// and palette images become three equal / expanded channels, alpha is
// dropped, and EXIF orientation is NOT applied, matching PIL's
// Image.open(path).convert('RGB') that the reference uses; 16-bit samples are
// reduced to 8 bits by OpenCV, PNG keeping the high byte (v >> 8), TIFF
// rounding v / 257 (PIL does it differently); JPEG decoders may differ from
// Pillow's libjpeg by a grey level. A JPEG without its end-of-image marker
// (truncated: libjpeg would fill it with grey) is refused.
// Throws ccvpe::Error "PATH: cannot read image: ..." when the file is missing,
// a directory or other non-regular file, empty, too large, of another format,
// declares more than kMaxImagePixels pixels, or does not decode.
cv::Mat read_image(const std::string& path);

// The header of an image file (read_image_header) without decoding it: the
// first MiB is read (the whole file where a JPEG's frame header lies further
// in); the same checks as read_image up to the decoder (a regular file of 1 ..
// kMaxImageFileBytes bytes, a known format, at most kMaxImagePixels pixels).
// For checking a list of images before a long run.
ImageHeader read_image_file_header(const std::string& path);

}  // namespace ccvpe
