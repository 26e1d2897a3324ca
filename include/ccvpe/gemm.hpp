// Single-precision matrix products on row-major operands with row strides,
// the one interface every product of the runtime goes through:
//   C[M, N] = A[M, K] * B[K, N]          (accumulate = false)
//   C[M, N] += A[M, K] * B[K, N]         (accumulate = true)
// The kernels behind it are per ISA level (isa.hpp): B in panels of 32
// columns and 256 rows that stay in L1, register-blocked tiles of A rows
// against them (AVX-512: 12 x 32 and, for 16-column panels, 24 x 16; AVX2:
// 6 x 16; SSE2: 6 x 8), and for 4 columns or fewer dot products along K.
// Every element is summed over k in the same order whatever M and N are, so
// splitting a product into row blocks, or into column blocks of more than 4
// columns, does not change its results (a PackedMatrix fixes its layout by
// its own width, so any of its column blocks keeps them).
// The network's only products outside this interface: none. (The 6 x 6
// double least-squares solve of --refine, hypotheses.cpp, stays on Eigen's LU:
// it is not a network layer and runs once per estimate.)
#pragma once

#include <cstdint>

#include "ccvpe/tensor.hpp"

namespace ccvpe {

// B given as it is (packed per call).
void gemm(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c,
          int64_t ldc, bool accumulate = false);

// What a product does to each result as it is stored: + bias[column], then
// an activation (a conv's bias and activation, fused into the product's last
// pass over its outputs; the same bits as doing it afterwards).
struct Epilogue {
  enum Act { None = 0, ReLU = 1, Swish = 2, Sigmoid = 3 };  // kernels.hpp's Act
  const float* bias = nullptr;  // [columns of the product]; nullptr: none
  Act act = None;
};

// A B operand packed once (weights, at load) into the kernels' layout.
class PackedMatrix {
 public:
  PackedMatrix() = default;
  // b [k, n] with row stride ldb (>= n).
  PackedMatrix(const float* b, int64_t k, int64_t n, int64_t ldb);
  // The layout for a [k, n] operand: panels of 32 columns, or columns.
  static bool columns_for(int64_t n);
  static int64_t floats_for(int64_t k, int64_t n);  // storage it takes
  static int64_t index(int64_t k, int64_t n, int64_t r, int64_t c);  // where element (r, c) goes
  // Packs b [k, n] (stride ldb) into dst (floats_for(k, n) floats).
  static void pack(const float* b, int64_t k, int64_t n, int64_t ldb, float* dst);

  // Every field, through a weight-cache archive (weight_cache.cpp reads and writes the packed weights with it).
  template <class Archive>
  void serialize(Archive& ar);

  int64_t rows() const { return k_; }
  const float* data() const { return data_.data(); }  // in the layout above
  int64_t cols() const { return n_; }
  float at(int64_t r, int64_t c) const;
  void scale_columns(const float* s);  // column j *= s[j]

  // C[m, nc] (+)= A[m, kr] * B[r0 .. r0 + kr, c0 .. c0 + nc], then the
  // epilogue (its bias indexed by the block's columns, 0 .. nc). kr < 0: to
  // the last row; nc < 0: to the last column. With panels, c0 is a multiple of 32.
  void multiply(int64_t m, const float* a, int64_t lda, float* c, int64_t ldc, bool accumulate, int64_t r0 = 0,
                int64_t kr = -1, int64_t c0 = 0, int64_t nc = -1, const Epilogue& epilogue = {}) const;
  // The same on storage packed by pack() for a [k, n] operand.
  static void multiply(const float* packed, int64_t k, int64_t n, int64_t m, const float* a, int64_t lda, float* c,
                       int64_t ldc, bool accumulate, int64_t r0 = 0, int64_t kr = -1, int64_t c0 = 0, int64_t nc = -1,
                       const Epilogue& epilogue = {});

 private:
  int64_t k_ = 0, n_ = 0;
  WeightBuffer data_;
};

}  // namespace ccvpe
