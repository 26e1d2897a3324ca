// Rolling and matching (docs/reference.md section 4) against a naive reference on odd
// shapes: front and centre windows, rolls that wrap (the modulo quirk), the
// zero-window guard, and the max over a subset of orientations.
#include <catch2/catch.hpp>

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

TEST_CASE("matching: max over all or a subset of orientations", "[matching]") {
  Tensor s({2, 3, 4});
  for (int64_t i = 0; i < s.size(); ++i) s[i] = static_cast<float>((i * 7) % 11) - 5;
  const Tensor all = max_over_channels(s);
  const Tensor some = max_over_channels(s, {0, 2});
  for (int64_t p = 0; p < 6; ++p) {
    CHECK(all[p] == std::max({s[p * 4], s[p * 4 + 1], s[p * 4 + 2], s[p * 4 + 3]}));
    CHECK(some[p] == std::max(s[p * 4], s[p * 4 + 2]));
  }
  CHECK_THROWS_AS(max_over_channels(s, {4}), Error);
}
