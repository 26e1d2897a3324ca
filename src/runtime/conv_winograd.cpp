// Winograd F(4x4, 3x3) for 3x3, stride 1, pad 1 convs (the decoders from
// 32 x 32 up): Lavin & Gray's F(4, 3) with points 0, +-1, +-2, inf,
//   Y = A^T [ (G g G^T) .* (B^T d B) ] A   per 6x6 input tile d -> 4x4 output tile,
// as 36 GEMMs [tiles, Cin] x [Cin, Cout] per block of tile rows between the
// input and output transforms (kernels.cpp).
#include <algorithm>
#include <vector>

#include "layer_util.hpp"

namespace ccvpe {
namespace {

constexpr double kG[6][3] = {{1.0 / 4, 0, 0},           {-1.0 / 6, -1.0 / 6, -1.0 / 6}, {-1.0 / 6, 1.0 / 6, -1.0 / 6},
                             {1.0 / 24, 1.0 / 12, 1.0 / 6}, {1.0 / 24, -1.0 / 12, 1.0 / 6}, {0, 0, 1}};

}  // namespace

// U = G g G^T for every (ci, co), in double, as 36 packed [Cin, Cout]
// operands. Made per call rather than kept: U is 4x the 3x3 weights (57 MB
// more resident for the decoders) and cheap to make next to the
// convolution itself (README "Speed").
void Conv2d::winograd_weights(float* u, Context& ctx) const {
  const int64_t ci = cin_, co = cout_, ue = PackedMatrix::floats_for(ci, co);
  const PackedMatrix& g = packed_[0];  // rows (ky, kx, ci), columns co
  if (!PackedMatrix::columns_for(co)) {  // panels: each input channel's rows are contiguous per panel
    const kernels::Table& kt = kernels::active();
    ctx.parallel_for(ci, [&](int64_t c, Scratch&) { kt.winograd_weights(g.data(), ci, co, c, u, ue); });
    return;
  }
  ctx.parallel_for(ci, [&](int64_t c, Scratch&) {
    for (int64_t o = 0; o < co; ++o) {
      double gl[9], t[6][3];
      for (int tap = 0; tap < 9; ++tap) gl[tap] = g.at(tap * ci + c, o);
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 3; ++j) t[i][j] = kG[i][0] * gl[j] + kG[i][1] * gl[3 + j] + kG[i][2] * gl[6 + j];
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j)
          u[(i * 6 + j) * ue + PackedMatrix::index(ci, co, c, o)] =
              static_cast<float>(t[i][0] * kG[j][0] + t[i][1] * kG[j][1] + t[i][2] * kG[j][2]);
    }
  });
}

Tensor Conv2d::forward_winograd(const Tensor& x, Context& ctx) const {
  LayerTimer timer(ctx, "conv.winograd");
  const int64_t h = x.dim(0), w = x.dim(1), ci = cin_, co = cout_;
  const int64_t tiles_y = (h + 3) / 4, tiles_x = (w + 3) / 4;
  Tensor out = Tensor::uninitialized({h, w, co});
  ctx.count_flops(2 * h * w * co * 9 * ci);  // counted as the direct conv it replaces
  const int64_t ue = PackedMatrix::floats_for(ci, co);
  Tensor weights = Tensor::uninitialized({36 * ue});
  winograd_weights(weights.data(), ctx);
  // Blocks of whole tile rows, >= 64 tiles where the map allows, >= 2 blocks
  // so two threads can share a map; independent of the thread count.
  const int64_t band = std::clamp<int64_t>((64 + tiles_x - 1) / tiles_x, 1, std::max<int64_t>(1, (tiles_y + 1) / 2));
  const int64_t blocks = (tiles_y + band - 1) / band;
  const std::vector<float> zeros(static_cast<std::size_t>(std::max(ci, co)), 0.0f);  // rows and columns outside the map
  const kernels::Table& kt = kernels::active();

  ctx.parallel_for(blocks, [&](int64_t b, Scratch& scratch) {
    const int64_t ty0 = b * band, ty1 = std::min(tiles_y, ty0 + band), nt = (ty1 - ty0) * tiles_x;
    // V [36, nt, Cin], M [36, nt, Cout], tile scratch r [6, 6, max(Cin, Cout)] and
    // the four outputs of a tile row [4, Cout].
    const int64_t cmax = std::max(ci, co);
    const std::size_t v_size = 36 * nt * ci, m_size = 36 * nt * co;
    float* v = scratch.floats(v_size + m_size + 36 * cmax + 4 * co);
    const kernels::WinogradBlock blk{x.data(), zeros.data(), h, w, ci, co, tiles_x, ty0, ty1, v, v + v_size,
                                     v + v_size + m_size, v + v_size + m_size + 36 * cmax, out.data(), bias_.data(),
                                     detail::act_kind(act_)};
    kt.winograd_input(blk);
    for (int e = 0; e < 36; ++e)
      PackedMatrix::multiply(weights.data() + e * ue, ci, co, nt, blk.v + e * nt * ci, ci, blk.m + e * nt * co, co, false);
    kt.winograd_output(blk);
  });
  return out;
}

}  // namespace ccvpe
