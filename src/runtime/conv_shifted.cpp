// Narrower stride-1, zero-padded convs (no layer of the three model families
// since conv6 went to Winograd; kept for the layer set's shapes): one GEMM
// per tap on a zero-padded copy of a band of input rows, with no im2col
// buffer. In the copy, rows are Wp = W + left + right pixels wide; output
// (y, x) at flat index y * Wp + x reads padded pixel (y + ky, x + kx) at flat
// index y * Wp + x + ky * Wp + kx, so tap (ky, kx) is one
// [R * Wp, Cin] x [Cin, Cout] product on a contiguous window of the copy. The
// Wp - Wo columns past each output row are computed and dropped.
#include <algorithm>

#include "layer_util.hpp"

namespace ccvpe {

Tensor Conv2d::forward_shifted(const Tensor& x, Context& ctx) const {
  LayerTimer timer(ctx, "conv.shifted", x.shape(), cout_);
  const int64_t h = x.dim(0), w = x.dim(1), ci = cin_, co = cout_;
  const int64_t ho = output_extent(x, 0), wo = output_extent(x, 1);
  const int64_t wp = w + pad_.left + pad_.right;
  Tensor out = Tensor::uninitialized({ho, wo, co});
  ctx.count_flops(2 * ho * wo * co * kh_ * kw_ * ci);
  // Bands of >= 2048 padded pixels, so each tap's weights stream once for a
  // small map (e.g. 16 x 16, 1344 -> 640); threads share out blocks of 256
  // output channels as well. Neither split depends on the thread count.
  const int64_t rows = std::min(ho, (2048 + wp - 1) / wp), bands = (ho + rows - 1) / rows;
  constexpr int64_t kColumns = 256;  // a multiple of the packed panels' 32
  const int64_t col_blocks = (co + kColumns - 1) / kColumns;
  const PackedMatrix& wt = packed_[0];
  const kernels::Table& kt = kernels::active();
  ctx.parallel_for(bands * col_blocks, [&](int64_t job, Scratch& scratch) {
    const int64_t y0 = job / col_blocks * rows, y1 = std::min(ho, y0 + rows), n = (y1 - y0) * wp;
    const int64_t c0 = job % col_blocks * kColumns, nc = std::min(kColumns, co - c0);
    // Padded rows y0 .. y1 + kh - 1, one more for the dropped columns' reads
    // past the band's last row; then the band's [n, nc] products.
    const int64_t in_rows = y1 - y0 + kh_;
    float* padded = scratch.floats(static_cast<std::size_t>(in_rows * wp * ci + n * nc));
    float* prod = padded + in_rows * wp * ci;
    for (int64_t r = 0; r < in_rows; ++r) {
      float* dst = padded + r * wp * ci;
      const int64_t iy = y0 + r - pad_.top;
      if (iy < 0 || iy >= h) {
        std::fill_n(dst, wp * ci, 0.0f);
        continue;
      }
      std::fill_n(dst, pad_.left * ci, 0.0f);
      std::copy_n(x.data() + iy * w * ci, w * ci, dst + pad_.left * ci);
      std::fill_n(dst + (pad_.left + w) * ci, pad_.right * ci, 0.0f);
    }
    for (int ky = 0; ky < kh_; ++ky)
      for (int kx = 0; kx < kw_; ++kx)
        wt.multiply(n, padded + (ky * wp + kx) * ci, ci, prod, nc, ky + kx > 0,
                    (static_cast<int64_t>(ky) * kw_ + kx) * ci, ci, c0, nc);
    for (int64_t y = y0; y < y1; ++y) {
      float* orow = out.data() + y * wo * co + c0;
      for (int64_t xo = 0; xo < wo; ++xo) std::copy_n(prod + ((y - y0) * wp + xo) * nc, nc, orow + xo * co);
      kt.bias_activate(orow, wo, co, nc, bias_.data() + c0, detail::act_kind(act_));
    }
  });
  return out;
}

}  // namespace ccvpe
