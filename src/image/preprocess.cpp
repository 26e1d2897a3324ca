// Pillow-exact bilinear resize and torchvision normalisation; see
// include/ccvpe/preprocess.hpp and docs/reference.md section 8.
#include "ccvpe/preprocess.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "ccvpe/error.hpp"

namespace ccvpe {
namespace {

constexpr int kPrecisionBits = 32 - 8 - 2;  // Pillow's PRECISION_BITS

// Pillow's precompute_coeffs + normalize_coeffs_8bpc for the bilinear filter
// (support 1) over a whole axis (box [0, in_size)).
struct AxisCoeffs {
  int ksize = 0;
  std::vector<int> first;   // first input index of each output
  std::vector<int> count;   // number of taps of each output
  std::vector<int32_t> k;   // out_size x ksize fixed-point weights
};

double bilinear_filter(double x) {
  if (x < 0.0) x = -x;
  if (x < 1.0) return 1.0 - x;
  return 0.0;
}

AxisCoeffs precompute_coeffs(int in_size, int out_size) {
  AxisCoeffs c;
  // (double)(in1 - in0) / outSize with float box ends 0 and in_size.
  const double scale = static_cast<double>(static_cast<float>(in_size) - 0.0f) / out_size;
  const double filterscale = scale < 1.0 ? 1.0 : scale;
  const double support = 1.0 * filterscale;
  c.ksize = static_cast<int>(std::ceil(support)) * 2 + 1;
  c.first.resize(static_cast<std::size_t>(out_size));
  c.count.resize(static_cast<std::size_t>(out_size));
  c.k.assign(static_cast<std::size_t>(out_size) * c.ksize, 0);
  std::vector<double> w(static_cast<std::size_t>(c.ksize));
  for (int xx = 0; xx < out_size; ++xx) {
    const double center = 0.0 + (xx + 0.5) * scale;
    double ww = 0.0;
    const double ss = 1.0 / filterscale;
    int xmin = static_cast<int>(center - support + 0.5);
    if (xmin < 0) xmin = 0;
    int xmax = static_cast<int>(center + support + 0.5);
    if (xmax > in_size) xmax = in_size;
    xmax -= xmin;
    for (int x = 0; x < xmax; ++x) {
      const double v = bilinear_filter((x + xmin - center + 0.5) * ss);
      w[static_cast<std::size_t>(x)] = v;
      ww += v;
    }
    int32_t* k = &c.k[static_cast<std::size_t>(xx) * c.ksize];
    for (int x = 0; x < xmax; ++x) {
      double v = w[static_cast<std::size_t>(x)];
      if (ww != 0.0) v /= ww;
      k[x] = v < 0 ? static_cast<int32_t>(-0.5 + v * (1 << kPrecisionBits))
                   : static_cast<int32_t>(0.5 + v * (1 << kPrecisionBits));
    }
    c.first[static_cast<std::size_t>(xx)] = xmin;
    c.count[static_cast<std::size_t>(xx)] = xmax;
  }
  return c;
}

inline uint8_t clip8(int32_t v) {
  v >>= kPrecisionBits;  // arithmetic shift: floor, as Pillow
  return static_cast<uint8_t>(v < 0 ? 0 : (v > 255 ? 255 : v));
}

// Offsets of R, G, B inside one source pixel.
struct ChannelMap {
  int r, g, b;
};

ChannelMap channel_map(const ImageView& im) {
  if (im.channels == 1) return {0, 0, 0};
  if (im.order == ImageView::ChannelOrder::BGR) return {2, 1, 0};
  return {0, 1, 2};
}

// Horizontal pass over source rows [y0, y1) into packed RGB rows of out_w.
template <int C>
void horizontal_pass(const ImageView& im, int y0, int y1, const AxisCoeffs& cx, int out_w, uint8_t* dst) {
  const ChannelMap m = channel_map(im);
  const int r = m.r, g = m.g, b = m.b;
  for (int y = y0; y < y1; ++y) {
    const uint8_t* row = im.data + static_cast<std::ptrdiff_t>(y) * im.row_stride_bytes;
    uint8_t* out = dst + static_cast<std::size_t>(y - y0) * out_w * 3;
    for (int xx = 0; xx < out_w; ++xx) {
      const int32_t* k = &cx.k[static_cast<std::size_t>(xx) * cx.ksize];
      const int n = cx.count[static_cast<std::size_t>(xx)];
      const uint8_t* p = row + static_cast<std::ptrdiff_t>(cx.first[static_cast<std::size_t>(xx)]) * C;
      int32_t s0 = 1 << (kPrecisionBits - 1), s1 = s0, s2 = s0;
      for (int x = 0; x < n; ++x, p += C) {
        s0 += p[r] * k[x];
        s1 += p[g] * k[x];
        s2 += p[b] * k[x];
      }
      out[3 * xx + 0] = clip8(s0);
      out[3 * xx + 1] = clip8(s1);
      out[3 * xx + 2] = clip8(s2);
    }
  }
}

#if defined(__x86_64__)
// The same sums with one pixel's channels in the lanes of one vector (the
// integer arithmetic is identical, so is the result). A 3-channel pixel is
// loaded as 4 bytes; the last pixel of a row is added in scalar code so that
// nothing past the row is read. Compiled for SSE4.1 by attribute and run when
// the CPU has it: a function of this file alone, so no SSE4.1 code can be
// shared with the baseline build through an inline symbol.
bool cpu_has_sse41() {
  static const bool has = __builtin_cpu_supports("sse4.1");
  return has;
}

template <int C>
__attribute__((target("sse4.1"))) void horizontal_pass_sse(const ImageView& im, int y0, int y1, const AxisCoeffs& cx, int out_w, uint8_t* dst) {
  static_assert(C == 3 || C == 4, "3 or 4 channels");
  const ChannelMap m = channel_map(im);
  const __m128i bias = _mm_set1_epi32(1 << (kPrecisionBits - 1));
  for (int y = y0; y < y1; ++y) {
    const uint8_t* row = im.data + static_cast<std::ptrdiff_t>(y) * im.row_stride_bytes;
    uint8_t* out = dst + static_cast<std::size_t>(y - y0) * out_w * 3;
    for (int xx = 0; xx < out_w; ++xx) {
      const int32_t* k = &cx.k[static_cast<std::size_t>(xx) * cx.ksize];
      const int first = cx.first[static_cast<std::size_t>(xx)];
      const int n = cx.count[static_cast<std::size_t>(xx)];
      const int nv = (C == 3 && first + n == im.width) ? n - 1 : n;
      const uint8_t* p = row + static_cast<std::ptrdiff_t>(first) * C;
      __m128i acc = bias;
      for (int x = 0; x < nv; ++x) {
        int32_t bytes;
        std::memcpy(&bytes, p + x * C, 4);
        const __m128i px = _mm_cvtepu8_epi32(_mm_cvtsi32_si128(bytes));
        acc = _mm_add_epi32(acc, _mm_mullo_epi32(px, _mm_set1_epi32(k[x])));
      }
      alignas(16) int32_t s[4];
      _mm_store_si128(reinterpret_cast<__m128i*>(s), acc);
      if (nv < n) {
        const uint8_t* q = p + nv * C;
        s[0] += q[0] * k[nv];
        s[1] += q[1] * k[nv];
        s[2] += q[2] * k[nv];
      }
      out[3 * xx + 0] = clip8(s[m.r]);
      out[3 * xx + 1] = clip8(s[m.g]);
      out[3 * xx + 2] = clip8(s[m.b]);
    }
  }
}
#endif

void horizontal(const ImageView& im, int y0, int y1, const AxisCoeffs& cx, int out_w, uint8_t* dst) {
#if defined(__x86_64__)
  if (im.channels != 1 && cpu_has_sse41()) {
    if (im.channels == 3) return horizontal_pass_sse<3>(im, y0, y1, cx, out_w, dst);
    return horizontal_pass_sse<4>(im, y0, y1, cx, out_w, dst);
  }
#endif
  switch (im.channels) {
    case 1: horizontal_pass<1>(im, y0, y1, cx, out_w, dst); break;
    case 3: horizontal_pass<3>(im, y0, y1, cx, out_w, dst); break;
    default: horizontal_pass<4>(im, y0, y1, cx, out_w, dst); break;
  }
}

// Source rows [y0, y1) as packed RGB.
template <int C>
void convert_rows(const ImageView& im, int y0, int y1, uint8_t* dst) {
  const ChannelMap m = channel_map(im);
  for (int y = y0; y < y1; ++y) {
    const uint8_t* p = im.data + static_cast<std::ptrdiff_t>(y) * im.row_stride_bytes;
    uint8_t* out = dst + static_cast<std::size_t>(y - y0) * im.width * 3;
    for (int x = 0; x < im.width; ++x, p += C) {
      out[3 * x + 0] = p[m.r];
      out[3 * x + 1] = p[m.g];
      out[3 * x + 2] = p[m.b];
    }
  }
}

void convert(const ImageView& im, int y0, int y1, uint8_t* dst) {
  switch (im.channels) {
    case 1: convert_rows<1>(im, y0, y1, dst); break;
    case 3: convert_rows<3>(im, y0, y1, dst); break;
    default: convert_rows<4>(im, y0, y1, dst); break;
  }
}

// Vertical pass over packed rows (row_bytes each, holding source rows from
// `base` on) into out_h packed rows.
void vertical_pass(const uint8_t* src, std::size_t row_bytes, int base, const AxisCoeffs& cy, int out_h,
                   uint8_t* dst) {
  std::vector<int32_t> acc(row_bytes);
  for (int yy = 0; yy < out_h; ++yy) {
    const int32_t* k = &cy.k[static_cast<std::size_t>(yy) * cy.ksize];
    const int n = cy.count[static_cast<std::size_t>(yy)];
    const int y0 = cy.first[static_cast<std::size_t>(yy)] - base;
    std::fill(acc.begin(), acc.end(), 1 << (kPrecisionBits - 1));
    int32_t* a = acc.data();
    for (int y = 0; y < n; ++y) {
      const uint8_t* row = src + static_cast<std::size_t>(y0 + y) * row_bytes;
      const int32_t ky = k[y];
      for (std::size_t i = 0; i < row_bytes; ++i) a[i] += static_cast<int32_t>(row[i]) * ky;
    }
    uint8_t* out = dst + static_cast<std::size_t>(yy) * row_bytes;
    for (std::size_t i = 0; i < row_bytes; ++i) out[i] = clip8(a[i]);
  }
}

void check_out_size(int out_h, int out_w) {
  if (out_h < 1 || out_w < 1 || out_h > kMaxImageSide || out_w > kMaxImageSide)
    throw Error("resize: output size " + std::to_string(out_h) + "x" + std::to_string(out_w) +
                " (HxW) is outside [1, " + std::to_string(kMaxImageSide) + "] per side");
  if (int64_t{out_h} * out_w > kMaxImagePixels)
    throw Error("resize: output size " + std::to_string(out_h) + "x" + std::to_string(out_w) + " (HxW) exceeds " +
                std::to_string(kMaxImagePixels) + " pixels");
}

}  // namespace

void validate(const ImageView& im) {
  const std::string size = std::to_string(im.width) + "x" + std::to_string(im.height) + " (WxH)";
  if (im.width <= 0 || im.height <= 0) throw Error("image: empty image, size " + size);
  if (im.width > kMaxImageSide || im.height > kMaxImageSide)
    throw Error("image: size " + size + " exceeds " + std::to_string(kMaxImageSide) + " pixels per side");
  if (int64_t{im.width} * im.height > kMaxImagePixels)
    throw Error("image: size " + size + " exceeds " + std::to_string(kMaxImagePixels) + " pixels");
  if (im.channels != 1 && im.channels != 3 && im.channels != 4)
    throw Error("image: " + std::to_string(im.channels) + " channels; 1 (grey), 3 (RGB/BGR) or 4 (RGBA/BGRA) expected");
  if (!im.data) throw Error("image: null pixel data for size " + size);
  if (im.row_stride_bytes < static_cast<std::ptrdiff_t>(im.width) * im.channels)
    throw Error("image: row stride " + std::to_string(im.row_stride_bytes) + " bytes is less than width x channels = " +
                std::to_string(static_cast<std::ptrdiff_t>(im.width) * im.channels));
}

ImageView view_of(const RgbImage& image) {
  return ImageView{image.data.data(), image.width, image.height, static_cast<std::ptrdiff_t>(image.width) * 3, 3,
                   ImageView::ChannelOrder::RGB};
}

RgbImage to_rgb(const ImageView& im) {
  validate(im);
  RgbImage out;
  out.width = im.width;
  out.height = im.height;
  out.data.resize(static_cast<std::size_t>(im.width) * im.height * 3);
  convert(im, 0, im.height, out.data.data());
  return out;
}

RgbImage resize_bilinear_pil(const ImageView& im, int out_h, int out_w) {
  validate(im);
  check_out_size(out_h, out_w);
  const bool need_h = out_w != im.width;
  const bool need_v = out_h != im.height;
  if (!need_h && !need_v) return to_rgb(im);

  RgbImage out;
  out.width = out_w;
  out.height = out_h;
  out.data.resize(static_cast<std::size_t>(out_w) * out_h * 3);

  if (!need_v) {  // horizontal only: every row
    horizontal(im, 0, im.height, precompute_coeffs(im.width, out_w), out_w, out.data.data());
    return out;
  }
  const AxisCoeffs cy = precompute_coeffs(im.height, out_h);
  // Source rows the vertical pass reads.
  const int y_first = cy.first.front();
  const int y_last = cy.first.back() + cy.count.back();
  std::vector<uint8_t> tmp;
  if (need_h) {
    tmp.resize(static_cast<std::size_t>(y_last - y_first) * out_w * 3);
    horizontal(im, y_first, y_last, precompute_coeffs(im.width, out_w), out_w, tmp.data());
  } else {
    tmp.resize(static_cast<std::size_t>(y_last - y_first) * im.width * 3);
    convert(im, y_first, y_last, tmp.data());
  }
  vertical_pass(tmp.data(), static_cast<std::size_t>(out_w) * 3, y_first, cy, out_h, out.data.data());
  return out;
}

Tensor to_network_input(const uint8_t* rgb, int h, int w, const std::array<float, 3>& mean,
                        const std::array<float, 3>& std) {
  if (h < 1 || w < 1 || h > kMaxImageSide || w > kMaxImageSide)
    throw Error("to_network_input: size " + std::to_string(h) + "x" + std::to_string(w) + " (HxW) is outside [1, " +
                std::to_string(kMaxImageSide) + "] per side");
  if (!rgb) throw Error("to_network_input: null pixel data");
  for (int c = 0; c < 3; ++c)
    if (!(std[static_cast<std::size_t>(c)] != 0.0f) || !std::isfinite(std[static_cast<std::size_t>(c)]) ||
        !std::isfinite(mean[static_cast<std::size_t>(c)]))
      throw Error("to_network_input: mean/std of channel " + std::to_string(c) + " must be finite with std != 0");
  // The 256 possible values per channel, each computed as torch does:
  // ToTensor: float(v) / 255 (float32 division); Normalize: sub, then div.
  float lut[3][256];
  for (int c = 0; c < 3; ++c)
    for (int v = 0; v < 256; ++v) {
      volatile float x = static_cast<float>(v) / 255.0f;  // keep the float32 steps separate
      volatile float d = x - mean[static_cast<std::size_t>(c)];
      lut[c][v] = d / std[static_cast<std::size_t>(c)];
    }
  Tensor t({h, w, 3});
  float* o = t.data();
  const std::size_t n = static_cast<std::size_t>(h) * w;
  for (std::size_t i = 0; i < n; ++i) {
    o[3 * i + 0] = lut[0][rgb[3 * i + 0]];
    o[3 * i + 1] = lut[1][rgb[3 * i + 1]];
    o[3 * i + 2] = lut[2][rgb[3 * i + 2]];
  }
  return t;
}

Tensor to_network_input(const RgbImage& rgb, const std::array<float, 3>& mean, const std::array<float, 3>& std) {
  if (rgb.data.size() != static_cast<std::size_t>(std::max(rgb.width, 0)) * std::max(rgb.height, 0) * 3)
    throw Error("to_network_input: RgbImage of " + std::to_string(rgb.width) + "x" + std::to_string(rgb.height) +
                " (WxH) holds " + std::to_string(rgb.data.size()) + " bytes, not width x height x 3");
  return to_network_input(rgb.data.data(), rgb.height, rgb.width, mean, std);
}

Tensor preprocess(const ImageView& image, int out_h, int out_w, const std::array<float, 3>& mean,
                  const std::array<float, 3>& std) {
  return to_network_input(resize_bilinear_pil(image, out_h, out_w), mean, std);
}

}  // namespace ccvpe
