// Image preprocessing exactly as the reference trains and evaluates
// (docs/reference.md section 8): torchvision Resize([H, W]) on a PIL RGB image (Pillow's
// antialiased bilinear resampling, bit-exact to Pillow 9.4's ImagingResample),
// ToTensor (uint8 / 255 in float32) and Normalize ((x - mean) / std in float32).
//
// Input images are 8-bit, given as an ImageView:
//   3 channels  RGB or BGR (BGR is OpenCV's cv::imread order);
//   1 channel   grey, replicated to R = G = B (what PIL's convert('RGB') does);
//   4 channels  RGBA or BGRA, alpha dropped without compositing (also what
//               PIL's convert('RGB') does).
// Sizes are (height, width) everywhere in this API, as torchvision's Resize.
// Each side of an input or output image must lie in [1, kMaxImageSide] and
// its pixel count must not exceed kMaxImagePixels.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "ccvpe/tensor.hpp"

namespace ccvpe {

constexpr int kMaxImageSide = 1 << 16;
// 2^28 = 268 megapixels (768 MiB as 8-bit BGR): a 16384 x 16384 orthophoto
// for --map fits; a header claiming more is refused before decoding.
constexpr std::int64_t kMaxImagePixels = std::int64_t{1} << 28;
// Image files larger than this (4 bytes per pixel at the pixel limit, an
// uncompressed 8-bit BGRA file of the largest size) are refused before they
// are read; read_image holds the whole file in memory while decoding.
constexpr std::uint64_t kMaxImageFileBytes = std::uint64_t{1} << 30;

// ImageNet statistics the reference normalises with (as float32).
constexpr std::array<float, 3> kImageNetMean = {0.485f, 0.456f, 0.406f};
constexpr std::array<float, 3> kImageNetStd = {0.229f, 0.224f, 0.225f};

// A non-owning view of an 8-bit interleaved image. Row y starts at
// data + y * row_stride_bytes; row_stride_bytes >= width * channels.
struct ImageView {
  enum class ChannelOrder { RGB, BGR };  // for 3 and 4 channels; ignored for 1

  const uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  std::ptrdiff_t row_stride_bytes = 0;
  int channels = 3;  // 1, 3 or 4
  ChannelOrder order = ChannelOrder::RGB;
};

// A packed 8-bit RGB image: pixel (y, x) channel c at data[(y * width + x) * 3 + c].
struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> data;

  uint8_t at(int y, int x, int c) const { return data[(static_cast<std::size_t>(y) * width + x) * 3 + c]; }
};

// Throws ccvpe::Error when the view is unusable (null data, a side outside
// [1, kMaxImageSide], more than kMaxImagePixels pixels, channels not 1/3/4,
// a stride below width * channels).
void validate(const ImageView& image);

// A view of a packed RGB image (which must outlive it).
ImageView view_of(const RgbImage& image);

// The view converted to packed RGB (grey replicated, alpha dropped).
RgbImage to_rgb(const ImageView& image);

// Pillow's Image.resize((out_w, out_h), Image.BILINEAR) of the image as RGB,
// bit for bit (Pillow 9.4, reducing_gap None, as torchvision calls it).
// An axis that keeps its size is not resampled; equal sizes give a copy.
RgbImage resize_bilinear_pil(const ImageView& image, int out_h, int out_w);

// ToTensor + Normalize of a packed RGB image of h x w pixels:
// out(y, x, c) = (float(v) / 255.0f - mean[c]) / std[c], each step in
// float32 as torch computes it. Returns a [h, w, 3] (HWC) tensor.
Tensor to_network_input(const uint8_t* rgb, int h, int w, const std::array<float, 3>& mean,
                        const std::array<float, 3>& std);
Tensor to_network_input(const RgbImage& rgb, const std::array<float, 3>& mean, const std::array<float, 3>& std);

// Resize to out_h x out_w, then normalise: the network input, [out_h, out_w, 3].
Tensor preprocess(const ImageView& image, int out_h, int out_w,
                  const std::array<float, 3>& mean = kImageNetMean,
                  const std::array<float, 3>& std = kImageNetStd);

}  // namespace ccvpe
