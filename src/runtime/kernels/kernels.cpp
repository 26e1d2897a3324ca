// The runtime's hot loops, written once on GCC/Clang vector types and
// compiled once per ISA level (see kernels.hpp for why and how). The vector
// width follows the flags this file is compiled with: 16 floats with
// AVX-512, 8 with AVX2, 4 with SSE2 or NEON. -ffp-contract=fast makes
// a * b + c one fused multiply-add where the level has one.
//
// No standard or Eigen header may be included here (ODR, kernels.hpp).
#include "kernels.hpp"

#ifndef CCVPE_KERNEL_ISA
#error "CCVPE_KERNEL_ISA (the namespace: baseline, avx2, avx512, neon) must be defined"
#endif

namespace ccvpe::kernels::CCVPE_KERNEL_ISA {
namespace {

#if defined(__AVX512F__)
constexpr int kBytes = 64;
// 12 x 32 tiles: 24 accumulators + 2 B vectors + 1 broadcast of 32 registers;
// a half panel (<= 16 columns) 24 x 16.
constexpr int kMr = 12, kMrHalf = 24;
#elif defined(__AVX2__)
constexpr int kBytes = 32;
// 16 registers: 6 x 16 (12 accumulators + 2 B + 1 broadcast), a 32-column
// panel in two passes.
constexpr int kMr = 6, kMrHalf = 6;
#elif defined(__aarch64__)
constexpr int kBytes = 16;
// 32 registers: 6 x 16 in 24 accumulators + 4 B + 1 broadcast.
constexpr int kMr = 6, kMrHalf = 6;
#else
constexpr int kBytes = 16;
// SSE2's 16 registers: 6 x 8 (12 accumulators + 2 B + 1 broadcast).
constexpr int kMr = 6, kMrHalf = 6;
#endif
constexpr int kW = kBytes / 4;  // floats per vector

typedef float V __attribute__((vector_size(kBytes)));
typedef int VI __attribute__((vector_size(kBytes)));

// Columns one micro-kernel call covers: the whole panel where the registers
// allow, else a part of it (kNv vectors).
#if defined(__AVX512F__)
constexpr int kNv = 2;
#elif defined(__AVX2__) || defined(__aarch64__)
constexpr int kNv = 16 / kW;
#else
constexpr int kNv = 2;
#endif
constexpr int kCols = kNv * kW;  // <= kPanel, divides it

inline V load(const float* p) {
  V v;
  __builtin_memcpy(&v, p, sizeof v);
  return v;
}
inline void store(float* p, V v) { __builtin_memcpy(p, &v, sizeof v); }
inline V splat(float s) { return s - V{}; }  // s - (+0) is s exactly (-0 too), so this is a plain broadcast
inline int64_t min64(int64_t a, int64_t b) { return a < b ? a : b; }
inline int64_t max64(int64_t a, int64_t b) { return a > b ? a : b; }
inline V vmax(V a, V b) {
  const VI gt = a > b;
  return (V)(((VI)a & gt) | ((VI)b & ~gt));
}
inline V vmin(V a, V b) {
  const VI lt = a < b;
  return (V)(((VI)a & lt) | ((VI)b & ~lt));
}

// exp(x) for x in [-87.3, 88.7] (clamped outside), Cephes' expf: x = n ln2 + r,
// |r| <= ln2 / 2, a degree-5 polynomial for e^r, 2^n from the exponent bits.
// About 1 ulp.
inline V vexp(V x) {
  x = vmin(vmax(x, splat(-87.3f)), splat(88.7f));
  const V t = x * splat(1.44269504088896341f);
  const V magic = splat(12582912.0f);  // 1.5 * 2^23: adding it rounds to an integer
  const V n = (t + magic) - magic;
  V r = x - n * splat(0.693359375f);
  r = r - n * splat(-2.12194440e-4f);
  V p = splat(1.9875691500e-4f);
  p = p * r + splat(1.3981999507e-3f);
  p = p * r + splat(8.3334519073e-3f);
  p = p * r + splat(4.1665795894e-2f);
  p = p * r + splat(1.6666665459e-1f);
  p = p * r + splat(5.0000001201e-1f);
  const V e = p * (r * r) + r + splat(1.0f);
  const VI bits = (__builtin_convertvector(n, VI) + 127) << 23;
  return e * (V)bits;
}

inline V act_v(V x, int act) {
  switch (act) {
    case kActReLU: return vmax(x, V{});
    case kActSwish: return x / (splat(1.0f) + vexp(-x));
    case kActSigmoid: return splat(1.0f) / (splat(1.0f) + vexp(-x));
    default: return x;
  }
}

// ------------------------------------------------------------------ GEMM

// What the last block of k does to each result as it is stored:
// act(value + bias[column]) (bias null: none). The same arithmetic as a
// separate bias_activate pass over the stored results, so the same bits.
struct Epi {
  const float* bias;  // at the block's first column
  int act;
  bool on() const { return bias != nullptr || act != kActNone; }
  V apply(V x, const float* b) const { return act_v(bias ? x + load(b) : x, act); }
};
constexpr Epi kNoEpi{nullptr, kActNone};

// The cache lines of one micro-kernel row of a panel (kCols floats).
inline void prefetch_row(const float* p) {
  for (int l = 0; l < (kCols * 4 + 63) / 64; ++l) __builtin_prefetch(p + l * 16);
}

// c[R, kNv*kW (first `cols` valid)] (+)= a[R, kc] * b[kc, 32-stride panel], then the epilogue.
// With Prefetch, `next` is the same columns of the panel block the next call
// reads, fetched a row per step: weights read once a call would otherwise
// wait on memory at each 4 KiB page of their 32 KiB blocks.
template <int R, bool Prefetch>
void micro(int64_t kc, const float* a, int64_t lda, const float* b, float* c, int64_t ldc, int64_t cols,
           bool accumulate, Epi epi, const float* next) {
  V acc[R][kNv];
#pragma GCC unroll 32
  for (int i = 0; i < R; ++i)
#pragma GCC unroll 4
    for (int j = 0; j < kNv; ++j) acc[i][j] = V{};
  for (int64_t p = 0; p < kc; ++p) {
    if constexpr (Prefetch) prefetch_row(next + p * kPanel);
    V bv[kNv];
#pragma GCC unroll 4
    for (int j = 0; j < kNv; ++j) bv[j] = load(b + p * kPanel + j * kW);
#pragma GCC unroll 32
    for (int i = 0; i < R; ++i) {
      const V ai = splat(a[i * lda + p]);
#pragma GCC unroll 4
      for (int j = 0; j < kNv; ++j) acc[i][j] += ai * bv[j];
    }
  }
  if (cols == kCols) {
    if (epi.on()) {
      for (int i = 0; i < R; ++i)
        for (int j = 0; j < kNv; ++j) {
          float* ci = c + i * ldc + j * kW;
          store(ci, epi.apply(accumulate ? acc[i][j] + load(ci) : acc[i][j], epi.bias + j * kW));
        }
      return;
    }
#pragma GCC unroll 32
    for (int i = 0; i < R; ++i)
#pragma GCC unroll 4
      for (int j = 0; j < kNv; ++j) {
        float* ci = c + i * ldc + j * kW;
        store(ci, accumulate ? acc[i][j] + load(ci) : acc[i][j]);
      }
    return;
  }
  float bias[kCols] = {};
  if (epi.bias)
    for (int64_t j = 0; j < cols; ++j) bias[j] = epi.bias[j];
  for (int i = 0; i < R; ++i) {
    float t[kCols];
    float* ci = c + i * ldc;
    for (int j = 0; j < kNv; ++j) store(t + j * kW, acc[i][j]);
    for (int64_t j = 0; j < cols; ++j) t[j] = accumulate ? ci[j] + t[j] : t[j];
    if (epi.on())
      for (int j = 0; j < kNv; ++j) store(t + j * kW, epi.apply(load(t + j * kW), bias + j * kW));
    for (int64_t j = 0; j < cols; ++j) ci[j] = t[j];
  }
}

// One vector of columns, more rows: for panels of <= kW columns (AVX-512's
// 16-channel Winograd products).
template <int R>
void micro_half(int64_t kc, const float* a, int64_t lda, const float* b, float* c, int64_t ldc, int64_t cols,
                bool accumulate, Epi epi, const float*) {
  V acc[R];
#pragma GCC unroll 32
  for (int i = 0; i < R; ++i) acc[i] = V{};
  for (int64_t p = 0; p < kc; ++p) {
    const V bv = load(b + p * kPanel);
#pragma GCC unroll 32
    for (int i = 0; i < R; ++i) acc[i] += splat(a[i * lda + p]) * bv;
  }
  if (cols == kW) {
    for (int i = 0; i < R; ++i) {
      float* ci = c + i * ldc;
      const V x = accumulate ? acc[i] + load(ci) : acc[i];
      store(ci, epi.on() ? epi.apply(x, epi.bias) : x);
    }
    return;
  }
  float bias[kW] = {};  // the columns' bias, zero-padded to a vector
  if (epi.bias)
    for (int64_t j = 0; j < cols; ++j) bias[j] = epi.bias[j];
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
    float t[kW];
    store(t, acc[i]);
    for (int64_t j = 0; j < cols; ++j) t[j] = accumulate ? ci[j] + t[j] : t[j];
    if (epi.on()) store(t, epi.apply(load(t), bias));
    for (int64_t j = 0; j < cols; ++j) ci[j] = t[j];
  }
}

using Micro = void (*)(int64_t, const float*, int64_t, const float*, float*, int64_t, int64_t, bool, Epi,
                       const float*);

#define CCVPE_MICROS(f)                                                                                      \
  {nullptr, f<1>,  f<2>,  f<3>,  f<4>,  f<5>,  f<6>,  f<7>,  f<8>,  f<9>,  f<10>, f<11>, f<12>,             \
   f<13>,   f<14>, f<15>, f<16>, f<17>, f<18>, f<19>, f<20>, f<21>, f<22>, f<23>, f<24>}
constexpr int kMaxR = 24;
static_assert(kMr <= kMaxR && kMrHalf <= kMaxR, "tile rows");
template <int R>
constexpr Micro micro_plain = micro<R, false>;
template <int R>
constexpr Micro micro_prefetch = micro<R, true>;
const Micro kMicro[kMaxR + 1] = CCVPE_MICROS(micro_plain);
const Micro kMicroPrefetch[kMaxR + 1] = CCVPE_MICROS(micro_prefetch);
const Micro kMicroHalf[kMaxR + 1] = CCVPE_MICROS(micro_half);
#undef CCVPE_MICROS

// c[m, nr] (+)= a[m, kc] * panel[kc, nr], nr <= 32, panel rows 32 apart; epi.bias at the panel's first column.
// `next` (or null): the panel block read after this one, fetched during the first row tile.
void panel_product(int64_t m, int64_t nr, int64_t kc, const float* a, int64_t lda, const float* panel, float* c,
                   int64_t ldc, bool accumulate, Epi epi, const float* next = nullptr) {
  if (nr <= kW && kMrHalf != kMr) {
    for (int64_t i0 = 0; i0 < m; i0 += kMrHalf) {
      const int64_t mr = min64(kMrHalf, m - i0);
      kMicroHalf[mr](kc, a + i0 * lda, lda, panel, c + i0 * ldc, ldc, nr, accumulate, epi, nullptr);
    }
    return;
  }
  for (int64_t j0 = 0; j0 < nr; j0 += kCols) {
    const int64_t cols = min64(kCols, nr - j0);
    const Epi e{epi.bias ? epi.bias + j0 : nullptr, epi.act};
    for (int64_t i0 = 0; i0 < m; i0 += kMr) {
      const int64_t mr = min64(kMr, m - i0);
      const bool fetch = next && i0 == 0;
      (fetch ? kMicroPrefetch : kMicro)[mr](kc, a + i0 * lda, lda, panel + j0, c + i0 * ldc + j0, ldc, cols, accumulate,
                                            e, fetch ? next + j0 : nullptr);
    }
  }
}

// Sums of kW vectors' lanes as one vector, lane r the sum of x[r]'s lanes,
// in the same pairwise order as folding one vector in halves (lane l +=
// lane l + kW/2, then + kW/4, ...). Step S pairs x[r] with x[r + S]: in
// blocks of S lanes, the even blocks of both plus the odd ones, so x[r]
// ends up holding S partial sums of each of its 2 kW / (2 S) rows, in order.
template <int... I>
struct Lanes {};
template <int N, int... I>
struct MakeLanes : MakeLanes<N - 1, N - 1, I...> {};
template <int... I>
struct MakeLanes<0, I...> {
  using type = Lanes<I...>;
};
constexpr int even_block(int s, int p) { return (p / s % 2 ? kW : 0) + (p / s & ~1) * s + p % s; }
template <int S, int... P>
inline V fold(V a, V b, Lanes<P...>) {
  return __builtin_shufflevector(a, b, even_block(S, P)...) + __builtin_shufflevector(a, b, (even_block(S, P) + S)...);
}
template <int S>
inline void fold_rows(V* x) {
  for (int r = 0; r < S; ++r) x[r] = fold<S>(x[r], x[r + S], typename MakeLanes<kW>::type{});
  if constexpr (S > 1) fold_rows<S / 2>(x);
}

// Few columns (the 1- and 2-output heads): dot products along k, B given as
// columns bt[j][k] (row stride ldbt). A's rows and B's columns may come in
// `segs` pieces of k floats, equally spaced (an implicit conv's kernel rows:
// A row i's piece s at a + s * as + i * lda, B column j's at bt + s * bs + j
// * ldbt), summed as one. Lanes hold k mod kW, summed pairwise at the end:
// kW rows at a time with fold_rows, the rest one by one; then the pieces'
// last k - kv products in order, and store(c, i, j, sum) writes the element.
template <class Store>
void columns_products(int64_t m, int64_t n, int64_t segs, int64_t k, const float* a, int64_t as, int64_t lda,
                      const float* bt, int64_t bs, int64_t ldbt, Store store_sum) {
  const int64_t kv = k / kW * kW;
  auto tail = [&](int64_t i, int64_t j, float sum) {
    if (kv == k) return sum;
    for (int64_t s = 0; s < segs; ++s) {
      const float* ai = a + s * as + i * lda;
      const float* bj = bt + s * bs + j * ldbt;
      for (int64_t p = kv; p < k; ++p) sum += ai[p] * bj[p];
    }
    return sum;
  };
  int64_t i0 = 0;
  for (; i0 + kW <= m; i0 += kW)
    for (int64_t j = 0; j < n; ++j) {
      V acc[kW];
      for (int r = 0; r < kW; ++r) acc[r] = V{};
      for (int64_t s = 0; s < segs; ++s) {
        const float* as0 = a + s * as + i0 * lda;
        const float* bj = bt + s * bs + j * ldbt;
        for (int64_t p = 0; p < kv; p += kW) {
          const V bv = load(bj + p);
#pragma GCC unroll 16
          for (int r = 0; r < kW; ++r) acc[r] += load(as0 + r * lda + p) * bv;
        }
      }
      fold_rows<kW / 2>(acc);
      float sums[kW];
      store(sums, acc[0]);
      for (int r = 0; r < kW; ++r) store_sum(i0 + r, j, tail(i0 + r, j, sums[r]));
    }
  for (int64_t i = i0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) {
      V acc = V{};
      for (int64_t s = 0; s < segs; ++s) {
        const float* ai = a + s * as + i * lda;
        const float* bj = bt + s * bs + j * ldbt;
        for (int64_t p = 0; p < kv; p += kW) acc += load(ai + p) * load(bj + p);
      }
      float lanes[kW];
      store(lanes, acc);
      for (int w = kW / 2; w >= 1; w /= 2)
        for (int l = 0; l < w; ++l) lanes[l] += lanes[l + w];
      store_sum(i, j, tail(i, j, lanes[0]));
    }
}

void gemm_columns(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* bt, int64_t ldbt, float* c,
                  int64_t ldc, bool accumulate) {
  columns_products(m, n, 1, k, a, 0, lda, bt, 0, ldbt, [&](int64_t i, int64_t j, float sum) {
    float& ci = c[i * ldc + j];
    ci = accumulate ? ci + sum : sum;
  });
}

void gemm_columns_segments(int64_t m, int64_t n, int64_t segs, int64_t k, const float* a, int64_t as, int64_t lda,
                           const float* bt, int64_t bs, int64_t ldbt, const float* bias, float* c, int64_t ldc) {
  columns_products(m, n, segs, k, a, as, lda, bt, bs, ldbt,
                   [&](int64_t i, int64_t j, float sum) { c[i * ldc + j] = bias[j] + sum; });
}

void gemm_packed(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* bp, int64_t ldp, float* c,
                 int64_t ldc, bool accumulate, const float* bias, int act) {
  if (m <= 0 || n <= 0) return;
  if (k <= 0) {
    if (!accumulate)
      for (int64_t i = 0; i < m; ++i)
        for (int64_t j = 0; j < n; ++j) c[i * ldc + j] = 0.0f;
    if (bias || act != kActNone)
      for (int64_t i = 0; i < m; ++i)
        for (int64_t j = 0; j < n; ++j) {
          float t[kW];
          store(t, act_v(splat(c[i * ldc + j] + (bias ? bias[j] : 0.0f)), act));
          c[i * ldc + j] = t[0];
        }
    return;
  }
  for (int64_t k0 = 0; k0 < k; k0 += kDepth) {
    const int64_t kc = min64(kDepth, k - k0);
    const bool last = k0 + kc == k;
    for (int64_t n0 = 0; n0 < n; n0 += kPanel) {
      const float* panel = bp + n0 / kPanel * ldp + k0 * kPanel;
      const float* next = n0 + kPanel < n ? panel + ldp : last ? nullptr : bp + (k0 + kc) * kPanel;
      const Epi epi = last ? Epi{bias ? bias + n0 : nullptr, act} : kNoEpi;
      panel_product(m, min64(kPanel, n - n0), kc, a + k0, lda, panel, c + n0, ldc, accumulate || k0 > 0, epi, next);
    }
  }
}

void gemm(int64_t m, int64_t n, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c,
          int64_t ldc, bool accumulate) {
  if (m <= 0 || n <= 0) return;
  if (k <= 0) {
    gemm_packed(m, n, k, a, lda, b, 0, c, ldc, accumulate, nullptr, kActNone);
    return;
  }
  if (n <= kColumnsMax) {
    // Columns of B as rows, a block of k at a time (stack-bounded).
    float bt[kColumnsMax * kDepth];
    for (int64_t k0 = 0; k0 < k; k0 += kDepth) {
      const int64_t kc = min64(kDepth, k - k0);
      for (int64_t j = 0; j < n; ++j)
        for (int64_t p = 0; p < kc; ++p) bt[j * kc + p] = b[(k0 + p) * ldb + j];
      gemm_columns(m, n, kc, a + k0, lda, bt, kc, c, ldc, accumulate || k0 > 0);
    }
    return;
  }
  alignas(64) float panel[kDepth * kPanel];
  for (int64_t k0 = 0; k0 < k; k0 += kDepth) {
    const int64_t kc = min64(kDepth, k - k0);
    for (int64_t n0 = 0; n0 < n; n0 += kPanel) {
      const int64_t nr = min64(kPanel, n - n0);
      for (int64_t p = 0; p < kc; ++p) {  // [kc, nr] of B -> panel, zero-padded to 32 columns
        const float* src = b + (k0 + p) * ldb + n0;
        float* dst = panel + p * kPanel;
        for (int64_t j = 0; j < nr; ++j) dst[j] = src[j];
        for (int64_t j = nr; j < kPanel; ++j) dst[j] = 0.0f;
      }
      panel_product(m, nr, kc, a + k0, lda, panel, c + n0, ldc, accumulate || k0 > 0, kNoEpi);
    }
  }
}

// ------------------------------------------------------------ element-wise

// f over n floats, whole vectors then the tail through a padded vector.
template <class F>
inline void each_vector(float* p, int64_t n, F f) {
  int64_t i = 0;
  for (; i + kW <= n; i += kW) store(p + i, f(load(p + i), i));
  if (i < n) {
    float t[kW] = {};
    for (int64_t l = 0; l < n - i; ++l) t[l] = p[i + l];
    store(t, f(load(t), i));
    for (int64_t l = 0; l < n - i; ++l) p[i + l] = t[l];
  }
}

void activate(float* p, int64_t n, int act) {
  if (act == kActNone) return;
  each_vector(p, n, [act](V x, int64_t) { return act_v(x, act); });
}

void bias_activate(float* p, int64_t rows, int64_t stride, int64_t c, const float* bias, int act) {
  for (int64_t r = 0; r < rows; ++r) {
    float* row = p + r * stride;
    int64_t i = 0;
    for (; i + kW <= c; i += kW) store(row + i, act_v(load(row + i) + load(bias + i), act));
    if (i < c) {
      float t[kW] = {}, b[kW] = {};
      for (int64_t l = 0; l < c - i; ++l) t[l] = row[i + l], b[l] = bias[i + l];
      store(t, act_v(load(t) + load(b), act));
      for (int64_t l = 0; l < c - i; ++l) row[i + l] = t[l];
    }
  }
}

void add(float* y, const float* x, int64_t n) {
  int64_t i = 0;
  for (; i + kW <= n; i += kW) store(y + i, load(y + i) + load(x + i));
  for (; i < n; ++i) y[i] += x[i];
}

void scale_channels(float* x, const float* s, int64_t pixels, int64_t c) {
  for (int64_t p = 0; p < pixels; ++p) {
    float* v = x + p * c;
    int64_t i = 0;
    for (; i + kW <= c; i += kW) store(v + i, load(v + i) * load(s + i));
    for (; i < c; ++i) v[i] *= s[i];
  }
}

void sum_channels(const float* x, int64_t pixels, int64_t c, double* sum) {
  for (int64_t p = 0; p < pixels; ++p) {
    const float* v = x + p * c;
#pragma omp simd
    for (int64_t i = 0; i < c; ++i) sum[i] += v[i];
  }
}

// out[p * out_stride + k] = x[p * c + k] / max(||x_p||, 1e-12), each norm
// summed in double (in this level's vector lanes, then across them).
void l2_normalize_pixels(const float* x, int64_t pixels, int64_t c, float* out, int64_t out_stride) {
  for (int64_t p = 0; p < pixels; ++p) {
    const float* __restrict v = x + p * c;
    float* __restrict o = out + p * out_stride;
    double norm2 = 0.0;
#pragma omp simd reduction(+ : norm2)
    for (int64_t k = 0; k < c; ++k) norm2 += static_cast<double>(v[k]) * v[k];
    const double norm = __builtin_sqrt(norm2);
    const float inv = static_cast<float>(1.0 / (norm < 1e-12 ? 1e-12 : norm));  // NaN stays NaN, as std::max
#pragma omp simd
    for (int64_t k = 0; k < c; ++k) o[k] = v[k] * inv;
  }
}

void copy_rows(float* dst, int64_t ds, const float* src, int64_t ss, int64_t n, int64_t rows) {
  for (int64_t r = 0; r < rows; ++r, dst += ds, src += ss) {
    int64_t i = 0;
    for (; i + kW <= n; i += kW) store(dst + i, load(src + i));
    for (; i < n; ++i) dst[i] = src[i];
  }
}

void add_bias(float* dst, int64_t ds, const float* src, int64_t ss, const float* bias, int64_t n, int64_t rows) {
  for (int64_t r = 0; r < rows; ++r, dst += ds, src += ss) {
    int64_t i = 0;
    for (; i + kW <= n; i += kW) store(dst + i, load(src + i) + load(bias + i));
    for (; i < n; ++i) dst[i] = src[i] + bias[i];
  }
}

// ------------------------------------------------------------- depthwise

// Per output pixel, the taps inside the map (or wrapped) are listed once;
// then each block of kW channels sums them in a register and is stored once,
// with bias and activation. Pixels whose whole window lies inside the map
// (most of them) take every tap at a fixed offset from the window's corner.
inline void depthwise_pixel(const DepthwiseParams& d, const float* const* in_tap, const float* const* w_tap, int taps,
                            float* op) {
  const int64_t c = d.c;
  int64_t k = 0;
  for (; k + kW <= c; k += kW) {
    V acc = load(d.bias + k);
    for (int t = 0; t < taps; ++t) acc += load(in_tap[t] + k) * load(w_tap[t] + k);
    store(op + k, act_v(acc, d.act));
  }
  if (k < c) {
    float a[kW] = {};
    for (int64_t l = 0; l < c - k; ++l) {
      float sum = d.bias[k + l];
      for (int t = 0; t < taps; ++t) sum += in_tap[t][k + l] * w_tap[t][k + l];
      a[l] = sum;
    }
    store(a, act_v(load(a), d.act));
    for (int64_t l = 0; l < c - k; ++l) op[k + l] = a[l];
  }
}

// kPixels neighbouring output pixels whose windows lie inside the map, the
// first window's taps at corner + offset[t], each next one `step` floats on:
// independent sums in flight (one pixel's 25 taps of a 5x5 kernel are a
// dependent chain) and each weight vector loaded once for all of them. Each
// pixel's sum is made in the same order as depthwise_pixel's, so the same bits.
constexpr int kPixels = 4;
inline void depthwise_pixels(const DepthwiseParams& d, const float* corner, const int64_t* offset, int taps,
                             int64_t step, float* op) {
  const int64_t c = d.c;
  int64_t k = 0;
  for (; k + kW <= c; k += kW) {
    const V b = load(d.bias + k);
    V acc[kPixels];
    for (int p = 0; p < kPixels; ++p) acc[p] = b;
    for (int t = 0; t < taps; ++t) {
      const V w = load(d.weights + t * c + k);
      const float* in = corner + offset[t] + k;
#pragma GCC unroll 4
      for (int p = 0; p < kPixels; ++p) acc[p] += load(in + p * step) * w;
    }
    for (int p = 0; p < kPixels; ++p) store(op + p * c + k, act_v(acc[p], d.act));
  }
  if (k < c) {  // the last (< kW) channels, pixel by pixel as depthwise_pixel makes them
    DepthwiseParams tail = d;
    tail.c = c - k;
    tail.bias = d.bias + k;
    const float* in_tap[64];
    const float* w_tap[64];
    for (int p = 0; p < kPixels; ++p) {
      for (int t = 0; t < taps; ++t) in_tap[t] = corner + p * step + offset[t] + k, w_tap[t] = d.weights + t * c + k;
      depthwise_pixel(tail, in_tap, w_tap, taps, op + p * c + k);
    }
  }
}

void depthwise_rows(const DepthwiseParams& d, int64_t y0, int64_t y1) {
  const int64_t c = d.c;
  constexpr int kMaxTaps = 64;  // kernels up to 8 x 8 (EfficientNet's are 3 x 3 and 5 x 5)
  const float* in_tap[kMaxTaps];
  const float* w_tap[kMaxTaps];
  int64_t offset[kMaxTaps];  // tap (ky, kx) from the window's corner
  const int all = d.kh * d.kw;
  for (int t = 0; t < all; ++t) offset[t] = (t / d.kw * d.w + t % d.kw) * c;
  // Outputs [xa, xb) read columns inside the map only.
  int64_t xa = 0;
  while (xa < d.wo && xa * d.stride - d.pad_left < 0) ++xa;
  int64_t xb = xa;
  while (xb < d.wo && xb * d.stride - d.pad_left + d.kw <= d.w) ++xb;
  for (int64_t y = y0; y < y1; ++y) {
    const int64_t iy0 = y * d.stride - d.pad_top;
    const bool inner_row = iy0 >= 0 && iy0 + d.kh <= d.h;
    for (int64_t xo = 0; xo < d.wo; ++xo) {
      float* op = d.out + (y * d.wo + xo) * c;
      if (inner_row && xo >= xa && xo + kPixels <= xb) {
        const float* corner = d.in + ((iy0 - d.row0) * d.w + xo * d.stride - d.pad_left) * c;
        depthwise_pixels(d, corner, offset, all, d.stride * c, op);
        xo += kPixels - 1;
        continue;
      }
      if (inner_row && xo >= xa && xo < xb) {
        const float* corner = d.in + ((iy0 - d.row0) * d.w + xo * d.stride - d.pad_left) * c;
        for (int t = 0; t < all; ++t) in_tap[t] = corner + offset[t], w_tap[t] = d.weights + t * c;
        depthwise_pixel(d, in_tap, w_tap, all, op);
        continue;
      }
      int taps = 0;
      for (int ky = 0; ky < d.kh; ++ky) {
        const int64_t iy = iy0 + ky;
        if (iy < 0 || iy >= d.h) continue;
        for (int kx = 0; kx < d.kw; ++kx) {
          int64_t ix = xo * d.stride - d.pad_left + kx;
          if (ix < 0 || ix >= d.w) {
            if (!d.circular) continue;
            ix = ((ix % d.w) + d.w) % d.w;
          }
          in_tap[taps] = d.in + ((iy - d.row0) * d.w + ix) * c;
          w_tap[taps] = d.weights + (static_cast<int64_t>(ky) * d.kw + kx) * c;
          ++taps;
        }
      }
      depthwise_pixel(d, in_tap, w_tap, taps, op);
    }
  }
}

// -------------------------------------------------------------- Winograd
//
// Lavin & Gray's F(4, 3) with points 0, +-1, +-2, inf:
//   Y = A^T [ (G g G^T) .* (B^T d B) ] A   per 6x6 input tile d -> 4x4 output tile.

// r_k = (B^T d)_k over n channels, six input vectors in, six out, with the
// terms the rows share made once (14 operations a channel instead of 22):
//   r0 = 4 d0 - 5 d2 + d4            r5 = 4 d1 - 5 d3 + d5
//   r1, r2 = (d4 - 4 d2) +- (d3 - 4 d1)
//   r3, r4 = (d4 - d2) +- 2 (d3 - d1)
inline void input_transform(const float* const d[6], float* const r[6], int64_t n) {
  const float *__restrict d0 = d[0], *__restrict d1 = d[1], *__restrict d2 = d[2], *__restrict d3 = d[3],
                           *__restrict d4 = d[4], *__restrict d5 = d[5];
  float *__restrict r0 = r[0], *__restrict r1 = r[1], *__restrict r2 = r[2], *__restrict r3 = r[3],
                     *__restrict r4 = r[4], *__restrict r5 = r[5];
#pragma omp simd
  for (int64_t c = 0; c < n; ++c) {
    const float a = d4[c] - 4 * d2[c], b = d3[c] - 4 * d1[c];
    const float e = d4[c] - d2[c], f = 2 * (d3[c] - d1[c]);
    r0[c] = (d4[c] - 5 * d2[c]) + 4 * d0[c];
    r1[c] = a + b;
    r2[c] = a - b;
    r3[c] = e + f;
    r4[c] = e - f;
    r5[c] = (d5[c] - 5 * d3[c]) + 4 * d1[c];
  }
}

// o_k = (A^T m)_k (+ bias when kBias, then ReLU when kReLU), six in, four out.
template <bool kBias, bool kReLU>
inline void output_transform(const float* const m[6], float* const o[4], const float* __restrict bias, int64_t n) {
  const float *__restrict m0 = m[0], *__restrict m1 = m[1], *__restrict m2 = m[2], *__restrict m3 = m[3],
                           *__restrict m4 = m[4], *__restrict m5 = m[5];
  float *__restrict o0 = o[0], *__restrict o1 = o[1], *__restrict o2 = o[2], *__restrict o3 = o[3];
#pragma omp simd
  for (int64_t c = 0; c < n; ++c) {
    const float a = m1[c] + m2[c], b = m1[c] - m2[c], p = m3[c] + m4[c], q = m3[c] - m4[c];
    float y0 = m0[c] + a + p, y1 = b + 2 * q, y2 = a + 4 * p, y3 = b + 8 * q + m5[c];
    if (kBias) y0 += bias[c], y1 += bias[c], y2 += bias[c], y3 += bias[c];
    if (kReLU) {
      y0 = y0 > 0.0f ? y0 : 0.0f, y1 = y1 > 0.0f ? y1 : 0.0f;
      y2 = y2 > 0.0f ? y2 : 0.0f, y3 = y3 > 0.0f ? y3 : 0.0f;
    }
    o0[c] = y0, o1[c] = y1, o2[c] = y2, o3[c] = y3;
  }
}

// Row i of G = [1/4 0 0; -1/6 -1/6 -1/6; -1/6 1/6 -1/6; 1/24 1/12 1/6;
// 1/24 -1/12 1/6; 0 0 1] applied to (x0, x1, x2), without its zeros.
inline V g_row(int i, V x0, V x1, V x2) {
  switch (i) {
    case 0: return x0 * splat(0.25f);
    case 1: return (x0 + x1 + x2) * splat(-1.0f / 6);
    case 2: return (x0 - x1 + x2) * splat(-1.0f / 6);
    case 3: return x0 * splat(1.0f / 24) + x1 * splat(1.0f / 12) + x2 * splat(1.0f / 6);
    case 4: return x0 * splat(1.0f / 24) - x1 * splat(1.0f / 12) + x2 * splat(1.0f / 6);
    default: return x2;
  }
}

void winograd_weights(const float* g, int64_t ci, int64_t p0, int64_t c0, int64_t c1, float* u, int64_t stride) {
  // Row (tap, c) of the panel: 32 contiguous floats; so is U[e]'s row c - c0.
  const float* gp = g + p0 * 9 * ci;
  for (int64_t c = c0; c < c1; ++c)
    for (int64_t l = 0; l < kPanel; l += kW) {
      V x[9];
      for (int tap = 0; tap < 9; ++tap) x[tap] = load(gp + (tap * ci + c) * kPanel + l);
      V t[6][3];  // G g: G's rows down each column kx of the 3x3 taps
#pragma GCC unroll 6
      for (int i = 0; i < 6; ++i)
        for (int kx = 0; kx < 3; ++kx) t[i][kx] = g_row(i, x[kx], x[3 + kx], x[6 + kx]);
#pragma GCC unroll 6
      for (int i = 0; i < 6; ++i)
#pragma GCC unroll 6
        for (int j = 0; j < 6; ++j)
          store(u + (6 * i + j) * stride + (c - c0) * kPanel + l, g_row(j, t[i][0], t[i][1], t[i][2]));
    }
}

void winograd_input(const WinogradBlock& b) {
  const int64_t ci = b.cin, cmax = max64(b.cin, b.cout);
  const float* in[6];
  float* dst[6];
  for (int64_t ty = b.ty0; ty < b.ty1; ++ty)
    for (int64_t tx = 0; tx < b.tiles_x; ++tx) {
      const int64_t t = ty * b.tiles_x + tx - b.t0;
      // Columns j of the 6x6 tile, straight from the input (zeros outside):
      // r[i][j] = (B^T d)[i] over the tile's rows i.
      for (int j = 0; j < 6; ++j) {
        const int64_t ix = tx * 4 - 1 + j;
        for (int i = 0; i < 6; ++i) {
          const int64_t iy = ty * 4 - 1 + i;
          in[i] = ix < 0 || ix >= b.w || iy < 0 || iy >= b.h ? b.zeros : b.in + (iy * b.w + ix) * ci;
          dst[i] = b.r + (i * 6 + j) * cmax;
        }
        input_transform(in, dst, ci);
      }
      // Rows i, scattered into V[e = i*6 + j][t].
      for (int i = 0; i < 6; ++i) {
        for (int j = 0; j < 6; ++j) {
          in[j] = b.r + (i * 6 + j) * cmax;
          dst[j] = b.v + (i * 6 + j) * b.vs + t * ci;
        }
        input_transform(in, dst, ci);
      }
    }
}

void winograd_output(const WinogradBlock& b) {
  const int64_t co = b.cout, cmax = max64(b.cin, b.cout);
  const bool relu = b.act == kActReLU, fused = relu || b.act == kActNone;
  const float* mk[6];
  float* ok[4];
  for (int64_t ty = b.ty0; ty < b.ty1; ++ty)
    for (int64_t tx = 0; tx < b.tiles_x; ++tx) {
      const int64_t t = ty * b.tiles_x + tx - b.t0;
      // Columns j: r[i][j] = (A^T m)[i] over the rows of M[e][t].
      for (int j = 0; j < 6; ++j) {
        for (int i = 0; i < 6; ++i) mk[i] = b.m + (i * 6 + j) * b.ms + t * co;
        for (int i = 0; i < 4; ++i) ok[i] = b.r + (i * 6 + j) * cmax;
        output_transform<false, false>(mk, ok, nullptr, co);
      }
      // Rows i -> the tile's four outputs in that row, with bias and
      // activation, straight into the output where they lie inside it.
      const int64_t valid = min64(4, b.w - tx * 4);
      for (int i = 0; i < 4; ++i) {
        const int64_t oy = ty * 4 + i;
        if (oy >= b.h) break;
        for (int j = 0; j < 6; ++j) mk[j] = b.r + (i * 6 + j) * cmax;
        float* o = b.out + (oy * b.w + tx * 4) * co;
        for (int k = 0; k < 4; ++k) ok[k] = k < valid ? o + k * co : b.row + k * co;
        if (relu)
          output_transform<true, true>(mk, ok, b.bias, co);
        else
          output_transform<true, false>(mk, ok, b.bias, co);
        if (!fused) activate(o, valid * co, b.act);
      }
    }
}

#define CCVPE_STR2(x) #x
#define CCVPE_STR(x) CCVPE_STR2(x)
const Table kTable = {CCVPE_STR(CCVPE_KERNEL_ISA),
                      gemm_packed,
                      gemm_columns,
                      gemm_columns_segments,
                      gemm,
                      activate,
                      bias_activate,
                      add,
                      scale_channels,
                      sum_channels,
                      add_bias,
                      copy_rows,
                      l2_normalize_pixels,
                      depthwise_rows,
                      winograd_weights,
                      winograd_input,
                      winograd_output};

}  // namespace

const Table& table() { return kTable; }

}  // namespace ccvpe::kernels::CCVPE_KERNEL_ISA
