// ConvTranspose2x2 (kernel 2, stride 2): one GEMM [pixels, Cin] x [Cin, 4 Cout]
// per tile, then a scatter of each pixel's four outputs with the bias; or, on
// wide maps where the outputs' parts start packed panels, one GEMM per input
// row and part, stored in place with the bias.
#include <algorithm>

#include "layer_util.hpp"

namespace ccvpe {

namespace {
// Input rows of at least this many pixels write their products straight into the output (up()).
constexpr int64_t kDirectMinWidth = 64;

// [Cin, Cout, 2, 2] -> [Cin, (dy, dx, o)]
std::vector<float> grouped_by_tap(const float* weight, int cin, int cout) {
  std::vector<float> w(static_cast<std::size_t>(cin) * 4 * cout);
  for (int c = 0; c < cin; ++c)
    for (int o = 0; o < cout; ++o)
      for (int t = 0; t < 4; ++t)
        w[(static_cast<std::size_t>(c) * 4 + t) * cout + o] = weight[(static_cast<std::size_t>(c) * cout + o) * 4 + t];
  return w;
}
}  // namespace

ConvTranspose2x2::ConvTranspose2x2(const float* weight, const float* bias, int cin, int cout)
    : cin_(cin), cout_(cout) {
  if (cin <= 0 || cout <= 0)
    throw Error("ConvTranspose2x2: invalid size " + std::to_string(cin) + " -> " + std::to_string(cout));
  packed_ = PackedMatrix(grouped_by_tap(weight, cin, cout).data(), cin, 4 * static_cast<int64_t>(cout), 4 * cout);
  bias_.assign(2 * static_cast<std::size_t>(cout), 0.0f);
  if (bias) std::copy_n(bias, cout, bias_.begin()), std::copy_n(bias, cout, bias_.begin() + cout);
}

Tensor ConvTranspose2x2::forward(const Tensor& x, Context& ctx) const {
  detail::require_hwc(x, cin_, "ConvTranspose2x2");
  return up(x.data(), x.dim(0), x.dim(1), nullptr, 0, ctx);
}

Tensor ConvTranspose2x2::forward(const Tensor& x, const Tensor& skip, Context& ctx) const {
  return forward_rows(x, 0, x.rank() == 3 ? x.dim(0) : 0, &skip, ctx);
}

Tensor ConvTranspose2x2::forward_rows(const Tensor& x, int64_t r0, int64_t r1, const Tensor* skip,
                                      Context& ctx) const {
  detail::require_hwc(x, cin_, "ConvTranspose2x2");
  if (r0 < 0 || r1 <= r0 || r1 > x.dim(0))
    throw Error("ConvTranspose2x2: rows [" + std::to_string(r0) + ", " + std::to_string(r1) + ") of input " +
                shape_string(x.shape()));
  if (skip && (skip->rank() != 3 || skip->dim(0) != 2 * x.dim(0) || skip->dim(1) != 2 * x.dim(1)))
    throw Error("ConvTranspose2x2: skip " + shape_string(skip->shape()) + " does not match the output of input " +
                shape_string(x.shape()));
  const int64_t w = x.dim(1), cs = skip ? skip->dim(2) : 0;
  return up(x.data() + r0 * w * cin_, r1 - r0, w, skip ? skip->data() + 2 * r0 * 2 * w * cs : nullptr, cs, ctx);
}

Tensor ConvTranspose2x2::up(const float* x, int64_t h, int64_t w, const float* skip, int64_t cs, Context& ctx) const {
  LayerTimer timer(ctx, "deconv.2x2", {h, w, cin_}, cout_);
  const int64_t n = 4 * static_cast<int64_t>(cout_), ct = cout_ + cs;  // output channels: ours, then the skip's
  Tensor out = Tensor::uninitialized({2 * h, 2 * w, ct});
  ctx.count_flops(2 * h * w * cin_ * n);
  // Row tiles as in Conv2d. A small map (deconv6: 8x8 in, D+1 -> 4 x 1024)
  // is one row tile split over blocks of 512 output columns instead (a
  // multiple of the packed panels' 32), so the weights stream once. Neither
  // split depends on the thread count.
  const bool small = h * w < 256;
  const int64_t rows = small ? h : std::clamp<int64_t>(1024 / w, 1, std::max<int64_t>(1, (h + 3) / 4));
  const int64_t tiles = (h + rows - 1) / rows;
  const int64_t cols = small ? 512 : n, col_blocks = (n + cols - 1) / cols;
  const kernels::Table& kt = kernels::active();
  // [pixels, (dy, dx, o)] -> out[2y+dy, 2x+dx, o]. Without a skip, for each input row and dy the
  // (dx, o) columns of its pixels are output row 2y+dy, contiguous; beside a skip, each (dy, dx) is
  // a row of Cout floats per pixel. Either way consecutive pixels' parts are 2 Ct apart.
  const int64_t half = 2 * static_cast<int64_t>(cout_), parts = skip ? 4 : 2, part = skip ? cout_ : half;
  // Where each part starts a packed panel and rows are long, the product of each input row goes
  // straight into the output with the bias added as it is stored (the same sums, the same bits):
  // no product buffer written and read again. Short rows keep one product per row tile, which
  // streams the weights once per tile, not once per row.
  const bool direct = !small && part % kernels::kPanel == 0 && !PackedMatrix::columns_for(n) && w >= kDirectMinWidth;
  ctx.parallel_for(tiles * col_blocks, [&](int64_t job, Scratch& scratch) {
    const int64_t t = job / col_blocks, c0 = job % col_blocks * cols, c1 = std::min(n, c0 + cols);
    const int64_t y0 = t * rows, y1 = std::min(h, y0 + rows), pixels = (y1 - y0) * w;
    if (direct) {
      const Epilogue bias{bias_.data(), Epilogue::None};  // each part's bias: Cout (or 2 Cout) from bias_'s start
      for (int64_t y = y0; y < y1; ++y)
        for (int64_t q = 0; q < parts; ++q) {
          const int64_t dy = q * part / half, dx = skip ? q % 2 : 0;
          packed_.multiply(w, x + y * w * cin_, cin_, out.data() + ((2 * y + dy) * 2 * w + dx) * ct, 2 * ct, false, 0,
                           -1, q * part, part, bias);
        }
    } else {
      float* prod = scratch.floats(static_cast<std::size_t>(pixels * (c1 - c0)));
      packed_.multiply(pixels, x + y0 * w * cin_, cin_, prod, c1 - c0, false, 0, -1, c0, c1 - c0);
      for (int64_t y = y0; y < y1; ++y)
        for (int64_t q = 0; q < parts; ++q) {
          const int64_t lo = std::max(c0, q * part), hi = std::min(c1, (q + 1) * part);
          if (lo >= hi) continue;
          const int64_t dy = q * part / half, dx = skip ? q % 2 : 0;
          float* dst = out.data() + ((2 * y + dy) * 2 * w + dx) * ct + (lo - q * part);
          kt.add_bias(dst, 2 * ct, prod + (y - y0) * w * (c1 - c0) + (lo - c0), c1 - c0,
                      bias_.data() + (lo - q * part), hi - lo, w);
        }
    }
    if (skip && c0 == 0)  // the skip's channels of output rows 2 y0 .. 2 y1
      kt.copy_rows(out.data() + 2 * y0 * 2 * w * ct + cout_, ct, skip + 2 * y0 * 2 * w * cs, cs, cs,
                   (2 * y1 - 2 * y0) * 2 * w);
  });
  return out;
}

}  // namespace ccvpe
