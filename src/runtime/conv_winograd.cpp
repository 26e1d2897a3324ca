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

// U = G g G^T as 36 packed [Cin, Cout] operands at u + e * ue: panels by the
// kernels, a layer of <= 4 outputs (columns layout, never in the model) here in double.
void Conv2d::winograd_weights(float* u, Context& ctx) const {
  const int64_t ci = cin_, co = cout_, ue = PackedMatrix::floats_for(ci, co);
  const PackedMatrix& g = packed_[0];  // rows (ky, kx, ci), columns co
  if (!PackedMatrix::columns_for(co)) {  // panels: U[e]'s panel p0 is [Cin][32] at u + e * ue + p0 * Cin
    const kernels::Table& kt = kernels::active();
    const int64_t panels = (co + kernels::kPanel - 1) / kernels::kPanel;
    ctx.parallel_for(panels, [&](int64_t p, Scratch&) {
      const int64_t p0 = p * kernels::kPanel;
      kt.winograd_weights(g.data(), ci, p0, 0, ci, u + p0 * ci, ue);
    });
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

// Two orders of the same arithmetic; each streams the larger of its operands
// once. Wide maps with few channels (32 x 32 up to 512 x 512 but conv5): U
// is made whole, then blocks of tile rows go through the input transform, the
// 36 products and the output transform while their V and M stay in cache.
// Small maps with many channels (conv6: 16 x 16, 1344 -> 640; conv5): U
// whole would be up to 124 MB a call, V and M of the whole map are a few MB:
// the input transform first, then per panel of 32 outputs and block of 256
// input channels (the GEMM's own depth blocks) its 36 U operands (1.2 MB)
// and their products, then the output transform. Every product is the same
// GEMM on the same operands either way, so both give the same bits.
Tensor Conv2d::forward_winograd(const Tensor& x, Context& ctx) const {
  LayerTimer timer(ctx, "conv.winograd", x.shape(), cout_);
  const int64_t h = x.dim(0), w = x.dim(1), ci = cin_, co = cout_;
  const int64_t tiles_y = (h + 3) / 4, tiles_x = (w + 3) / 4, tiles = tiles_y * tiles_x;
  Tensor out = Tensor::uninitialized({h, w, co});
  ctx.count_flops(2 * h * w * co * 9 * ci);  // counted as the direct conv it replaces
  const std::vector<float> zeros(static_cast<std::size_t>(std::max(ci, co)), 0.0f);  // rows and columns outside the map
  const kernels::Table& kt = kernels::active();
  const int64_t cmax = std::max(ci, co);
  // Tile scratch r [6, 6, max(Cin, Cout)] and the four outputs of a tile row [4, Cout].
  const std::size_t tile_scratch = 36 * cmax + 4 * co;
  // V[e] and M[e] 16 floats apart from a multiple of 4 KiB: nt is often a
  // multiple of 64 tiles, and 36 streams 4 KiB apart would share one L1 set.
  auto padded = [](int64_t n) { return (n + 1023) / 1024 * 1024 + 16; };
  auto block = [&](int64_t ty0, int64_t ty1, int64_t nt, int64_t t0, float* v, float* m, float* r) {
    return kernels::WinogradBlock{x.data(), zeros.data(), h, w, ci, co, tiles_x, ty0, ty1, nt, t0, v, m,
                                  padded(nt * ci), padded(nt * co), r, r + 36 * cmax, out.data(), bias_.data(),
                                  detail::act_kind(act_)};
  };

  if (!PackedMatrix::columns_for(co) && ci * co > tiles * (ci + co)) {
    // V [36, tiles, Cin] and M [36, tiles, Cout] of the whole map; transforms by tile row.
    const int64_t vs = padded(tiles * ci), ms = padded(tiles * co);
    Tensor vm = Tensor::uninitialized({36 * (vs + ms)});
    float* v = vm.data();
    float* m = v + 36 * vs;
    ctx.parallel_for(tiles_y, [&](int64_t ty, Scratch& scratch) {
      kt.winograd_input(block(ty, ty + 1, tiles, 0, v, m, scratch.floats(tile_scratch)));
    });
    const int64_t panels = (co + kernels::kPanel - 1) / kernels::kPanel;
    ctx.parallel_for(panels, [&](int64_t p, Scratch& scratch) {
      const int64_t p0 = p * kernels::kPanel, nc = std::min(kernels::kPanel, co - p0);
      // U[e] [kc][32] at u + e * us; us is 16 floats more than a multiple of 4 KiB, so the 36 write
      // streams of the weights kernel fall in different cache sets.
      float* u = scratch.floats(static_cast<std::size_t>(36 * (kernels::kDepth * kernels::kPanel + 16)));
      for (int64_t k0 = 0; k0 < ci; k0 += kernels::kDepth) {
        const int64_t kc = std::min(kernels::kDepth, ci - k0), us = kc * kernels::kPanel + 16;
        kt.winograd_weights(packed_[0].data(), ci, p0, k0, k0 + kc, u, us);
        for (int e = 0; e < 36; ++e)
          PackedMatrix::multiply(u + e * us, kc, kernels::kPanel, tiles, v + e * vs + k0, ci, m + e * ms + p0, co,
                                 k0 > 0, 0, -1, 0, nc);
      }
    });
    ctx.parallel_for(tiles_y, [&](int64_t ty, Scratch& scratch) {
      kt.winograd_output(block(ty, ty + 1, tiles, 0, v, m, scratch.floats(tile_scratch)));
    });
    return out;
  }

  const int64_t ue = PackedMatrix::floats_for(ci, co);
  Tensor weights = Tensor::uninitialized({36 * ue});
  winograd_weights(weights.data(), ctx);
  // Blocks of whole tile rows, >= 64 tiles where the map allows, >= 2 blocks
  // so two threads can share a map; independent of the thread count.
  const int64_t band = std::clamp<int64_t>((64 + tiles_x - 1) / tiles_x, 1, std::max<int64_t>(1, (tiles_y + 1) / 2));
  const int64_t blocks = (tiles_y + band - 1) / band;
  ctx.parallel_for(blocks, [&](int64_t b, Scratch& scratch) {
    const int64_t ty0 = b * band, ty1 = std::min(tiles_y, ty0 + band), nt = (ty1 - ty0) * tiles_x;
    // V [36][nt, Cin], M [36][nt, Cout], then the tile scratch.
    const std::size_t v_size = 36 * padded(nt * ci), m_size = 36 * padded(nt * co);
    float* v = scratch.floats(v_size + m_size + tile_scratch);
    const kernels::WinogradBlock blk = block(ty0, ty1, nt, ty0 * tiles_x, v, v + v_size, v + v_size + m_size);
    kt.winograd_input(blk);
    for (int e = 0; e < 36; ++e)
      PackedMatrix::multiply(weights.data() + e * ue, ci, co, nt, blk.v + e * blk.vs, ci, blk.m + e * blk.ms, co, false);
    kt.winograd_output(blk);
  });
  return out;
}

}  // namespace ccvpe
