#include "ccvpe/gemm.hpp"

#include <Eigen/Core>
#include <algorithm>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace ccvpe {
namespace {

using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ConstMap = Eigen::Map<const RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>;
using MutMap = Eigen::Map<RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>;

void eigen_gemm(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c,
                int64_t ldc, bool accumulate) {
  MutMap cm(c, m, n, Eigen::OuterStride<>(ldc));
  if (k == 0) {
    if (!accumulate) cm.setZero();
    return;
  }
  ConstMap am(a, m, k, Eigen::OuterStride<>(lda)), bm(b, k, n, Eigen::OuterStride<>(ldb));
  if (accumulate)
    cm.noalias() += am * bm;
  else
    cm.noalias() = am * bm;
}

#if defined(__AVX512F__)
constexpr int64_t kKc = 256;  // depth of a packed panel: 256 x 32 floats = 32 KiB, in L1
constexpr int64_t kNr = 32;   // panel width: two vectors
constexpr int kMr = 12;       // rows per kernel call: 24 accumulators + 2 B vectors + 1 broadcast

// c[R, 32 (masked)] (+)= a[R, kc] * panel[kc, 32]
template <int R>
void kernel(const float* a, int64_t lda, const float* panel, int64_t kc, float* c, int64_t ldc, __mmask16 m0,
            __mmask16 m1, bool accumulate) {
  __m512 c0[R], c1[R];
  for (int i = 0; i < R; ++i) c0[i] = c1[i] = _mm512_setzero_ps();
  for (int64_t p = 0; p < kc; ++p) {
    const __m512 b0 = _mm512_load_ps(panel + p * kNr), b1 = _mm512_load_ps(panel + p * kNr + 16);
    for (int i = 0; i < R; ++i) {
      const __m512 ai = _mm512_set1_ps(a[i * lda + p]);
      c0[i] = _mm512_fmadd_ps(ai, b0, c0[i]);
      c1[i] = _mm512_fmadd_ps(ai, b1, c1[i]);
    }
  }
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
    if (accumulate) {
      c0[i] = _mm512_add_ps(c0[i], _mm512_maskz_loadu_ps(m0, ci));
      c1[i] = _mm512_add_ps(c1[i], _mm512_maskz_loadu_ps(m1, ci + 16));
    }
    _mm512_mask_storeu_ps(ci, m0, c0[i]);
    _mm512_mask_storeu_ps(ci + 16, m1, c1[i]);
  }
}

using Kernel = void (*)(const float*, int64_t, const float*, int64_t, float*, int64_t, __mmask16, __mmask16, bool);
constexpr Kernel kKernels[kMr + 1] = {nullptr,    kernel<1>, kernel<2>, kernel<3>,  kernel<4>,  kernel<5>, kernel<6>,
                                      kernel<7>, kernel<8>, kernel<9>, kernel<10>, kernel<11>, kernel<12>};

__mmask16 lanes(int64_t n) { return n >= 16 ? __mmask16(0xFFFF) : n <= 0 ? __mmask16(0) : __mmask16((1u << n) - 1); }
#endif

}  // namespace

void gemm(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c,
          int64_t ldc, bool accumulate) {
  if (m <= 0 || n <= 0) return;
#if defined(__AVX512F__)
  if (k > 0) {
    alignas(64) thread_local float panel[kKc * kNr];
    for (int64_t k0 = 0; k0 < k; k0 += kKc) {
      const int64_t kc = std::min(kKc, k - k0);
      const bool add = accumulate || k0 > 0;
      for (int64_t n0 = 0; n0 < n; n0 += kNr) {
        const int64_t nr = std::min(kNr, n - n0);
        for (int64_t p = 0; p < kc; ++p) {  // [kc, nr] of B -> panel, zero-padded to 32 columns
          const float* src = b + (k0 + p) * ldb + n0;
          float* dst = panel + p * kNr;
          std::copy_n(src, nr, dst);
          std::fill(dst + nr, dst + kNr, 0.0f);
        }
        const __mmask16 m0 = lanes(nr), m1 = lanes(nr - 16);
        for (int64_t i0 = 0; i0 < m; i0 += kMr) {
          const int64_t mr = std::min<int64_t>(kMr, m - i0);
          kKernels[mr](a + i0 * lda + k0, lda, panel, kc, c + i0 * ldc + n0, ldc, m0, m1, add);
        }
      }
    }
    return;
  }
#endif
  eigen_gemm(m, n, k, a, lda, b, ldb, c, ldc, accumulate);
}

}  // namespace ccvpe
