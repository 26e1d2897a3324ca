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

TEST_CASE("gemm: PackedMatrix products match the reference, on sub-blocks of rows and columns, in both layouts") {
  const int64_t ns[] = {1, 2, 4, 5, 31, 33, 70};  // <= 4: columns layout; else 32-column panels
  const int64_t ks[] = {1, 9, 257, 600};
  uint32_t seed = 100;
  int cases = 0;
  for (int64_t n : ns)
    for (int64_t k : ks) {
      // m spans two blocks of 16 rows (the columns layout sums 4, 8 or 16 rows at a time) and a tail.
      const int64_t m = 37 + n % 7, ldb = n + 3, lda = k + 1;
      const std::vector<float> a = random_floats(static_cast<std::size_t>(m * lda), seed++);
      const std::vector<float> b = random_floats(static_cast<std::size_t>(k * ldb), seed++);
      const ccvpe::PackedMatrix p(b.data(), k, n, ldb);
      INFO("n=" << n << " k=" << k);
      REQUIRE(p.rows() == k);
      REQUIRE(p.cols() == n);
      for (int64_t r = 0; r < k; r += 7)
        for (int64_t j = 0; j < n; ++j) REQUIRE(p.at(r, j) == b[r * ldb + j]);
      // Whole product, = and +=.
      for (bool accumulate : {false, true}) {
        const std::vector<float> c0 = random_floats(static_cast<std::size_t>(m * n), seed++);
        std::vector<float> c = c0;
        p.multiply(m, a.data(), lda, c.data(), n, accumulate);
        REQUIRE(first_difference(m, n, k, a, lda, b, ldb, c, n, c0, accumulate) == "");
      }
      // Rows r0 .. r0 + kr of B (A's columns from a + r0).
      const int64_t r0 = k / 3, kr = k - r0 - k / 4;
      if (kr > 0) {
        std::vector<float> c(static_cast<std::size_t>(m * n)), c0(c.size(), 0.0f);
        p.multiply(m, a.data() + r0, lda, c.data(), n, false, r0, kr);
        std::vector<float> bs(static_cast<std::size_t>(kr * ldb));
        std::copy(b.begin() + r0 * ldb, b.begin() + (r0 + kr) * ldb, bs.begin());
        std::vector<float> as(static_cast<std::size_t>(m * lda));
        for (int64_t i = 0; i < m; ++i) std::copy_n(a.begin() + i * lda + r0, kr, as.begin() + i * lda);
        REQUIRE(first_difference(m, n, kr, as, lda, bs, ldb, c, n, c0, false) == "");
      }
      // Column blocks (multiples of 32 with panels) and row blocks give the whole product bit for bit.
      std::vector<float> whole(static_cast<std::size_t>(m * n)), blocks(whole.size());
      p.multiply(m, a.data(), lda, whole.data(), n, false);
      const int64_t cb = ccvpe::PackedMatrix::columns_for(n) ? 1 : 32;
      for (int64_t i0 = 0; i0 < m; i0 += 5)
        for (int64_t j0 = 0; j0 < n; j0 += cb)
          p.multiply(std::min<int64_t>(5, m - i0), a.data() + i0 * lda, lda, blocks.data() + i0 * n + j0, n, false, 0,
                     -1, j0, std::min(cb, n - j0));
      REQUIRE(whole == blocks);
      ++cases;
    }
  CHECK(cases == 7 * 4);
}
