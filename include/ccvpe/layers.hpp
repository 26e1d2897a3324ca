// CNN layers on [H, W, C] tensors (see tensor.hpp).
//
// Weights are repacked once, when a layer is built, into the layout its kernel
// multiplies with (gemm.hpp); BatchNorm is folded into the preceding
// convolution then, never per call. Every forward() runs in a Context
// (threads, scratch, FLOP count, timings; context.hpp). Every layer here has
// a naive NCHW reference implementation in tests/reference_layers.hpp that
// tests/test_layers.cpp compares it with, at every ISA level (isa.hpp).
//
// Each convolution algorithm has its own file in src/runtime/:
// conv_depthwise.cpp, conv_gemm.cpp (1x1 and im2col), conv_implicit.cpp,
// conv_shifted.cpp, conv_winograd.cpp; Conv2d::forward (conv2d.cpp) picks one.
#pragma once

#include <cstdint>
#include <vector>

#include "ccvpe/context.hpp"
#include "ccvpe/gemm.hpp"
#include "ccvpe/tensor.hpp"

namespace ccvpe {

enum class Activation { None, ReLU, Swish, Sigmoid };

// How the W borders are filled; H borders are always zero-padded.
enum class PadMode { Zero, CircularW };

struct Padding {
  int top = 0, bottom = 0, left = 0, right = 0;
};

// The reference's "static same" padding (docs/reference.md section 2): stride 1 splits
// k-1 evenly, stride 2 puts (k-2)//2 before and the rest after.
Padding static_same_padding(int kernel, int stride);

// Output length of a convolution along one axis.
int64_t conv_output_size(int64_t in, int kernel, int stride, int pad_before, int pad_after);

// BatchNorm running statistics (eval mode): y = (x - mean) / sqrt(var + eps) * gamma + beta.
struct BatchNorm {
  std::vector<float> gamma, beta, mean, var;
  float eps = 1e-3f;
};

// 2-D convolution, any kernel, stride, per-side padding and groups.
// Weight comes in PyTorch's OIHW layout [Cout, Cin/groups, KH, KW].
// groups == Cin == Cout > 1 runs a depthwise kernel; 1x1 stride-1 unpadded runs a
// plain GEMM; ungrouped, stride-1, zero-padded convs with output rows of 64
// or more pixels multiply each tap straight from the input (implicit GEMM),
// narrower ones run one GEMM per tap on a zero-padded copy of a band of rows;
// everything else im2col over row tiles + one GEMM per tile.
class Conv2d {
 public:
  Conv2d() = default;
  Conv2d(const float* weight_oihw, const float* bias /* nullable */, int cin, int cout, int kh, int kw,
         int stride, Padding pad, int groups = 1, PadMode mode = PadMode::Zero,
         Activation act = Activation::None);

  // Folds y = bn(conv(x)) into this conv's weight and bias (done at load).
  void fold_batchnorm(const BatchNorm& bn);
  void set_activation(Activation act) { act_ = act; }

  // Switches a 3x3, stride 1, pad 1, zero-padded, ungrouped conv to Winograd
  // F(4x4, 3x3): 36 GEMMs on transformed 6x6 tiles instead of 144 multiplies
  // per 4x4 outputs. The transformed weights (4x the 3x3 ones) are made on
  // each call, so they take memory only while the layer runs.
  // Call after fold_batchnorm; throws for any other kind of conv.
  void use_winograd();
  bool winograd() const { return winograd_; }

  // [H, W, Cin] -> [H', W', Cout]
  Tensor forward(const Tensor& x, Context& ctx) const;

  // forward(expand.forward(x)) for this depthwise conv after `expand`, a 1x1,
  // stride 1, unpadded conv to this conv's channels (an MBConv block's first
  // two layers), by bands of output rows: each band's expanded rows, with the
  // rows its windows share with the next band, are made in scratch, so the
  // expanded map, the block's largest tensor, never exists whole (peak RSS
  // with both encoders side by side). The same bits as the two calls.
  // rows_per_band 0: bands of about 1M expanded floats, at least 4 bands.
  // [H, W, Cin'] -> [H', W', C]
  Tensor forward_expanded(const Conv2d& expand, const Tensor& x, Context& ctx, int64_t rows_per_band = 0) const;

  // Every field, through a weight-cache archive (weight_cache.cpp reads and writes the packed weights with it).
  template <class Archive>
  void serialize(Archive& ar);

  int cin() const { return cin_; }
  int cout() const { return cout_; }
  int kernel_h() const { return kh_; }
  int kernel_w() const { return kw_; }
  int stride() const { return stride_; }
  const Padding& padding() const { return pad_; }

 private:
  Tensor forward_depthwise(const Tensor& x, Context& ctx) const;
  Tensor forward_gemm(const Tensor& x, Context& ctx) const;
  Tensor forward_winograd(const Tensor& x, Context& ctx) const;
  void winograd_weights(float* u, Context& ctx) const;
  Tensor forward_implicit(const Tensor& x, Context& ctx) const;
  Tensor forward_shifted(const Tensor& x, Context& ctx) const;
  bool depthwise() const { return groups_ > 1 && groups_ == cin_ && groups_ == cout_; }
  bool pointwise() const {
    return kh_ == 1 && kw_ == 1 && stride_ == 1 && groups_ == 1 && pad_.top == 0 && pad_.bottom == 0 &&
           pad_.left == 0 && pad_.right == 0;
  }
  // Output rows (axis 0) or columns (axis 1) for input x; throws when x is smaller than the kernel.
  int64_t output_extent(const Tensor& x, int axis) const;
  static constexpr int64_t kImplicitMinWidth = 64;  // output columns

  int cin_ = 0, cout_ = 0, kh_ = 0, kw_ = 0, stride_ = 1, groups_ = 1;
  Padding pad_;
  PadMode mode_ = PadMode::Zero;
  Activation act_ = Activation::None;
  // GEMM paths: per group the [KH*KW*Cin_g, Cout_g] operand, rows ordered (ky, kx, ci).
  std::vector<PackedMatrix> packed_;
  WeightBuffer depthwise_;  // depthwise path: [KH*KW, C]
  bool winograd_ = false;   // U = G g G^T made per call from packed_
  std::vector<float> bias_;  // [Cout], zeros when the conv has none
};

// Fully connected: y = W x + b, W [out, in] as in PyTorch.
class Linear {
 public:
  Linear() = default;
  Linear(const float* weight, const float* bias /* nullable */, int in, int out);
  // [in] -> [out] (any shape whose size is `in`; returns rank 1)
  Tensor forward(const Tensor& x, Context& ctx) const;
  // Raw [in] -> [out] on plain pointers.
  void apply(const float* x, float* y, Context& ctx) const;
  // [rows, in] -> [rows, out], row-major, as GEMMs over blocks of outputs
  // (the weights are read once, threads split the outputs).
  void apply_rows(const float* x, int64_t rows, float* y, Context& ctx) const;
  // Every field, through a weight-cache archive (weight_cache.cpp reads and writes the packed weights with it).
  template <class Archive>
  void serialize(Archive& ar);
  int in() const { return in_; }
  int out() const { return out_; }

 private:
  int in_ = 0, out_ = 0;
  PackedMatrix weight_;  // W^T [in, out]
  std::vector<float> bias_;
};

// Squeeze-excitation: x *= sigmoid(expand(swish(reduce(mean_hw(x))))) per channel.
// reduce/expand weights are 1x1 convs [Cs, C, 1, 1] and [C, Cs, 1, 1], both with bias.
class SqueezeExcite {
 public:
  SqueezeExcite() = default;
  SqueezeExcite(const float* reduce_w, const float* reduce_b, const float* expand_w, const float* expand_b,
                int channels, int squeezed);
  void apply(Tensor& x, Context& ctx) const;  // in place on [H, W, C]
  // Every field, through a weight-cache archive (weight_cache.cpp reads and writes the packed weights with it).
  template <class Archive>
  void serialize(Archive& ar);

 private:
  Linear reduce_, expand_;
};

// ConvTranspose2d, kernel 2, stride 2, no padding; weight [Cin, Cout, 2, 2] as in PyTorch.
// out[2y+dy, 2x+dx, o] = b[o] + sum_c in[y, x, c] * W[c, o, dy, dx]; one GEMM + scatter.
class ConvTranspose2x2 {
 public:
  ConvTranspose2x2() = default;
  ConvTranspose2x2(const float* weight, const float* bias /* nullable */, int cin, int cout);
  Tensor forward(const Tensor& x, Context& ctx) const;  // [H, W, Cin] -> [2H, 2W, Cout]
  // cat(forward(x), skip) along channels, written in place (the decoders'
  // skip connections): [H, W, Cin], [2H, 2W, S] -> [2H, 2W, Cout + S].
  Tensor forward(const Tensor& x, const Tensor& skip, Context& ctx) const;
  // Output rows [2 r0, 2 r1) only, from input rows [r0, r1) (and the skip's
  // rows [2 r0, 2 r1) beside them when skip is given): a level made by bands
  // of rows. [H, W, Cin] -> [2 (r1 - r0), 2W, Cout (+ S)]
  Tensor forward_rows(const Tensor& x, int64_t r0, int64_t r1, const Tensor* skip, Context& ctx) const;
  // Every field, through a weight-cache archive (weight_cache.cpp reads and writes the packed weights with it).
  template <class Archive>
  void serialize(Archive& ar);
  int cin() const { return cin_; }
  int cout() const { return cout_; }

 private:
  // rows of [rows, w, Cin] at x -> [2 rows, 2 w, Cout (+ cs)], beside skip's [2 rows, 2 w, cs]
  Tensor up(const float* x, int64_t rows, int64_t w, const float* skip, int64_t cs, Context& ctx) const;
  int cin_ = 0, cout_ = 0;
  PackedMatrix packed_;  // [Cin, 4 * Cout], columns ordered (dy, dx, o)
  std::vector<float> bias_;  // [2 * Cout]: the bias of each (dx, o)
};

// Element-wise activations, in place.
void apply_activation(Tensor& x, Activation act);
void relu_inplace(Tensor& x);
void swish_inplace(Tensor& x);
void sigmoid_inplace(Tensor& x);

// y += x element by element (same shape; the encoder's residual connections).
void add_inplace(Tensor& y, const Tensor& x);

// Softmax over every element of x (the whole map at once), in place; sums
// in double, by blocks of a fixed size, so any thread count gives the same bits.
void softmax_all_inplace(Tensor& x);
void softmax_all_inplace(Tensor& x, Context& ctx);

// Per-pixel L2 normalisation over the last (channel) axis: x / max(||x||, 1e-12).
Tensor l2_normalize_channels(const Tensor& x);
Tensor l2_normalize_channels(const Tensor& x, Context& ctx);
// The same for `pixels` rows of c floats, pixel p's result at out + p * out_stride
// (into a wider tensor, e.g. beside other channels).
void l2_normalize_pixels(const float* x, int64_t pixels, int64_t c, float* out, int64_t out_stride);

// Concatenates [H, W, C_i] tensors along channels, in the order given.
Tensor concat_channels(const std::vector<const Tensor*>& parts);

// Pads an [H, W, C] tensor: zeros in H; zeros or wrap-around in W (modulo W,
// so pads wider than the map wrap again). Conv2d pads the same way.
Tensor pad(const Tensor& x, Padding p, PadMode mode);

}  // namespace ccvpe
