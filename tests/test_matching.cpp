// Rolling and matching (docs/reference.md section 4) against a naive reference on odd
// shapes: front and centre windows, rolls that wrap (the modulo quirk), the
// zero-window guard, and the max over a subset of orientations.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>

#include "ccvpe/matching.hpp"
#include "golden.hpp"

using namespace ccvpe;

namespace {

// scores[i, j, r] = <g, w> / (|w| |g|), w[c] = map[i, j, (start + c + r * step) mod C]; 0 for |w| = 0.
Tensor naive_match(const Tensor& map, const std::vector<float>& g, int orientations, int step, bool centre) {
  const int64_t n = map.dim(0), m = map.dim(1), c = map.dim(2), len = static_cast<int64_t>(g.size());
  const int64_t start = centre ? static_cast<int64_t>(c / 2.0 - len / 2.0) : 0;
  Tensor out({n, m, orientations});
  double gn = 0;
  for (float v : g) gn += double(v) * v;
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < m; ++j)
      for (int r = 0; r < orientations; ++r) {
        double dot = 0, wn = 0;
        for (int64_t k = 0; k < len; ++k) {
          const double w = map.at(i, j, (start + k + int64_t(r) * step) % c);
          dot += g[k] * w;
          wn += w * w;
        }
        out.at(i, j, r) = wn > 0 ? float(dot / std::sqrt(wn * gn)) : 0.0f;
      }
  return out;
}

}  // namespace

TEST_CASE("matching: rolled cosine scores equal the naive reference", "[matching]") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-1, 1);
  struct Case {
    int n, m, c, len, r, step;
    bool centre;
  };
  const Case cases[] = {
      {8, 8, 1280, 1280, 20, 64, false},  // VIGOR level 1
      {40, 30, 40, 40, 20, 2, false},     // VIGOR level 6 (the descriptor spans the map: one norm a pixel), two tiles
      {3, 5, 32, 32, 16, 8, false},       // KITTI level 6: 16 rolls of 8 over 32 channels repeat 4 times
      {7, 4, 40, 7, 20, 2, true},         // Oxford level 6: centre window 16 .. 22
      {5, 3, 33, 9, 7, 5, true},          // odd channel count, odd window
      {1, 1, 17, 17, 3, 16, false},       // rolls past the end wrap
      {15, 7, 64, 16, 16, 4, false},      // KITTI-like front window shorter than the map
  };
  for (const Case& k : cases) {
    INFO("map " << k.n << "x" << k.m << "x" << k.c << ", descriptor " << k.len << ", R " << k.r << ", step "
                << k.step << (k.centre ? ", centre" : ", front"));
    Tensor map({k.n, k.m, k.c});
    for (int64_t i = 0; i < map.size(); ++i) map[i] = u(rng);
    for (int64_t i = 0; i < k.c; ++i) map[i] = 0;  // pixel (0, 0) all zero: the guarded case
    std::vector<float> g(static_cast<std::size_t>(k.len));
    for (float& v : g) v = u(rng);
    const Tensor want = naive_match(map, g, k.r, k.step, k.centre);
    for (int threads : {1, 2}) {
      ccvpe::Context ctx(threads);
      const Tensor got = match_descriptor(map, g.data(), k.len, k.r, k.step,
                                          k.centre ? MatchingWindow::Centre : MatchingWindow::Front, ctx);
      CHECK_CLOSE_TENSOR(got, want, 0, 2e-6);
    }
    for (int r = 0; r < k.r; ++r) CHECK(want.at(0, 0, r) == 0.0f);
  }
}

TEST_CASE("matching: the localisation input, max over all or a subset of orientations beside the normalised map",
          "[matching]") {
  // 37 x 29 = 1073 pixels: two jobs of 1024, the second short.
  std::mt19937 rng(31);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Tensor s({37, 29, 4}), map({37, 29, 7});
  for (int64_t i = 0; i < s.size(); ++i) s[i] = u(rng);
  for (int64_t i = 0; i < map.size(); ++i) map[i] = u(rng);
  for (int64_t k = 0; k < 7; ++k) map.at(36, 28, k) = 0.0f;  // the last pixel: 0 / 1e-12 = 0
  for (const std::vector<int>& channels : {std::vector<int>{}, std::vector<int>{0, 2}}) {
    Tensor want({37, 29, 8});
    for (int64_t p = 0; p < 37 * 29; ++p) {
      float m = -INFINITY;
      for (int64_t r = 0; r < 4; ++r)
        if (channels.empty() || std::find(channels.begin(), channels.end(), r) != channels.end())
          m = std::max(m, s[p * 4 + r]);
      double n2 = 0;
      for (int64_t k = 0; k < 7; ++k) n2 += double(map[p * 7 + k]) * map[p * 7 + k];
      want[p * 8] = m;
      for (int64_t k = 0; k < 7; ++k) want[p * 8 + 1 + k] = float(map[p * 7 + k] / std::max(std::sqrt(n2), 1e-12));
    }
    for (int threads : {1, 2}) {
      INFO("channels " << channels.size() << ", threads " << threads);
      Context ctx(threads);
      CHECK_CLOSE_TENSOR(localization_input(s, channels, map, ctx), want, 0, 1e-7);
    }
  }
  Context ctx(1);
  CHECK_THROWS_AS(localization_input(s, {4}, map, ctx), Error);
  CHECK_THROWS_AS(localization_input(s, {}, Tensor({37, 28, 7}), ctx), Error);
}
