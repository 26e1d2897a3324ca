// Conv2d: construction, BatchNorm folding and the choice of algorithm.
#include <algorithm>
#include <cmath>

#include "layer_util.hpp"

namespace ccvpe {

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
  if (depthwise()) {
    if (taps > 64) throw Error("Conv2d: depthwise kernels up to 64 taps, got " + std::to_string(kh) + "x" + std::to_string(kw));
    depthwise_ = WeightBuffer(static_cast<std::size_t>(taps) * cout);
    float* d = depthwise_.mutable_data();
    for (int c = 0; c < cout; ++c)
      for (int t = 0; t < taps; ++t) d[static_cast<std::size_t>(t) * cout + c] = w[c * taps + t];
    return;
  }
  // OIHW -> per group [(ky, kx, ci), co], 16 outputs at a time (16
  // sequential read streams), then into the kernels' packed layout.
  const int cin_g = cin / groups, cout_g = cout / groups;
  const std::size_t k = static_cast<std::size_t>(taps) * cin_g;
  std::vector<float> plain(k * cout_g);
  constexpr int kBlock = 16;
  for (int g = 0; g < groups; ++g) {
    for (int o0 = 0; o0 < cout_g; o0 += kBlock) {
      const int o1 = std::min(cout_g, o0 + kBlock);
      for (int ci = 0; ci < cin_g; ++ci)
        for (int t = 0; t < taps; ++t) {
          float* dst = plain.data() + (static_cast<std::size_t>(t) * cin_g + ci) * cout_g;
          for (int o = o0; o < o1; ++o)
            dst[o] = w[((static_cast<std::size_t>(g) * cout_g + o) * cin_g + ci) * taps + t];
        }
    }
    packed_.emplace_back(plain.data(), static_cast<int64_t>(k), cout_g, cout_g);
  }
}

void Conv2d::fold_batchnorm(const BatchNorm& bn) {
  const std::size_t n = static_cast<std::size_t>(cout_);
  if (bn.gamma.size() != n || bn.beta.size() != n || bn.mean.size() != n || bn.var.size() != n)
    throw Error("fold_batchnorm: BatchNorm has " + std::to_string(bn.gamma.size()) + " channels, conv has " +
                std::to_string(cout_));
  if (winograd_) throw Error("fold_batchnorm: fold before use_winograd()");
  std::vector<float> scale(n);
  for (std::size_t o = 0; o < n; ++o) {
    const double s = static_cast<double>(bn.gamma[o]) / std::sqrt(static_cast<double>(bn.var[o]) + bn.eps);
    scale[o] = static_cast<float>(s);
    bias_[o] = static_cast<float>((static_cast<double>(bias_[o]) - bn.mean[o]) * s + bn.beta[o]);
  }
  if (depthwise()) {
    float* d = depthwise_.mutable_data();
    for (std::size_t i = 0; i < depthwise_.size(); ++i) d[i] *= scale[i % n];
    return;
  }
  const std::size_t cout_g = n / groups_;
  for (std::size_t g = 0; g < packed_.size(); ++g) packed_[g].scale_columns(scale.data() + g * cout_g);
}

void Conv2d::use_winograd() {
  if (winograd_) return;
  if (kh_ != 3 || kw_ != 3 || stride_ != 1 || groups_ != 1 || mode_ != PadMode::Zero || pad_.top != 1 ||
      pad_.bottom != 1 || pad_.left != 1 || pad_.right != 1)
    throw Error("use_winograd: needs a 3x3, stride 1, pad 1, zero-padded, ungrouped conv");
  winograd_ = true;
}

int64_t Conv2d::output_extent(const Tensor& x, int axis) const {
  const int64_t n = axis == 0 ? conv_output_size(x.dim(0), kh_, stride_, pad_.top, pad_.bottom)
                              : conv_output_size(x.dim(1), kw_, stride_, pad_.left, pad_.right);
  if (n <= 0) throw Error("Conv2d: input " + shape_string(x.shape()) + " is smaller than the kernel");
  return n;
}

Tensor Conv2d::forward(const Tensor& x, Context& ctx) const {
  detail::require_hwc(x, cin_, "Conv2d");
  if (winograd_) return forward_winograd(x, ctx);
  if (depthwise()) return forward_depthwise(x, ctx);
  if (groups_ == 1 && kh_ * kw_ > 1 && stride_ == 1 && mode_ == PadMode::Zero) {
    // Wide rows: products straight from the input, which for the 1- and
    // 2-output heads beats GEMMs over whole bands.
    if (conv_output_size(x.dim(1), kw_, 1, pad_.left, pad_.right) >= kImplicitMinWidth)
      return forward_implicit(x, ctx);
    return forward_shifted(x, ctx);
  }
  return forward_gemm(x, ctx);
}

}  // namespace ccvpe
