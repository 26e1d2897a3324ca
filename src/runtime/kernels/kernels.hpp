// The per-ISA kernel table: the hot inner loops of the runtime, compiled once
// per instruction-set level (kernels.cpp, built three times on x86-64 with
// that level's -m flags and CCVPE_KERNEL_ISA naming the namespace) and picked
// once per process from what the CPU reports (cpu.cpp).
//
// Why this scheme and not target attributes or whole-program -march: every
// kernel translation unit defines all its code inside its own namespace
// ccvpe::kernels::<isa> and includes no header with inline functions or
// templates (no standard library, no Eigen), so no AVX-512 instantiation of a
// shared inline symbol can be merged by the linker into the baseline path
// (the "ODR trap"). The test `kernel_symbols` checks this on the object files:
// they may define weak symbols only inside their own namespace.
//
// This header is shared by the kernels and their callers, so it holds only
// types and declarations.
#pragma once

#include <cstdint>

namespace ccvpe::kernels {

// Packed B operands are panels of kPanel columns (zero-padded): panel p
// holds rows 0..K-1 of columns [32p, 32p + 32) as [K][32], so any block of
// K rows of a panel is contiguous. The same layout for every ISA, so weights
// packed at load serve whichever level runs.
constexpr int64_t kPanel = 32;
constexpr int64_t kDepth = 256;  // K rows per block: 256 x 32 floats = 32 KiB, in L1
// Products with this many columns or fewer (the heads' 1 and 2 outputs) run
// as dot products along k, B kept as columns: a 32-column panel would waste
// 94 % of its lanes.
constexpr int64_t kColumnsMax = 4;

enum Act : int { kActNone = 0, kActReLU = 1, kActSwish = 2, kActSigmoid = 3 };

struct DepthwiseParams {
  const float* in;       // input rows row0 .. of [H, W, C] (all H rows when row0 = 0)
  const float* weights;  // [KH * KW, C]
  const float* bias;     // [C]
  float* out;            // [HO, WO, C]
  int64_t h, w, c, ho, wo;
  int kh, kw, stride, pad_top, pad_left;
  bool circular;  // wrap W (else zeros)
  int act;
  int64_t row0;  // the input row `in` starts at; outputs read rows from row0 on only
};

struct WinogradBlock {
  const float* in;  // [H, W, Cin]
  const float* zeros;  // >= max(Cin, Cout) zeros, read for taps outside the map
  int64_t h, w, cin, cout, tiles_x;
  int64_t ty0, ty1;  // tile rows of this block
  int64_t nt, t0;    // v and m hold nt tiles, row t for tile ty * tiles_x + tx = t0 + t
  float* v;          // [36][nt, Cin]   transformed input, V[e] at v + e * vs
  float* m;          // [36][nt, Cout]  products, M[e] at m + e * ms
  int64_t vs, ms;    // >= nt * Cin, nt * Cout: padded off multiples of 4 KiB (36 streams in one cache set)
  float* r;          // [36, max(Cin, Cout)] tile scratch
  float* row;        // [4, Cout] outputs falling outside the map
  float* out;        // [H, W, Cout]
  const float* bias;  // [Cout]
  int act;
};

struct Table {
  const char* name;
  // C[m, n] (+)= A[m, k] * B[k, n], A row-major with stride lda, B in
  // panels: panel p (columns 32p ..) at bp + p * ldp, its row r at + 32 r.
  // Each element is summed over k in one fixed order whatever m, n and the
  // block it falls in, so splits do not change results. Then, as it is
  // stored: C = act(C + bias[column]) (bias null: none; act kActNone: none),
  // the same bits as bias_activate after it.
  void (*gemm_packed)(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* bp, int64_t ldp,
                      float* c, int64_t ldc, bool accumulate, const float* bias, int act);
  // The same with B given as columns: column j at bt + j * ldbt (for n <= kColumnsMax).
  void (*gemm_columns)(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* bt, int64_t ldbt,
                       float* c, int64_t ldc, bool accumulate);
  // Few columns as in gemm_columns, A's rows and B's columns in `segs`
  // equally spaced pieces of k floats: A row i is a + s * as + i * lda for
  // s < segs, B column j is bt + s * bs + j * ldbt; C[i, j] = bias[j] + the
  // sum over all pieces, folded from the lanes once (an implicit conv's
  // kernel rows for the heads).
  void (*gemm_columns_segments)(int64_t m, int64_t n, int64_t segs, int64_t k, const float* a, int64_t as, int64_t lda,
                                const float* bt, int64_t bs, int64_t ldbt, const float* bias, float* c, int64_t ldc);
  // The same with B row-major (stride ldb), packed per call (as columns for n <= kColumnsMax).
  void (*gemm)(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c,
               int64_t ldc, bool accumulate);
  // In place on n floats.
  void (*activate)(float* p, int64_t n, int act);
  // rows of c channels, row stride `stride`: p += bias, then the activation.
  void (*bias_activate)(float* p, int64_t rows, int64_t stride, int64_t c, const float* bias, int act);
  // y[i] += x[i]
  void (*add)(float* y, const float* x, int64_t n);
  // x[p, c] *= s[c] over `pixels` rows of c
  void (*scale_channels)(float* x, const float* s, int64_t pixels, int64_t c);
  // sum[c] += x[p, c] over `pixels` rows of c, in double
  void (*sum_channels)(const float* x, int64_t pixels, int64_t c, double* sum);
  // dst[r * ds + i] = src[r * ss + i] + bias[i] for i < n, r < rows
  void (*add_bias)(float* dst, int64_t ds, const float* src, int64_t ss, const float* bias, int64_t n, int64_t rows);
  // dst[r * ds + i] = src[r * ss + i] for i < n, r < rows (short rows without a call each)
  void (*copy_rows)(float* dst, int64_t ds, const float* src, int64_t ss, int64_t n, int64_t rows);
  // out[p * out_stride + k] = x[p * c + k] / max(||x_p||, 1e-12) for p < pixels, k < c; norms in double.
  void (*l2_normalize_pixels)(const float* x, int64_t pixels, int64_t c, float* out, int64_t out_stride);
  // Output rows [y0, y1) of a depthwise conv, bias and activation included.
  void (*depthwise_rows)(const DepthwiseParams& p, int64_t y0, int64_t y1);
  // Winograd weights U = G g G^T of one panel (columns p0 .. p0 + 32) and
  // input channels [c0, c1), from 3x3 weights packed in panels (rows
  // (ky, kx, ci), k = 9 Cin): U[e] for e = 0..35, each [c1 - c0][32] at
  // u + e * stride.
  void (*winograd_weights)(const float* g, int64_t cin, int64_t p0, int64_t c0, int64_t c1, float* u, int64_t stride);
  // Winograd F(4x4, 3x3) transforms of one block of tile rows.
  void (*winograd_input)(const WinogradBlock& b);
  void (*winograd_output)(const WinogradBlock& b);
};

namespace baseline {
const Table& table();
}
namespace avx2 {
const Table& table();
}
namespace avx512 {
const Table& table();
}
namespace neon {
const Table& table();
}

}  // namespace ccvpe::kernels
