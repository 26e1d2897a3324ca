// Fully connected layers and squeeze-excitation, through the packed GEMM.
#include <algorithm>
#include <vector>

#include "layer_util.hpp"

namespace ccvpe {

namespace {
// W [out, in] -> W^T [in, out], the B operand of x W^T.
std::vector<float> transposed(const float* w, int in, int out) {
  std::vector<float> t(static_cast<std::size_t>(in) * out);
  for (int o = 0; o < out; ++o)
    for (int i = 0; i < in; ++i) t[static_cast<std::size_t>(i) * out + o] = w[static_cast<std::size_t>(o) * in + i];
  return t;
}
}  // namespace

Linear::Linear(const float* weight, const float* bias, int in, int out) : in_(in), out_(out) {
  if (in <= 0 || out <= 0) throw Error("Linear: invalid size " + std::to_string(in) + " -> " + std::to_string(out));
  weight_ = PackedMatrix(transposed(weight, in, out).data(), in, out, out);
  bias_.assign(static_cast<std::size_t>(out), 0.0f);
  if (bias) std::copy_n(bias, out, bias_.begin());
}

void Linear::apply(const float* x, float* y, Context& ctx) const {
  ctx.count_flops(2 * static_cast<int64_t>(in_) * out_);
  weight_.multiply(1, x, in_, y, out_, false);
  kernels::active().add_bias(y, 0, y, 0, bias_.data(), out_, 1);
}

void Linear::apply_rows(const float* x, int64_t rows, float* y, Context& ctx) const {
  LayerTimer timer(ctx, "linear.rows");
  ctx.count_flops(2 * rows * in_ * out_);
  constexpr int64_t kBlock = 256;  // outputs per GEMM (a multiple of the panels' 32); fixed, so results do not depend on threads
  const int64_t blocks = (out_ + kBlock - 1) / kBlock;
  const kernels::Table& kt = kernels::active();
  ctx.parallel_for(blocks, [&](int64_t b, Scratch&) {
    const int64_t o0 = b * kBlock, n = std::min<int64_t>(kBlock, out_ - o0);
    weight_.multiply(rows, x, in_, y + o0, out_, false, 0, -1, o0, n);
    kt.bias_activate(y + o0, rows, out_, n, bias_.data() + o0, kernels::kActNone);
  });
}

Tensor Linear::forward(const Tensor& x, Context& ctx) const {
  if (x.size() != in_)
    throw Error("Linear: expected " + std::to_string(in_) + " inputs, got " + shape_string(x.shape()));
  Tensor y({out_});
  apply(x.data(), y.data(), ctx);
  return y;
}

SqueezeExcite::SqueezeExcite(const float* reduce_w, const float* reduce_b, const float* expand_w,
                             const float* expand_b, int channels, int squeezed)
    : reduce_(reduce_w, reduce_b, channels, squeezed), expand_(expand_w, expand_b, squeezed, channels) {}

void SqueezeExcite::apply(Tensor& x, Context& ctx) const {
  detail::require_hwc(x, reduce_.in(), "SqueezeExcite");
  LayerTimer timer(ctx, "squeeze_excite.apply");
  const int64_t c = x.dim(2), pixels = x.dim(0) * x.dim(1);
  const kernels::Table& kt = kernels::active();
  std::vector<double> sum(static_cast<std::size_t>(c), 0.0);
  kt.sum_channels(x.data(), pixels, c, sum.data());
  Tensor mean({c}), squeezed({reduce_.out()}), gate({c});
  for (int64_t k = 0; k < c; ++k) mean[k] = static_cast<float>(sum[k] / static_cast<double>(pixels));
  reduce_.apply(mean.data(), squeezed.data(), ctx);
  kt.activate(squeezed.data(), reduce_.out(), kernels::kActSwish);
  expand_.apply(squeezed.data(), gate.data(), ctx);
  kt.activate(gate.data(), c, kernels::kActSigmoid);
  kt.scale_channels(x.data(), gate.data(), pixels, c);
}

}  // namespace ccvpe
