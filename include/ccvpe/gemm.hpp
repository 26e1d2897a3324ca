// Single-precision matrix product on row-major operands with row strides:
//   C[M, N] = A[M, K] * B[K, N]          (accumulate = false)
//   C[M, N] += A[M, K] * B[K, N]         (accumulate = true)
// With AVX-512 (built with -march=native on such a CPU) a register-blocked
// kernel: B packed in 256 x 32 panels that stay in L1, 12 rows of A
// broadcast against two vectors of B into 24 accumulators. It ran at ~195
// GFLOP/s on one Zen 5 core against Eigen's ~135 on the decoders' shapes;
// under 32 columns lanes go unused (a 1- or 2-column product is better left
// to a GEMV). Without AVX-512, Eigen's product.
// Every element is summed over k in the same order whatever M and N are, so
// splitting a product into row or column blocks does not change its results.
#pragma once

#include <cstdint>

namespace ccvpe {

void gemm(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c,
          int64_t ldc, bool accumulate = false);

}  // namespace ccvpe
