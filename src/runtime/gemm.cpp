#include "ccvpe/gemm.hpp"

#include <algorithm>

#include "ccvpe/error.hpp"
#include "kernels/dispatch.hpp"

namespace ccvpe {

using kernels::kColumnsMax;
using kernels::kPanel;

void gemm(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c,
          int64_t ldc, bool accumulate) {
  kernels::active().gemm(m, n, k, a, lda, b, ldb, c, ldc, accumulate);
}

bool PackedMatrix::columns_for(int64_t n) { return n <= kColumnsMax; }

int64_t PackedMatrix::floats_for(int64_t k, int64_t n) {
  return columns_for(n) ? k * n : (n + kPanel - 1) / kPanel * kPanel * k;
}

void PackedMatrix::pack(const float* b, int64_t k, int64_t n, int64_t ldb, float* dst) {
  if (columns_for(n)) {  // [n][k]
    for (int64_t j = 0; j < n; ++j)
      for (int64_t r = 0; r < k; ++r) dst[j * k + r] = b[r * ldb + j];
    return;
  }
  for (int64_t n0 = 0; n0 < n; n0 += kPanel) {  // [panel][k][32], zero-padded
    const int64_t nr = std::min(kPanel, n - n0);
    float* panel = dst + n0 * k;
    for (int64_t r = 0; r < k; ++r) {
      std::copy_n(b + r * ldb + n0, nr, panel + r * kPanel);
      std::fill(panel + r * kPanel + nr, panel + (r + 1) * kPanel, 0.0f);
    }
  }
}

PackedMatrix::PackedMatrix(const float* b, int64_t k, int64_t n, int64_t ldb) : k_(k), n_(n) {
  if (k <= 0 || n <= 0 || ldb < n)
    throw Error("PackedMatrix: invalid operand [" + std::to_string(k) + ", " + std::to_string(n) + "], stride " +
                std::to_string(ldb));
  data_ = WeightBuffer(static_cast<std::size_t>(floats_for(k, n)));
  pack(b, k, n, ldb, data_.mutable_data());
}

int64_t PackedMatrix::index(int64_t k, int64_t n, int64_t r, int64_t c) {
  return columns_for(n) ? c * k + r : (c / kPanel * k + r) * kPanel + c % kPanel;
}

float PackedMatrix::at(int64_t r, int64_t c) const { return data_[static_cast<std::size_t>(index(k_, n_, r, c))]; }

void PackedMatrix::scale_columns(const float* s) {
  float* d = data_.mutable_data();
  if (columns_for(n_)) {
    for (int64_t j = 0; j < n_; ++j)
      for (int64_t r = 0; r < k_; ++r) d[j * k_ + r] *= s[j];
    return;
  }
  for (int64_t n0 = 0; n0 < n_; n0 += kPanel) {
    const int64_t nr = std::min(kPanel, n_ - n0);
    float* panel = d + n0 * k_;
    for (int64_t r = 0; r < k_; ++r)
      for (int64_t j = 0; j < nr; ++j) panel[r * kPanel + j] *= s[n0 + j];
  }
}

void PackedMatrix::multiply(int64_t m, const float* a, int64_t lda, float* c, int64_t ldc, bool accumulate, int64_t r0,
                            int64_t kr, int64_t c0, int64_t nc, const Epilogue& epilogue) const {
  multiply(data_.data(), k_, n_, m, a, lda, c, ldc, accumulate, r0, kr, c0, nc, epilogue);
}

void PackedMatrix::multiply(const float* packed, int64_t k, int64_t n, int64_t m, const float* a, int64_t lda, float* c,
                            int64_t ldc, bool accumulate, int64_t r0, int64_t kr, int64_t c0, int64_t nc,
                            const Epilogue& epilogue) {
  if (kr < 0) kr = k - r0;
  if (nc < 0) nc = n - c0;
  const kernels::Table& kt = kernels::active();
  if (columns_for(n)) {
    kt.gemm_columns(m, nc, kr, a, lda, packed + c0 * k + r0, k, c, ldc, accumulate);
    if (epilogue.bias || epilogue.act != Epilogue::None) {
      if (epilogue.bias) {
        kt.bias_activate(c, m, ldc, nc, epilogue.bias, epilogue.act);
      } else {
        for (int64_t i = 0; i < m; ++i) kt.activate(c + i * ldc, nc, epilogue.act);
      }
    }
    return;
  }
  kt.gemm_packed(m, nc, kr, a, lda, packed + c0 * k + r0 * kPanel, k * kPanel, c, ldc, accumulate, epilogue.bias,
                 epilogue.act);
}

}  // namespace ccvpe
