#include "ccvpe/matching.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/gemm.hpp"
#include "ccvpe/layers.hpp"

namespace ccvpe {

Tensor match_descriptor(const Tensor& map, const float* g, int64_t g_len, int orientations, int roll_step,
                        MatchingWindow window, Context& ctx, int64_t* zero_windows) {
  LayerTimer timer(ctx, "matching.cosine");
  if (map.rank() != 3) throw Error("match_descriptor: expected a map [N, M, C], got " + shape_string(map.shape()));
  const int64_t rows = map.dim(0), cols = map.dim(1), c = map.dim(2);
  if (g_len <= 0 || g_len > c)
    throw Error("match_descriptor: descriptor length " + std::to_string(g_len) + " does not fit map " +
                shape_string(map.shape()));
  if (orientations <= 0 || roll_step < 0)
    throw Error("match_descriptor: invalid orientations " + std::to_string(orientations) + " / roll step " +
                std::to_string(roll_step));
  const int64_t start =
      window == MatchingWindow::Front ? 0 : static_cast<int64_t>(c / 2.0 - static_cast<double>(g_len) / 2.0);
  // All R windows of a pixel as two small GEMMs over tiles of pixels:
  //   dots  = X [P, C] x Gr [C, R],   Gr[(start + k + r * step) mod C, r] = g[k]
  //   norms = X.^2     x Mask [C, R], Mask = 1 where Gr has an entry
  // (within one r the window's channels are distinct, as g_len <= C).
  // When the descriptor spans all C channels (VIGOR panoramas, at every
  // level), every window holds every channel, so a pixel's R window norms are
  // one: the sum of its squares, a product with a column of ones instead of
  // R columns of the mask.
  const bool whole = g_len == c;
  Tensor gr({c, orientations}), mask({c, whole ? 1 : orientations});
  double g_norm2 = 0.0;
  for (int64_t k = 0; k < g_len; ++k) g_norm2 += static_cast<double>(g[k]) * g[k];
  for (int r = 0; r < orientations; ++r)
    for (int64_t k = 0; k < g_len; ++k) {
      const int64_t ch = (start + k + static_cast<int64_t>(r) * roll_step) % c;
      gr[ch * orientations + r] = g[k];
      if (!whole) mask[ch * orientations + r] = 1.0f;
    }
  if (whole) std::fill_n(mask.data(), c, 1.0f);
  const float inv_g = g_norm2 > 0 ? static_cast<float>(1.0 / std::sqrt(g_norm2)) : 0.0f;

  const int64_t pixels = rows * cols, r = orientations;
  const int64_t nr = whole ? 1 : r;  // norms per pixel
  const PackedMatrix gr_packed(gr.data(), c, r, r), mask_packed(mask.data(), c, nr, nr);
  constexpr int64_t kTile = 1024;  // pixels per GEMM; fixed, so results do not depend on threads
  Tensor out = Tensor::uninitialized({rows, cols, r});
  const int64_t tiles = (pixels + kTile - 1) / kTile;
  ctx.count_flops(4 * pixels * c * r);
  std::vector<int64_t> zeros(static_cast<std::size_t>(tiles), 0);  // per tile: no shared counter
  ctx.parallel_for(tiles, [&](int64_t t, Scratch& scratch) {
    const int64_t p0 = t * kTile, n = std::min(kTile, pixels - p0);
    const float* x = map.data() + p0 * c;
    // [n, C] squares, then the [n, R] dots and the [n, R] (or [n, 1]) window norms
    float* sq = scratch.floats(static_cast<std::size_t>(n * c + n * r + n * nr));
    float* dots = sq + n * c;
    float* norms = dots + n * r;
    for (int64_t i = 0; i < n * c; ++i) sq[i] = x[i] * x[i];
    gr_packed.multiply(n, x, c, dots, r, false);
    mask_packed.multiply(n, sq, c, norms, nr, false);
    float* o = out.data() + p0 * r;
    int64_t z = 0;
    // cos = dot / |window| / |g|; one square root a pixel when its windows share a norm
    auto defined = [inv_g](float w2) { return w2 > 0.0f && w2 <= std::numeric_limits<float>::max() && inv_g > 0.0f; };
    for (int64_t p = 0; p < n; ++p, o += r, dots += r, norms += nr) {
      if (whole && defined(norms[0])) {
        const float w = std::sqrt(norms[0]);
        for (int64_t k = 0; k < r; ++k) o[k] = dots[k] / w * inv_g;
        continue;
      }
      for (int64_t k = 0; k < r; ++k) {
        const float w2 = norms[whole ? 0 : k];
        const bool d = defined(w2);
        o[k] = d ? dots[k] / std::sqrt(w2) * inv_g : 0.0f;
        z += !d;
      }
    }
    zeros[static_cast<std::size_t>(t)] = z;
  });
  if (zero_windows) *zero_windows = std::accumulate(zeros.begin(), zeros.end(), int64_t{0});
  return out;
}

Tensor localization_input(const Tensor& scores, const std::vector<int>& channels, const Tensor& map, Context& ctx) {
  if (scores.rank() != 3 || map.rank() != 3 || scores.dim(0) != map.dim(0) || scores.dim(1) != map.dim(1))
    throw Error("localization_input: scores " + shape_string(scores.shape()) + " and map " +
                shape_string(map.shape()) + " are not [N, M, R] and [N, M, C]");
  const int64_t pixels = scores.dim(0) * scores.dim(1), r = scores.dim(2), c = map.dim(2);
  for (int ch : channels)
    if (ch < 0 || ch >= r) throw Error("localization_input: channel " + std::to_string(ch) + " not in [0, " +
                                       std::to_string(r) + ")");
  Tensor out = Tensor::uninitialized({scores.dim(0), scores.dim(1), 1 + c});
  constexpr int64_t kPixels = 1024;  // per job; fixed, so results do not depend on threads
  ctx.parallel_for((pixels + kPixels - 1) / kPixels, [&](int64_t b, Scratch&) {
    const int64_t p0 = b * kPixels, p1 = std::min(pixels, p0 + kPixels);
    for (int64_t p = p0; p < p1; ++p) {
      const float* s = scores.data() + p * r;
      float m = -std::numeric_limits<float>::infinity();
      if (channels.empty())
        for (int64_t k = 0; k < r; ++k) m = std::max(m, s[k]);
      else
        for (int ch : channels) m = std::max(m, s[ch]);
      out[p * (1 + c)] = m;
    }
    l2_normalize_pixels(map.data() + p0 * c, p1 - p0, c, out.data() + p0 * (1 + c) + 1, 1 + c);
  });
  return out;
}

}  // namespace ccvpe
