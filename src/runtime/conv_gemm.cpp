// 1x1 convs as one GEMM per row tile, everything else (strided, grouped,
// circularly padded) as im2col over row tiles + one GEMM per tile and group.
#include <algorithm>

#include "layer_util.hpp"

namespace ccvpe {

Tensor Conv2d::forward_gemm(const Tensor& x, Context& ctx) const {
  const int64_t h = x.dim(0), w = x.dim(1);
  const int64_t ho = output_extent(x, 0), wo = output_extent(x, 1);
  const int64_t cin_g = cin_ / groups_, cout_g = cout_ / groups_;
  const int64_t k = static_cast<int64_t>(kh_) * kw_ * cin_g;
  const bool pointwise = this->pointwise();
  LayerTimer timer(ctx, pointwise ? "conv.1x1" : "conv.im2col", x.shape(), cout_);
  Tensor out = Tensor::uninitialized({ho, wo, cout_});
  ctx.count_flops(2 * ho * wo * cout_ * k);

  // Row tiles: enough pixels per GEMM to amortise streaming the weights
  // (>= 256), a bounded im2col buffer (~1M floats), an output tile that stays
  // in L2 for the fused epilogue (~128K floats), and at least 4 tiles so
  // threads share small maps. The split ignores the thread count, so results
  // are the same for any number of threads.
  const int64_t target_pixels = std::max<int64_t>(
      256, std::min((int64_t{1} << 20) / std::max<int64_t>(k, 1), (int64_t{1} << 17) / cout_));
  const int64_t rows = std::clamp<int64_t>((target_pixels + wo - 1) / wo, 1, std::max<int64_t>(1, (ho + 3) / 4));
  const int64_t tiles = (ho + rows - 1) / rows;

  ctx.parallel_for(tiles, [&](int64_t t, Scratch& scratch) {
    const int64_t y0 = t * rows, y1 = std::min(ho, y0 + rows);
    const int64_t pixels = (y1 - y0) * wo;
    float* otile = out.data() + y0 * wo * cout_;
    if (pointwise) {
      packed_[0].multiply(pixels, x.data() + y0 * wo * cin_, cin_, otile, cout_, false, 0, -1, 0, -1,
                          detail::epilogue_of(bias_.data(), act_));
    } else {
      float* col = scratch.floats(static_cast<std::size_t>(pixels * k));
      for (int64_t g = 0; g < groups_; ++g) {
        // im2col: [pixels, (ky, kx, ci)] for this group.
        for (int64_t y = y0; y < y1; ++y)
          for (int64_t xo = 0; xo < wo; ++xo) {
            float* row = col + ((y - y0) * wo + xo) * k;
            const int64_t ix0 = xo * stride_ - pad_.left;
            for (int ky = 0; ky < kh_; ++ky) {
              const int64_t iy = y * stride_ - pad_.top + ky;
              if (groups_ == 1 && iy >= 0 && iy < h && ix0 >= 0 && ix0 + kw_ <= w) {
                // The window's row inside the map: kw * Cin contiguous floats (the stems' 3 x 3 taps at once).
                std::copy_n(x.data() + (iy * w + ix0) * cin_, kw_ * cin_, row + static_cast<int64_t>(ky) * kw_ * cin_);
                continue;
              }
              for (int kx = 0; kx < kw_; ++kx) {
                float* dst = row + (static_cast<int64_t>(ky) * kw_ + kx) * cin_g;
                int64_t ix = xo * stride_ - pad_.left + kx;
                if (mode_ == PadMode::CircularW && (ix < 0 || ix >= w)) ix = ((ix % w) + w) % w;
                if (iy < 0 || iy >= h || ix < 0 || ix >= w) {
                  std::fill_n(dst, cin_g, 0.0f);
                } else {
                  std::copy_n(x.data() + (iy * w + ix) * cin_ + g * cin_g, cin_g, dst);
                }
              }
            }
          }
        packed_[static_cast<std::size_t>(g)].multiply(pixels, col, k, otile + g * cout_g, cout_, false, 0, -1, 0, -1,
                                                      detail::epilogue_of(bias_.data() + g * cout_g, act_));
      }
    }
  });
  return out;
}

}  // namespace ccvpe
