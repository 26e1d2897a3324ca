#include "ccvpe/matching.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>

#include "ccvpe/error.hpp"
#include "ccvpe/parallel.hpp"

namespace ccvpe {

Tensor match_descriptor(const Tensor& map, const float* g, int64_t g_len, int orientations, int roll_step,
                        MatchingWindow window, int threads) {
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
  // An aligned copy of g: Eigen's dot peels by alignment, so the caller's
  // alignment would otherwise change the rounding from call to call.
  Tensor g_copy = Tensor::uninitialized({g_len});
  std::copy_n(g, g_len, g_copy.data());
  g = g_copy.data();
  double g_norm2 = 0.0;
  for (int64_t k = 0; k < g_len; ++k) g_norm2 += static_cast<double>(g[k]) * g[k];
  const double g_norm = std::sqrt(g_norm2);

  Tensor out = Tensor::uninitialized({rows, cols, orientations});
  using Vec = Eigen::Map<const Eigen::VectorXf>;
  parallel_for(rows, threads, [&](int64_t i) {
    for (int64_t j = 0; j < cols; ++j) {
      const float* x = map.data() + (i * cols + j) * c;
      float* o = out.data() + (i * cols + j) * orientations;
      for (int r = 0; r < orientations; ++r) {
        // The window wraps around the channel axis at most once: two segments.
        const int64_t s0 = (start + static_cast<int64_t>(r) * roll_step) % c;
        const int64_t n0 = std::min(g_len, c - s0), n1 = g_len - n0;
        double dot = Vec(g, n0).dot(Vec(x + s0, n0));
        double w_norm2 = Vec(x + s0, n0).squaredNorm();
        if (n1 > 0) {
          dot += Vec(g + n0, n1).dot(Vec(x, n1));
          w_norm2 += Vec(x, n1).squaredNorm();
        }
        const double denom = std::sqrt(w_norm2) * g_norm;
        o[r] = denom > 0.0 ? static_cast<float>(dot / denom) : 0.0f;
      }
    }
  });
  return out;
}

Tensor max_over_channels(const Tensor& scores, const std::vector<int>& channels) {
  if (scores.rank() != 3) throw Error("max_over_channels: expected [N, M, R], got " + shape_string(scores.shape()));
  const int64_t pixels = scores.dim(0) * scores.dim(1), r = scores.dim(2);
  for (int ch : channels)
    if (ch < 0 || ch >= r) throw Error("max_over_channels: channel " + std::to_string(ch) + " not in [0, " +
                                       std::to_string(r) + ")");
  Tensor out = Tensor::uninitialized({scores.dim(0), scores.dim(1), 1});
  for (int64_t p = 0; p < pixels; ++p) {
    const float* s = scores.data() + p * r;
    float m = -std::numeric_limits<float>::infinity();
    if (channels.empty())
      for (int64_t k = 0; k < r; ++k) m = std::max(m, s[k]);
    else
      for (int ch : channels) m = std::max(m, s[ch]);
    out[p] = m;
  }
  return out;
}

}  // namespace ccvpe
