// ccvpe::gemm against a naive double-precision product on odd shapes, with
// row strides larger than the rows, both modes (= and +=), and block splits.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "ccvpe/gemm.hpp"

namespace {

std::vector<float> random_floats(std::size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<float> v(n);
  for (float& x : v) x = u(rng);
  return v;
}

// Empty when every element of c is within tolerance of the reference, else
// the first (row, column) that is not.
std::string first_difference(int64_t m, int64_t n, int64_t k, const std::vector<float>& a, int64_t lda,
                             const std::vector<float>& b, int64_t ldb, const std::vector<float>& c, int64_t ldc,
                             const std::vector<float>& c0, bool accumulate) {
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) {
      double want = accumulate ? c0[i * ldc + j] : 0.0, scale = std::fabs(want);
      for (int64_t p = 0; p < k; ++p) {
        want += static_cast<double>(a[i * lda + p]) * b[p * ldb + j];
        scale += std::fabs(static_cast<double>(a[i * lda + p]) * b[p * ldb + j]);
      }
      const double got = c[i * ldc + j];
      if (!(std::fabs(got - want) <= 1e-6 * scale + 1e-7)) {
        std::ostringstream s;
        s << "first difference at (" << i << ", " << j << "): got " << got << " want " << want;
        return s.str();
      }
    }
  return "";
}

}  // namespace

TEST_CASE("gemm matches a double-precision product on odd shapes, strides and both modes") {
  const int64_t ms[] = {1, 5, 12, 13, 25, 64};
  const int64_t ns[] = {1, 7, 15, 16, 17, 33, 64, 70};
  const int64_t ks[] = {0, 1, 9, 255, 256, 257, 600};
  uint32_t seed = 1;
  int cases = 0;
  for (int64_t m : ms)
    for (int64_t n : ns)
      for (int64_t k : ks)
        for (bool accumulate : {false, true}) {
          const int64_t lda = k + (seed % 3), ldb = n + (seed % 5), ldc = n + (seed % 2) * 3;
          const std::vector<float> a = random_floats(static_cast<std::size_t>(m * lda), seed++);
          const std::vector<float> b = random_floats(static_cast<std::size_t>(std::max<int64_t>(k, 1) * ldb), seed++);
          const std::vector<float> c0 = random_floats(static_cast<std::size_t>(m * ldc), seed++);
          std::vector<float> c = c0;
          ccvpe::gemm(m, n, k, a.data(), lda, b.data(), ldb, c.data(), ldc, accumulate);
          INFO("m=" << m << " n=" << n << " k=" << k << " accumulate=" << accumulate);
          REQUIRE(first_difference(m, n, k, a, lda, b, ldb, c, ldc, c0, accumulate) == "");
          // Padding columns between rows of C are left alone.
          for (int64_t i = 0; i < m; ++i)
            for (int64_t j = n; j < ldc; ++j) REQUIRE(c[i * ldc + j] == c0[i * ldc + j]);
          ++cases;
        }
  CHECK(cases == 6 * 8 * 7 * 2);
}

TEST_CASE("gemm: row and column blocks of a product give its results bit for bit") {
  const int64_t m = 50, n = 90, k = 700;
  const std::vector<float> a = random_floats(m * k, 7), b = random_floats(k * n, 8);
  std::vector<float> whole(m * n), blocks(m * n);
  ccvpe::gemm(m, n, k, a.data(), k, b.data(), n, whole.data(), n);
  for (int64_t i0 = 0; i0 < m; i0 += 13)
    for (int64_t j0 = 0; j0 < n; j0 += 40)
      ccvpe::gemm(std::min<int64_t>(13, m - i0), std::min<int64_t>(40, n - j0), k, a.data() + i0 * k, k,
                  b.data() + j0, n, blocks.data() + i0 * n + j0, n);
  CHECK(whole == blocks);
}
