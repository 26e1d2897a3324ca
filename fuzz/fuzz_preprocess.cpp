// ImageView through preprocess: sizes, strides, channel counts and orders
// from the first bytes, pixels from the rest. The pixel buffer holds exactly
// stride * (h - 1) + w * channels bytes, so AddressSanitizer sees any read
// past the last pixel. Byte 7's top bit switches to raw (mostly invalid)
// sizes, which must give a ccvpe::Error before anything is read.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/preprocess.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size <= 12) return 0;
  static const int kChannels[4] = {1, 3, 4, 2};
  ccvpe::ImageView v;
  v.channels = kChannels[data[2] % 4];
  v.order = (data[3] & 1) ? ccvpe::ImageView::ChannelOrder::BGR : ccvpe::ImageView::ChannelOrder::RGB;
  int out_h = 1 + data[5] % 64, out_w = 1 + data[6] % 64;
  const bool raw = data[7] & 0x80;
  if (raw) {
    int8_t s[5];
    std::memcpy(s, data + 8, 4);
    s[4] = static_cast<int8_t>(data[4]);
    v.width = s[0];
    v.height = s[1];
    out_h = s[2];
    out_w = s[3];
    v.row_stride_bytes = static_cast<std::ptrdiff_t>(v.width) * v.channels + s[4];
  } else {
    v.width = 1 + data[0] % 48;
    v.height = 1 + data[1] % 48;
    v.row_stride_bytes = static_cast<std::ptrdiff_t>(v.width) * v.channels + data[4] % 8;
  }
  std::vector<uint8_t> pixels;
  if (v.width > 0 && v.height > 0 && v.row_stride_bytes > 0) {
    pixels.resize(static_cast<std::size_t>(v.row_stride_bytes) * (v.height - 1) +
                  static_cast<std::size_t>(v.width) * std::max(v.channels, 1));
    for (std::size_t i = 0; i < pixels.size(); ++i) pixels[i] = data[12 + i % (size - 12)];
  }
  v.data = pixels.empty() ? nullptr : pixels.data();
  try {
    const ccvpe::Tensor t = ccvpe::preprocess(v, out_h, out_w);
    if (t.size() != int64_t{out_h} * out_w * 3) std::abort();
    for (int64_t i = 0; i < t.size(); ++i)
      if (!std::isfinite(t.data()[i])) std::abort();
  } catch (const ccvpe::Error&) {
  }
  return 0;
}
