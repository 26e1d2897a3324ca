#include "ccvpe/layers.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "ccvpe/error.hpp"
#include "ccvpe/flops.hpp"
#include "ccvpe/gemm.hpp"
#include "ccvpe/parallel.hpp"

namespace ccvpe {
namespace {

using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ConstMap = Eigen::Map<const RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>;
using MutMap = Eigen::Map<RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>;

// Eigen's vectorised exp (a few ulp) instead of a scalar std::exp per element.
inline void activate(float* p, int64_t n, Activation act) {
  Eigen::Map<Eigen::ArrayXf> a(p, n);
  switch (act) {
    case Activation::None: break;
    case Activation::ReLU: a = a.max(0.0f); break;
    case Activation::Swish: a = a / (1.0f + (-a).exp()); break;
    case Activation::Sigmoid: a = 1.0f / (1.0f + (-a).exp()); break;
  }
}

// Adds bias[c] to rows of `c` channels, then applies the activation: the
// epilogue fused onto each output block while it is still in cache.
inline void bias_activate(float* out, int64_t rows, int64_t row_stride, int64_t c, const float* bias,
                          Activation act) {
  for (int64_t r = 0; r < rows; ++r) {
    float* p = out + r * row_stride;
    for (int64_t k = 0; k < c; ++k) p[k] += bias[k];
    activate(p, c, act);
  }
}

// A scratch buffer per thread, reused across calls so tiles do not allocate.
// 64-byte aligned like every Tensor: Eigen's vectorised reductions (GEMV,
// dot) peel by alignment, so a varying alignment would vary the rounding and
// make results differ from call to call.
float* scratch(std::size_t n) {
  thread_local Tensor buffer;
  if (buffer.size() < static_cast<int64_t>(n)) buffer = Tensor::uninitialized({static_cast<int64_t>(n)});
  return buffer.data();
}

void require_hwc(const Tensor& x, int64_t channels, const char* layer) {
  if (x.rank() != 3 || x.dim(2) != channels)
    throw Error(std::string(layer) + ": expected input [H, W, " + std::to_string(channels) + "], got " +
                shape_string(x.shape()));
}

}  // namespace

Padding static_same_padding(int kernel, int stride) {
  // TensorFlow-style "same" for a 224 input, which every stride divides:
  // total = max(k - s, 0), the odd pixel after.
  const int total = std::max(kernel - stride, 0);
  Padding p;
  p.top = p.left = total / 2;
  p.bottom = p.right = total - total / 2;
  return p;
}

int64_t conv_output_size(int64_t in, int kernel, int stride, int pad_before, int pad_after) {
  const int64_t span = in + pad_before + pad_after - kernel;
  if (span < 0) return 0;
  return span / stride + 1;
}

// ---------------------------------------------------------------- Conv2d

Conv2d::Conv2d(const float* w, const float* bias, int cin, int cout, int kh, int kw, int stride, Padding pad,
               int groups, PadMode mode, Activation act)
    : cin_(cin), cout_(cout), kh_(kh), kw_(kw), stride_(stride), groups_(groups), pad_(pad), mode_(mode),
      act_(act) {
  if (cin <= 0 || cout <= 0 || kh <= 0 || kw <= 0 || stride <= 0 || groups <= 0 || cin % groups ||
      cout % groups || pad.top < 0 || pad.bottom < 0 || pad.left < 0 || pad.right < 0)
    throw Error("Conv2d: invalid configuration cin=" + std::to_string(cin) + " cout=" + std::to_string(cout) +
                " kernel=" + std::to_string(kh) + "x" + std::to_string(kw) + " stride=" + std::to_string(stride) +
                " groups=" + std::to_string(groups));
  bias_.assign(static_cast<std::size_t>(cout), 0.0f);
  if (bias) std::copy_n(bias, cout, bias_.begin());
  const int taps = kh * kw;
  if (groups > 1 && groups == cin && groups == cout) {
    packed_.resize(static_cast<std::size_t>(taps) * cout);
    for (int c = 0; c < cout; ++c)
      for (int t = 0; t < taps; ++t) packed_[static_cast<std::size_t>(t) * cout + c] = w[c * taps + t];
    return;
  }
  const int cin_g = cin / groups, cout_g = cout / groups;
  const std::size_t k = static_cast<std::size_t>(taps) * cin_g;
  packed_.resize(k * cout_g * groups);
  // 16 outputs at a time: 16 sequential read streams, one cache line written
  // per (ci, t), instead of a store per line across the whole buffer.
  constexpr int kBlock = 16;
  for (int g = 0; g < groups; ++g)
    for (int o0 = 0; o0 < cout_g; o0 += kBlock) {
      const int o1 = std::min(cout_g, o0 + kBlock);
      for (int ci = 0; ci < cin_g; ++ci)
        for (int t = 0; t < taps; ++t) {
          float* dst = packed_.data() + g * k * cout_g + (static_cast<std::size_t>(t) * cin_g + ci) * cout_g;
          for (int o = o0; o < o1; ++o) dst[o] = w[((static_cast<std::size_t>(g) * cout_g + o) * cin_g + ci) * taps + t];
        }
    }
}

void Conv2d::fold_batchnorm(const BatchNorm& bn) {
  const std::size_t n = static_cast<std::size_t>(cout_);
  if (bn.gamma.size() != n || bn.beta.size() != n || bn.mean.size() != n || bn.var.size() != n)
    throw Error("fold_batchnorm: BatchNorm has " + std::to_string(bn.gamma.size()) + " channels, conv has " +
                std::to_string(cout_));
  std::vector<float> scale(n);
  for (std::size_t o = 0; o < n; ++o) {
    const double s = static_cast<double>(bn.gamma[o]) / std::sqrt(static_cast<double>(bn.var[o]) + bn.eps);
    scale[o] = static_cast<float>(s);
    bias_[o] = static_cast<float>((static_cast<double>(bias_[o]) - bn.mean[o]) * s + bn.beta[o]);
  }
  if (winograd_) throw Error("fold_batchnorm: fold before use_winograd()");
  // Both packings keep the output channel innermost within a group.
  const bool depthwise = groups_ > 1 && groups_ == cin_ && groups_ == cout_;
  const std::size_t cols = depthwise ? n : n / groups_;
  for (std::size_t i = 0; i < packed_.size(); ++i) {
    const std::size_t col = i % cols;
    const std::size_t group = depthwise ? 0 : i / (packed_.size() / groups_);
    packed_[i] *= scale[depthwise ? col : group * cols + col];
  }
}

Tensor Conv2d::forward(const Tensor& x, int threads) const {
  require_hwc(x, cin_, "Conv2d");
  if (winograd_) return forward_winograd(x, threads);
  if (groups_ > 1 && groups_ == cin_ && groups_ == cout_) return forward_depthwise(x, threads);
  if (groups_ == 1 && kh_ * kw_ > 1 && stride_ == 1 && mode_ == PadMode::Zero) {
    // Wide rows: one GEMM per (row, tap) straight from the input, which for
    // the 1- and 2-output heads beats GEMMs over whole bands 2:1.
    if (conv_output_size(x.dim(1), kw_, 1, pad_.left, pad_.right) >= kImplicitMinWidth)
      return forward_implicit(x, threads);
    return forward_shifted(x, threads);
  }
  return forward_gemm(x, threads);
}

// Implicit GEMM for stride-1, zero-padded convs on wide maps: per output row
// and tap, the run of input pixels the tap reads is one [n, Cin] x [Cin, Cout]
// product added into the output row, straight from the input. No im2col
// buffer (which for the 16 -> 1 head at 512 x 512 moves 144 floats per output).
Tensor Conv2d::forward_implicit(const Tensor& x, int threads) const {
  const int64_t h = x.dim(0), w = x.dim(1), ci = cin_, co = cout_;
  const int64_t ho = conv_output_size(h, kh_, 1, pad_.top, pad_.bottom);
  const int64_t wo = conv_output_size(w, kw_, 1, pad_.left, pad_.right);
  if (ho <= 0 || wo <= 0) throw Error("Conv2d: input " + shape_string(x.shape()) + " is smaller than the kernel");
  Tensor out = Tensor::uninitialized({ho, wo, co});
  count_flops(2 * ho * wo * co * kh_ * kw_ * ci);
  parallel_for(ho, threads, [&](int64_t y) {
    float* orow = out.data() + y * wo * co;
    for (int64_t xo = 0; xo < wo; ++xo) std::copy_n(bias_.data(), co, orow + xo * co);
    for (int ky = 0; ky < kh_; ++ky) {
      const int64_t iy = y - pad_.top + ky;
      if (iy < 0 || iy >= h) continue;
      for (int kx = 0; kx < kw_; ++kx) {
        // outputs xo read input column xo - left + kx, which must lie in [0, w)
        const int64_t x0 = std::max<int64_t>(0, pad_.left - kx), x1 = std::min<int64_t>(wo, w + pad_.left - kx);
        if (x1 <= x0) continue;
        ConstMap in(x.data() + (iy * w + x0 - pad_.left + kx) * ci, x1 - x0, ci, Eigen::OuterStride<>(ci));
        ConstMap wt(packed_.data() + (static_cast<int64_t>(ky) * kw_ + kx) * ci * co, ci, co, Eigen::OuterStride<>(co));
        MutMap o(orow + x0 * co, x1 - x0, co, Eigen::OuterStride<>(co));
        o.noalias() += in * wt;
      }
    }
    activate(orow, wo * co, act_);
  });
  return out;
}

// Narrower stride-1, zero-padded convs: one GEMM per tap on a zero-padded
// copy of a band of input rows, with no im2col buffer. In the copy, rows are
// Wp = W + left + right pixels wide; output (y, x) at flat index y * Wp + x
// reads padded pixel (y + ky, x + kx) at flat index y * Wp + x + ky * Wp + kx,
// so tap (ky, kx) is one [R * Wp, Cin] x [Cin, Cout] product on a contiguous
// window of the copy. The Wp - Wo columns past each output row are computed
// and dropped.
Tensor Conv2d::forward_shifted(const Tensor& x, int threads) const {
  const int64_t h = x.dim(0), w = x.dim(1), ci = cin_, co = cout_;
  const int64_t ho = conv_output_size(h, kh_, 1, pad_.top, pad_.bottom);
  const int64_t wo = conv_output_size(w, kw_, 1, pad_.left, pad_.right);
  if (ho <= 0 || wo <= 0) throw Error("Conv2d: input " + shape_string(x.shape()) + " is smaller than the kernel");
  const int64_t wp = w + pad_.left + pad_.right;
  Tensor out = Tensor::uninitialized({ho, wo, co});
  count_flops(2 * ho * wo * co * kh_ * kw_ * ci);
  // Bands of >= 2048 padded pixels, so each tap's weights are packed once for
  // a small map (conv6: 16 x 16, 1344 -> 640); threads share out blocks of
  // 256 output channels as well. Neither split depends on the thread count.
  const int64_t rows = std::min(ho, (2048 + wp - 1) / wp), bands = (ho + rows - 1) / rows;
  constexpr int64_t kColumns = 256;
  const int64_t col_blocks = (co + kColumns - 1) / kColumns;
  parallel_for(bands * col_blocks, threads, [&](int64_t job) {
    const int64_t y0 = job / col_blocks * rows, y1 = std::min(ho, y0 + rows), n = (y1 - y0) * wp;
    const int64_t c0 = job % col_blocks * kColumns, nc = std::min(kColumns, co - c0);
    // Padded rows y0 .. y1 + kh - 1, one more for the dropped columns' reads
    // past the band's last row; then the band's [n, nc] products.
    const int64_t in_rows = y1 - y0 + kh_;
    float* padded = scratch(static_cast<std::size_t>(in_rows * wp * ci + n * nc));
    float* prod = padded + in_rows * wp * ci;
    for (int64_t r = 0; r < in_rows; ++r) {
      float* dst = padded + r * wp * ci;
      const int64_t iy = y0 + r - pad_.top;
      if (iy < 0 || iy >= h) {
        std::fill_n(dst, wp * ci, 0.0f);
        continue;
      }
      std::fill_n(dst, pad_.left * ci, 0.0f);
      std::copy_n(x.data() + iy * w * ci, w * ci, dst + pad_.left * ci);
      std::fill_n(dst + (pad_.left + w) * ci, pad_.right * ci, 0.0f);
    }
    for (int ky = 0; ky < kh_; ++ky)
      for (int kx = 0; kx < kw_; ++kx)
        gemm(n, nc, ci, padded + (ky * wp + kx) * ci, ci,
             packed_.data() + (static_cast<int64_t>(ky) * kw_ + kx) * ci * co + c0, co, prod, nc, ky + kx > 0);
    for (int64_t y = y0; y < y1; ++y) {
      float* orow = out.data() + y * wo * co + c0;
      for (int64_t xo = 0; xo < wo; ++xo) std::copy_n(prod + ((y - y0) * wp + xo) * nc, nc, orow + xo * co);
      bias_activate(orow, wo, co, nc, bias_.data() + c0, act_);
    }
  });
  return out;
}

Tensor Conv2d::forward_depthwise(const Tensor& x, int threads) const {
  const int64_t h = x.dim(0), w = x.dim(1), c = cin_;
  const int64_t ho = conv_output_size(h, kh_, stride_, pad_.top, pad_.bottom);
  const int64_t wo = conv_output_size(w, kw_, stride_, pad_.left, pad_.right);
  if (ho <= 0 || wo <= 0) throw Error("Conv2d: input " + shape_string(x.shape()) + " is smaller than the kernel");
  Tensor out = Tensor::uninitialized({ho, wo, c});
  count_flops(2 * ho * wo * c * kh_ * kw_);
  const float* in = x.data();
  parallel_for(ho, threads, [&](int64_t y) {
    float* orow = out.data() + y * wo * c;
    for (int64_t xo = 0; xo < wo; ++xo) std::copy_n(bias_.data(), c, orow + xo * c);
    for (int ky = 0; ky < kh_; ++ky) {
      const int64_t iy = y * stride_ - pad_.top + ky;
      if (iy < 0 || iy >= h) continue;
      for (int kx = 0; kx < kw_; ++kx) {
        const float* wt = packed_.data() + (static_cast<int64_t>(ky) * kw_ + kx) * c;
        for (int64_t xo = 0; xo < wo; ++xo) {
          int64_t ix = xo * stride_ - pad_.left + kx;
          if (ix < 0 || ix >= w) {
            if (mode_ == PadMode::Zero) continue;
            ix = ((ix % w) + w) % w;
          }
          const float* ip = in + (iy * w + ix) * c;
          float* op = orow + xo * c;
          for (int64_t k = 0; k < c; ++k) op[k] += ip[k] * wt[k];
        }
      }
    }
    activate(orow, wo * c, act_);
  });
  return out;
}

Tensor Conv2d::forward_gemm(const Tensor& x, int threads) const {
  const int64_t h = x.dim(0), w = x.dim(1);
  const int64_t ho = conv_output_size(h, kh_, stride_, pad_.top, pad_.bottom);
  const int64_t wo = conv_output_size(w, kw_, stride_, pad_.left, pad_.right);
  if (ho <= 0 || wo <= 0) throw Error("Conv2d: input " + shape_string(x.shape()) + " is smaller than the kernel");
  const int64_t cin_g = cin_ / groups_, cout_g = cout_ / groups_;
  const int64_t k = static_cast<int64_t>(kh_) * kw_ * cin_g;
  Tensor out = Tensor::uninitialized({ho, wo, cout_});
  count_flops(2 * ho * wo * cout_ * k);
  const bool pointwise = kh_ == 1 && kw_ == 1 && stride_ == 1 && groups_ == 1 && pad_.top == 0 &&
                         pad_.bottom == 0 && pad_.left == 0 && pad_.right == 0;

  // Row tiles: enough pixels per GEMM to amortise packing the weights
  // (>= 256), a bounded im2col buffer (~1M floats), an output tile that stays
  // in L2 for the fused epilogue (~128K floats), and at least 4 tiles so
  // threads share small maps. The split ignores the thread count, so results
  // are the same for any number of threads.
  const int64_t target_pixels = std::max<int64_t>(
      256, std::min((int64_t{1} << 20) / std::max<int64_t>(k, 1), (int64_t{1} << 17) / cout_));
  const int64_t rows = std::clamp<int64_t>((target_pixels + wo - 1) / wo, 1, std::max<int64_t>(1, (ho + 3) / 4));
  const int64_t tiles = (ho + rows - 1) / rows;

  parallel_for(tiles, threads, [&](int64_t t) {
    const int64_t y0 = t * rows, y1 = std::min(ho, y0 + rows);
    const int64_t pixels = (y1 - y0) * wo;
    float* otile = out.data() + y0 * wo * cout_;
    if (pointwise) {
      gemm(pixels, cout_, cin_, x.data() + y0 * wo * cin_, cin_, packed_.data(), cout_, otile, cout_);
    } else {
      float* col = scratch(static_cast<std::size_t>(pixels * k));
      for (int64_t g = 0; g < groups_; ++g) {
        // im2col: [pixels, (ky, kx, ci)] for this group.
        for (int64_t y = y0; y < y1; ++y)
          for (int64_t xo = 0; xo < wo; ++xo) {
            float* row = col + ((y - y0) * wo + xo) * k;
            for (int ky = 0; ky < kh_; ++ky) {
              const int64_t iy = y * stride_ - pad_.top + ky;
              for (int kx = 0; kx < kw_; ++kx) {
                float* dst = row + (static_cast<int64_t>(ky) * kw_ + kx) * cin_g;
                int64_t ix = xo * stride_ - pad_.left + kx;
                if (mode_ == PadMode::CircularW && (ix < 0 || ix >= w)) ix = ((ix % w) + w) % w;
                if (iy < 0 || iy >= h || ix < 0 || ix >= w) {
                  std::fill_n(dst, cin_g, 0.0f);
                } else {
                  std::copy_n(x.data() + (iy * w + ix) * cin_ + g * cin_g, cin_g, dst);
                }
              }
            }
          }
        gemm(pixels, cout_g, k, col, k, packed_.data() + g * k * cout_g, cout_g, otile + g * cout_g, cout_);
      }
    }
    bias_activate(otile, pixels, cout_, cout_, bias_.data(), act_);
  });
  return out;
}

// ---------------------------------------------------------------- Winograd F(4x4, 3x3)
//
// Lavin & Gray's F(4, 3) with points 0, +-1, +-2, inf:
//   Y = A^T [ (G g G^T) .* (B^T d B) ] A   per 6x6 input tile d -> 4x4 output tile.
namespace {

constexpr double kG[6][3] = {{1.0 / 4, 0, 0},           {-1.0 / 6, -1.0 / 6, -1.0 / 6}, {-1.0 / 6, 1.0 / 6, -1.0 / 6},
                             {1.0 / 24, 1.0 / 12, 1.0 / 6}, {1.0 / 24, -1.0 / 12, 1.0 / 6}, {0, 0, 1}};

// r_k = (B^T d)_k over n channels, from six input vectors d_0..d_5 and into
// six output vectors r_0..r_5. Restrict pointers so the loop vectorises.
inline void input_transform(const float* const d[6], float* const r[6], int64_t n) {
  const float *__restrict d0 = d[0], *__restrict d1 = d[1], *__restrict d2 = d[2], *__restrict d3 = d[3],
                           *__restrict d4 = d[4], *__restrict d5 = d[5];
  float *__restrict r0 = r[0], *__restrict r1 = r[1], *__restrict r2 = r[2], *__restrict r3 = r[3],
                     *__restrict r4 = r[4], *__restrict r5 = r[5];
#pragma omp simd
  for (int64_t c = 0; c < n; ++c) {
    r0[c] = 4 * d0[c] - 5 * d2[c] + d4[c];
    r1[c] = -4 * d1[c] - 4 * d2[c] + d3[c] + d4[c];
    r2[c] = 4 * d1[c] - 4 * d2[c] - d3[c] + d4[c];
    r3[c] = -2 * d1[c] - d2[c] + 2 * d3[c] + d4[c];
    r4[c] = 2 * d1[c] - d2[c] - 2 * d3[c] + d4[c];
    r5[c] = 4 * d1[c] - 5 * d3[c] + d5[c];
  }
}

// o_k = (A^T m)_k (+ bias when kBias, then ReLU when kReLU) over n channels,
// six vectors in, four out.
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
    if (kReLU) y0 = std::max(y0, 0.0f), y1 = std::max(y1, 0.0f), y2 = std::max(y2, 0.0f), y3 = std::max(y3, 0.0f);
    o0[c] = y0, o1[c] = y1, o2[c] = y2, o3[c] = y3;
  }
}

}  // namespace

void Conv2d::use_winograd() {
  if (winograd_) return;
  if (kh_ != 3 || kw_ != 3 || stride_ != 1 || groups_ != 1 || mode_ != PadMode::Zero || pad_.top != 1 ||
      pad_.bottom != 1 || pad_.left != 1 || pad_.right != 1)
    throw Error("use_winograd: needs a 3x3, stride 1, pad 1, zero-padded, ungrouped conv");
  winograd_ = true;
}

// U = G g G^T for every (ci, co), in double, into u [36, Cin, Cout]. Made per
// call rather than kept: U is 4x the 3x3 weights (57 MB more resident for
// the decoders) and takes about 1 % of the convolution's time to make.
void Conv2d::winograd_weights(float* u, int threads) const {
  const int64_t ci = cin_, co = cout_;
  parallel_for(ci, threads, [&](int64_t c) {
    // packed_ rows are (ky, kx, ci), columns co.
    const float* g[9];
    for (int t = 0; t < 9; ++t) g[t] = packed_.data() + (t * ci + c) * co;
    float* out[36];
    for (int e = 0; e < 36; ++e) out[e] = u + (e * ci + c) * co;
    constexpr int64_t kLanes = 16;  // output channels at a time, so the loops below vectorise
    for (int64_t o0 = 0; o0 < co; o0 += kLanes) {
      const int64_t n = std::min(kLanes, co - o0);
      double t[6][3][kLanes];
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 3; ++j)
          for (int64_t l = 0; l < n; ++l)
            t[i][j][l] = kG[i][0] * g[j][o0 + l] + kG[i][1] * g[3 + j][o0 + l] + kG[i][2] * g[6 + j][o0 + l];
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j)
          for (int64_t l = 0; l < n; ++l)
            out[i * 6 + j][o0 + l] =
                static_cast<float>(t[i][0][l] * kG[j][0] + t[i][1][l] * kG[j][1] + t[i][2][l] * kG[j][2]);
    }
  });
}

Tensor Conv2d::forward_winograd(const Tensor& x, int threads) const {
  const int64_t h = x.dim(0), w = x.dim(1), ci = cin_, co = cout_;
  const int64_t tiles_y = (h + 3) / 4, tiles_x = (w + 3) / 4;
  Tensor out = Tensor::uninitialized({h, w, co});
  count_flops(2 * h * w * co * 9 * ci);  // counted as the direct conv it replaces
  Tensor weights = Tensor::uninitialized({36, ci, co});
  winograd_weights(weights.data(), threads);
  // Blocks of whole tile rows, >= 64 tiles where the map allows, >= 2 blocks
  // so two threads can share a map; independent of the thread count. (Four
  // blocks cut conv5's 32x32 map into 16-tile GEMMs, each packing U[e] again:
  // 16.5 vs 10 ms.)
  const int64_t band = std::clamp<int64_t>((64 + tiles_x - 1) / tiles_x, 1, std::max<int64_t>(1, (tiles_y + 1) / 2));
  const int64_t blocks = (tiles_y + band - 1) / band;
  const std::vector<float> zeros(static_cast<std::size_t>(std::max(ci, co)), 0.0f);  // rows and columns outside the map
  const bool relu = act_ == Activation::ReLU, fused = relu || act_ == Activation::None;

  parallel_for(blocks, threads, [&](int64_t b) {
    const int64_t ty0 = b * band, ty1 = std::min(tiles_y, ty0 + band), nt = (ty1 - ty0) * tiles_x;
    // V [36, nt, Cin], M [36, nt, Cout], tile scratch r [6, 6, max(Cin, Cout)] and
    // the four outputs of a tile row [4, Cout].
    const int64_t cmax = std::max(ci, co);
    const std::size_t v_size = 36 * nt * ci, m_size = 36 * nt * co;
    float* v = scratch(v_size + m_size + 36 * cmax + 4 * co);
    float* m = v + v_size;
    float* r = m + m_size;
    float* row = r + 36 * cmax;
    const float* in[6];
    float* dst[6];
    for (int64_t ty = ty0; ty < ty1; ++ty)
      for (int64_t tx = 0; tx < tiles_x; ++tx) {
        const int64_t t = (ty - ty0) * tiles_x + tx;
        // Columns j of the 6x6 tile, straight from the input (zeros outside):
        // r[i][j] = (B^T d)[i] over the tile's rows i.
        for (int j = 0; j < 6; ++j) {
          const int64_t ix = tx * 4 - 1 + j;
          for (int i = 0; i < 6; ++i) {
            const int64_t iy = ty * 4 - 1 + i;
            in[i] = ix < 0 || ix >= w || iy < 0 || iy >= h ? zeros.data() : x.data() + (iy * w + ix) * ci;
            dst[i] = r + (i * 6 + j) * cmax;
          }
          input_transform(in, dst, ci);
        }
        // Rows i, scattered into V[e = i*6 + j][t].
        for (int i = 0; i < 6; ++i) {
          for (int j = 0; j < 6; ++j) {
            in[j] = r + (i * 6 + j) * cmax;
            dst[j] = v + ((i * 6 + j) * nt + t) * ci;
          }
          input_transform(in, dst, ci);
        }
      }
    for (int e = 0; e < 36; ++e) gemm(nt, co, ci, v + e * nt * ci, ci, weights.data() + e * ci * co, co, m + e * nt * co, co);
    const float* mk[6];
    float* ok[4];
    for (int64_t ty = ty0; ty < ty1; ++ty)
      for (int64_t tx = 0; tx < tiles_x; ++tx) {
        const int64_t t = (ty - ty0) * tiles_x + tx;
        // Columns j: r[i][j] = (A^T m)[i] over the rows of M[e][t].
        for (int j = 0; j < 6; ++j) {
          for (int i = 0; i < 6; ++i) mk[i] = m + ((i * 6 + j) * nt + t) * co;
          for (int i = 0; i < 4; ++i) ok[i] = r + (i * 6 + j) * cmax;
          output_transform<false, false>(mk, ok, nullptr, co);
        }
        // Rows i -> the tile's four outputs in that row, with bias and
        // activation, straight into the output where they lie inside it.
        const int64_t valid = std::min<int64_t>(4, w - tx * 4);
        for (int i = 0; i < 4; ++i) {
          const int64_t oy = ty * 4 + i;
          if (oy >= h) break;
          for (int j = 0; j < 6; ++j) mk[j] = r + (i * 6 + j) * cmax;
          float* o = out.data() + (oy * w + tx * 4) * co;
          for (int k = 0; k < 4; ++k) ok[k] = k < valid ? o + k * co : row + k * co;
          if (relu)
            output_transform<true, true>(mk, ok, bias_.data(), co);
          else
            output_transform<true, false>(mk, ok, bias_.data(), co);
          if (!fused) activate(o, valid * co, act_);
        }
      }
  });
  return out;
}

// ---------------------------------------------------------------- Linear

Linear::Linear(const float* weight, const float* bias, int in, int out)
    : in_(in), out_(out), weight_(weight, weight + static_cast<std::size_t>(in) * out),
      bias_(static_cast<std::size_t>(out), 0.0f) {
  if (in <= 0 || out <= 0) throw Error("Linear: invalid size " + std::to_string(in) + " -> " + std::to_string(out));
  if (bias) std::copy_n(bias, out, bias_.begin());
}

void Linear::apply(const float* x, float* y) const {
  count_flops(2 * static_cast<int64_t>(in_) * out_);
  Eigen::Map<const RowMatrix> w(weight_.data(), out_, in_);
  Eigen::Map<const Eigen::VectorXf> xv(x, in_);
  Eigen::Map<const Eigen::VectorXf> b(bias_.data(), out_);
  Eigen::Map<Eigen::VectorXf> yv(y, out_);
  yv.noalias() = w * xv;
  yv += b;
}

void Linear::apply_rows(const float* x, int64_t rows, float* y, int threads) const {
  count_flops(2 * rows * in_ * out_);
  constexpr int64_t kBlock = 256;  // outputs per GEMM; fixed, so results do not depend on threads
  const int64_t blocks = (out_ + kBlock - 1) / kBlock;
  parallel_for(blocks, threads, [&](int64_t b) {
    const int64_t o0 = b * kBlock, n = std::min<int64_t>(kBlock, out_ - o0);
    ConstMap xm(x, rows, in_, Eigen::OuterStride<>(in_));
    ConstMap w(weight_.data() + o0 * in_, n, in_, Eigen::OuterStride<>(in_));
    MutMap ym(y + o0, rows, n, Eigen::OuterStride<>(out_));
    ym.noalias() = xm * w.transpose();
    ym.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(bias_.data() + o0, n);
  });
}

Tensor Linear::forward(const Tensor& x) const {
  if (x.size() != in_)
    throw Error("Linear: expected " + std::to_string(in_) + " inputs, got " + shape_string(x.shape()));
  Tensor y({out_});
  apply(x.data(), y.data());
  return y;
}

// ---------------------------------------------------------------- SqueezeExcite

SqueezeExcite::SqueezeExcite(const float* reduce_w, const float* reduce_b, const float* expand_w,
                             const float* expand_b, int channels, int squeezed)
    : reduce_(reduce_w, reduce_b, channels, squeezed), expand_(expand_w, expand_b, squeezed, channels) {}

void SqueezeExcite::apply(Tensor& x) const {
  require_hwc(x, reduce_.in(), "SqueezeExcite");
  const int64_t c = x.dim(2), pixels = x.dim(0) * x.dim(1);
  std::vector<double> sum(static_cast<std::size_t>(c), 0.0);
  for (int64_t p = 0; p < pixels; ++p) {
    const float* v = x.data() + p * c;
    for (int64_t k = 0; k < c; ++k) sum[k] += v[k];
  }
  // Tensors, not std::vector: 64-byte aligned, so the GEMVs round the same way every call.
  Tensor mean({c}), squeezed({reduce_.out()}), gate({c});
  for (int64_t k = 0; k < c; ++k) mean[k] = static_cast<float>(sum[k] / static_cast<double>(pixels));
  reduce_.apply(mean.data(), squeezed.data());
  activate(squeezed.data(), reduce_.out(), Activation::Swish);
  expand_.apply(squeezed.data(), gate.data());
  activate(gate.data(), c, Activation::Sigmoid);
  for (int64_t p = 0; p < pixels; ++p) {
    float* v = x.data() + p * c;
    for (int64_t k = 0; k < c; ++k) v[k] *= gate[k];
  }
}

// ---------------------------------------------------------------- ConvTranspose2x2

ConvTranspose2x2::ConvTranspose2x2(const float* weight, const float* bias, int cin, int cout)
    : cin_(cin), cout_(cout), packed_(static_cast<std::size_t>(cin) * 4 * cout),
      bias_(static_cast<std::size_t>(cout), 0.0f) {
  if (cin <= 0 || cout <= 0)
    throw Error("ConvTranspose2x2: invalid size " + std::to_string(cin) + " -> " + std::to_string(cout));
  for (int c = 0; c < cin; ++c)
    for (int o = 0; o < cout; ++o)
      for (int t = 0; t < 4; ++t)
        packed_[(static_cast<std::size_t>(c) * 4 + t) * cout + o] = weight[(static_cast<std::size_t>(c) * cout + o) * 4 + t];
  if (bias) std::copy_n(bias, cout, bias_.begin());
}

Tensor ConvTranspose2x2::forward(const Tensor& x, int threads) const {
  require_hwc(x, cin_, "ConvTranspose2x2");
  const int64_t h = x.dim(0), w = x.dim(1), n = 4 * static_cast<int64_t>(cout_);
  Tensor out = Tensor::uninitialized({2 * h, 2 * w, cout_});
  count_flops(2 * h * w * cin_ * n);
  // Row tiles as in Conv2d. A small map (deconv6: 8x8 in, D+1 -> 4 x 1024)
  // is one row tile split over blocks of output columns instead: each row
  // tile would read and pack all the weights again. Neither split depends on
  // the thread count.
  const bool small = h * w < 256;
  const int64_t rows = small ? h : std::clamp<int64_t>(1024 / w, 1, std::max<int64_t>(1, (h + 3) / 4));
  const int64_t tiles = (h + rows - 1) / rows;
  const int64_t cols = small ? 512 : n, col_blocks = (n + cols - 1) / cols;
  parallel_for(tiles * col_blocks, threads, [&](int64_t job) {
    const int64_t t = job / col_blocks, c0 = job % col_blocks * cols, c1 = std::min(n, c0 + cols);
    const int64_t y0 = t * rows, y1 = std::min(h, y0 + rows), pixels = (y1 - y0) * w;
    float* prod = scratch(static_cast<std::size_t>(pixels * (c1 - c0)));
    gemm(pixels, c1 - c0, cin_, x.data() + y0 * w * cin_, cin_, packed_.data() + c0, n, prod, c1 - c0);
    // [pixels, (dy, dx, o)] -> out[2y+dy, 2x+dx, o], columns c0..c1 of the product
    for (int64_t y = y0; y < y1; ++y)
      for (int64_t xi = 0; xi < w; ++xi) {
        const float* src = prod + ((y - y0) * w + xi) * (c1 - c0) - c0;
        for (int64_t t2 = c0 / cout_; t2 * cout_ < c1; ++t2) {
          float* dst = out.data() + ((2 * y + t2 / 2) * 2 * w + 2 * xi + t2 % 2) * cout_;
          const int64_t k0 = std::max<int64_t>(0, c0 - t2 * cout_), k1 = std::min<int64_t>(cout_, c1 - t2 * cout_);
          for (int64_t k = k0; k < k1; ++k) dst[k] = src[t2 * cout_ + k] + bias_[k];
        }
      }
  });
  return out;
}

// ---------------------------------------------------------------- element-wise

void apply_activation(Tensor& x, Activation act) { activate(x.data(), x.size(), act); }
void relu_inplace(Tensor& x) { apply_activation(x, Activation::ReLU); }
void swish_inplace(Tensor& x) { apply_activation(x, Activation::Swish); }
void sigmoid_inplace(Tensor& x) { apply_activation(x, Activation::Sigmoid); }

void softmax_all_inplace(Tensor& x) {
  if (x.empty()) return;
  float* p = x.data();
  const float m = *std::max_element(p, p + x.size());
  double sum = 0.0;
  for (int64_t i = 0; i < x.size(); ++i) sum += std::exp(static_cast<double>(p[i]) - m);
  for (int64_t i = 0; i < x.size(); ++i) p[i] = static_cast<float>(std::exp(static_cast<double>(p[i]) - m) / sum);
}

Tensor l2_normalize_channels(const Tensor& x) {
  if (x.rank() != 3) throw Error("l2_normalize_channels: expected [H, W, C], got " + shape_string(x.shape()));
  Tensor out = Tensor::uninitialized(x.shape());
  const int64_t c = x.dim(2), pixels = x.dim(0) * x.dim(1);
  for (int64_t p = 0; p < pixels; ++p) {
    Eigen::Map<const Eigen::VectorXf> v(x.data() + p * c, c);
    const double norm = std::sqrt(static_cast<double>(v.squaredNorm()));
    Eigen::Map<Eigen::VectorXf>(out.data() + p * c, c) = v * static_cast<float>(1.0 / std::max(norm, 1e-12));
  }
  return out;
}

Tensor concat_channels(const std::vector<const Tensor*>& parts) {
  if (parts.empty()) throw Error("concat_channels: nothing to concatenate");
  const int64_t h = parts[0]->dim(0), w = parts[0]->dim(1);
  int64_t c = 0;
  for (const Tensor* t : parts) {
    if (t->rank() != 3 || t->dim(0) != h || t->dim(1) != w)
      throw Error("concat_channels: " + shape_string(t->shape()) + " does not match [" + std::to_string(h) +
                  ", " + std::to_string(w) + ", C]");
    c += t->dim(2);
  }
  Tensor out = Tensor::uninitialized({h, w, c});
  for (int64_t p = 0; p < h * w; ++p) {
    float* dst = out.data() + p * c;
    for (const Tensor* t : parts) {
      const int64_t tc = t->dim(2);
      dst = std::copy_n(t->data() + p * tc, tc, dst);
    }
  }
  return out;
}

Tensor pad(const Tensor& x, Padding p, PadMode mode) {
  if (x.rank() != 3) throw Error("pad: expected [H, W, C], got " + shape_string(x.shape()));
  const int64_t h = x.dim(0), w = x.dim(1), c = x.dim(2);
  Tensor out({h + p.top + p.bottom, w + p.left + p.right, c});
  const int64_t wo = out.dim(1);
  for (int64_t y = 0; y < h; ++y)
    for (int64_t xo = 0; xo < wo; ++xo) {
      int64_t ix = xo - p.left;
      if (ix < 0 || ix >= w) {
        if (mode == PadMode::Zero) continue;
        ix = ((ix % w) + w) % w;
      }
      std::copy_n(x.data() + (y * w + ix) * c, c, out.data() + ((y + p.top) * wo + xo) * c);
    }
  return out;
}

}  // namespace ccvpe
