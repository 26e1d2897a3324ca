// Implicit GEMM for stride-1, zero-padded convs on wide maps (the decoders'
// 1- and 2-output heads at 512 x 512): per output row and kernel row ky, the
// pixels whose whole window lies inside the map are one product
// [n, KW * Cin] x [KW * Cin, Cout] read straight from the input (in [H, W, C]
// the KW taps of a pixel are KW * Cin contiguous floats, and consecutive
// pixels' windows overlap: A's row stride is Cin). The few border pixels take
// one product per tap. No im2col buffer, which for the 16 -> 1 head at
// 512 x 512 would move 144 floats per output. With <= 4 outputs (B as
// columns, dot products along k) the inner pixels take all kernel rows in
// one product, so each of their sums is folded from the lanes once, not
// once per kernel row.
#include <algorithm>

#include "layer_util.hpp"

namespace ccvpe {

Tensor Conv2d::forward_implicit(const Tensor& x, Context& ctx) const {
  LayerTimer timer(ctx, "conv.implicit", x.shape(), cout_);
  const int64_t h = x.dim(0), w = x.dim(1), ci = cin_, co = cout_;
  const int64_t ho = output_extent(x, 0), wo = output_extent(x, 1);
  Tensor out = Tensor::uninitialized({ho, wo, co});
  ctx.count_flops(2 * ho * wo * co * kh_ * kw_ * ci);
  const PackedMatrix& wt = packed_[0];  // rows (ky, kx, ci)
  const int64_t row_k = kw_ * ci;
  // Outputs [xa, xb) read only columns inside the map.
  const int64_t xa = std::min<int64_t>(wo, pad_.left), xb = std::max(xa, std::min(wo, w + pad_.left - kw_ + 1));
  const kernels::Table& kt = kernels::active();
  const bool columns = PackedMatrix::columns_for(co);  // [Cout][KH * KW * Cin]
  ctx.parallel_for(ho, [&](int64_t y, Scratch&) {
    float* orow = out.data() + y * wo * co;
    // Kernel rows [ky0, ky1) fall inside the map: input rows y - top + ky, one input row apart.
    const int64_t ky0 = std::max<int64_t>(0, pad_.top - y), ky1 = std::min<int64_t>(kh_, h + pad_.top - y);
    const bool inner_at_once = columns && xb > xa && ky1 > ky0;
    for (int64_t xo = 0; xo < wo; ++xo)
      if (!inner_at_once || xo < xa || xo >= xb) std::copy_n(bias_.data(), co, orow + xo * co);
    if (inner_at_once)  // those kernel rows, one product
      kt.gemm_columns_segments(xb - xa, co, ky1 - ky0, row_k,
                               x.data() + ((y - pad_.top + ky0) * w + xa - pad_.left) * ci, w * ci, ci,
                               wt.data() + ky0 * row_k, row_k, kh_ * row_k, bias_.data(), orow + xa * co, co);
    for (int ky = 0; ky < kh_; ++ky) {
      const int64_t iy = y - pad_.top + ky;
      if (iy < 0 || iy >= h) continue;
      const float* in_row = x.data() + iy * w * ci;
      if (xb > xa && !columns)
        wt.multiply(xb - xa, in_row + (xa - pad_.left) * ci, ci, orow + xa * co, co, true, ky * row_k, row_k);
      for (int kx = 0; kx < kw_; ++kx) {
        // border outputs xo read input column xo - left + kx, which must lie in [0, w)
        const int64_t x0 = std::max<int64_t>(0, pad_.left - kx), x1 = std::min<int64_t>(wo, w + pad_.left - kx);
        const int64_t r0 = (static_cast<int64_t>(ky) * kw_ + kx) * ci;
        for (const auto& [s0, s1] : {std::pair{x0, std::min(x1, xa)}, std::pair{std::max(x0, xb), x1}})
          if (s1 > s0) wt.multiply(s1 - s0, in_row + (s0 - pad_.left + kx) * ci, ci, orow + s0 * co, co, true, r0, ci);
      }
    }
    kt.activate(orow, wo * co, detail::act_kind(act_));
  });
  return out;
}

}  // namespace ccvpe
