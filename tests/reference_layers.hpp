// Naive reference implementations of the layers in include/ccvpe/layers.hpp.
//
// Layout is PyTorch's NCHW with batch 1, i.e. [C, H, W]; weights are in
// PyTorch layouts. Every function is a straight loop over the PyTorch
// definition, accumulating in double. Nothing here is shared with src/: the
// only inputs are plain vectors of float (the values the library sees), and
// the outputs are double, so tests compare float32 results against them.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace ref {

// [C, H, W], row-major.
struct Tensor {
  int c = 0, h = 0, w = 0;
  std::vector<double> v;

  Tensor() = default;
  Tensor(int c_, int h_, int w_) : c(c_), h(h_), w(w_), v(static_cast<std::size_t>(c_) * h_ * w_, 0.0) {}

  std::size_t size() const { return v.size(); }
  std::size_t index(int ci, int y, int x) const {
    return (static_cast<std::size_t>(ci) * h + static_cast<std::size_t>(y)) * w + static_cast<std::size_t>(x);
  }
  double& at(int ci, int y, int x) { return v[index(ci, y, x)]; }
  double at(int ci, int y, int x) const { return v[index(ci, y, x)]; }
};

enum class Act { None, ReLU, Swish, Sigmoid };

inline const char* act_name(Act a) {
  switch (a) {
    case Act::None: return "None";
    case Act::ReLU: return "ReLU";
    case Act::Swish: return "Swish";
    case Act::Sigmoid: return "Sigmoid";
  }
  return "?";
}

// torch.sigmoid; exp(-x) overflows to inf for x << 0, giving exactly 0 (no NaN).
inline double sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }
inline double relu(double x) { return x > 0.0 ? x : 0.0; }
inline double swish(double x) { return x * sigmoid(x); }  // x * sigmoid(x), as in efficientnet_pytorch

inline double activate(double x, Act a) {
  switch (a) {
    case Act::None: return x;
    case Act::ReLU: return relu(x);
    case Act::Swish: return swish(x);
    case Act::Sigmoid: return sigmoid(x);
  }
  return x;
}

inline Tensor activation(const Tensor& x, Act a) {
  Tensor y = x;
  for (double& e : y.v) e = activate(e, a);
  return y;
}

struct Pad {
  int top = 0, bottom = 0, left = 0, right = 0;
};

// Python's a // b (floor division), for b > 0.
inline int64_t floor_div(int64_t a, int64_t b) {
  int64_t q = a / b;
  if (a % b != 0 && ((a < 0) != (b < 0))) --q;
  return q;
}

// efficientnet_pytorch's Conv2dStaticSamePadding, built for image_size = 224
// (docs/reference.md section 2), dilation 1, applied to H and W alike:
//   out = ceil(224 / s); total = max((out - 1) * s + k - 224, 0);
//   before = total // 2; after = total - before.
// This is the source of docs/reference.md section 2's short rule (stride 1: k-1 split evenly;
// stride 2: total k-2, (k-2)//2 before); for k = 1, stride 2 it gives 0, 0.
inline Pad static_same_padding(int k, int s) {
  const int64_t n = 224;
  const int64_t out = (n + s - 1) / s;
  const int64_t total = std::max<int64_t>((out - 1) * s + k - n, 0);
  Pad p;
  p.top = p.left = static_cast<int>(total / 2);
  p.bottom = p.right = static_cast<int>(total - total / 2);
  return p;
}

// Output length of a convolution along one axis: floor((n + pad_total - k) / stride) + 1.
inline int64_t conv_output_size(int64_t n, int k, int stride, int pad_before, int pad_after) {
  return floor_div(n + pad_before + pad_after - k, stride) + 1;
}

// Zero padding in H; zero or circular (wrap-around) padding in W. Circular:
// padded column j reads input column (j - left) mod W, so the left pad takes
// the last columns and the right pad the first ones; pads wider than W keep
// wrapping (index modulo W).
inline Tensor pad(const Tensor& x, Pad p, bool circular_w) {
  Tensor y(x.c, x.h + p.top + p.bottom, x.w + p.left + p.right);
  for (int c = 0; c < y.c; ++c)
    for (int yo = 0; yo < y.h; ++yo)
      for (int xo = 0; xo < y.w; ++xo) {
        const int yi = yo - p.top;
        int xi = xo - p.left;
        if (yi < 0 || yi >= x.h) continue;
        if (xi < 0 || xi >= x.w) {
          if (!circular_w) continue;
          xi = ((xi % x.w) + x.w) % x.w;
        }
        y.at(c, yo, xo) = x.at(c, yi, xi);
      }
  return y;
}

// torch.nn.functional.conv2d(pad(x), weight, bias, stride, padding=0, groups), then activation.
// weight: OIHW [Cout, Cin/groups, KH, KW]. bias: [Cout] or nullptr.
//   out[o, i, j] = b[o] + sum_{ci, ky, kx} w[o, ci, ky, kx] * xp[g*Cin/groups + ci, i*s + ky, j*s + kx],
//   g = o / (Cout/groups).
inline Tensor conv2d(const Tensor& x, const std::vector<float>& weight, const float* bias, int cout, int kh, int kw,
                     int stride, Pad p, int groups, bool circular_w, Act act) {
  if (groups < 1 || x.c % groups != 0 || cout % groups != 0) throw std::invalid_argument("ref::conv2d: groups");
  const int cin_g = x.c / groups, cout_g = cout / groups;
  if (weight.size() != static_cast<std::size_t>(cout) * cin_g * kh * kw)
    throw std::invalid_argument("ref::conv2d: weight size");
  const Tensor xp = pad(x, p, circular_w);
  const int64_t ho = floor_div(xp.h - kh, stride) + 1;
  const int64_t wo = floor_div(xp.w - kw, stride) + 1;
  if (ho < 1 || wo < 1) throw std::invalid_argument("ref::conv2d: empty output");
  Tensor y(cout, static_cast<int>(ho), static_cast<int>(wo));
  for (int o = 0; o < cout; ++o) {
    const int g = o / cout_g;
    for (int i = 0; i < y.h; ++i)
      for (int j = 0; j < y.w; ++j) {
        double acc = bias ? static_cast<double>(bias[o]) : 0.0;
        for (int ci = 0; ci < cin_g; ++ci)
          for (int ky = 0; ky < kh; ++ky)
            for (int kx = 0; kx < kw; ++kx) {
              const double wv = weight[((static_cast<std::size_t>(o) * cin_g + ci) * kh + ky) * kw + kx];
              acc += wv * xp.at(g * cin_g + ci, i * stride + ky, j * stride + kx);
            }
        y.at(o, i, j) = activate(acc, act);
      }
  }
  return y;
}

// torch.nn.BatchNorm2d in eval mode: y = (x - mean) / sqrt(var + eps) * gamma + beta.
inline Tensor batchnorm(const Tensor& x, const std::vector<float>& gamma, const std::vector<float>& beta,
                        const std::vector<float>& mean, const std::vector<float>& var, double eps) {
  Tensor y = x;
  for (int c = 0; c < x.c; ++c) {
    const double inv = 1.0 / std::sqrt(static_cast<double>(var[c]) + eps);
    for (int i = 0; i < x.h; ++i)
      for (int j = 0; j < x.w; ++j)
        y.at(c, i, j) = (x.at(c, i, j) - mean[c]) * inv * gamma[c] + beta[c];
  }
  return y;
}

// torch.nn.ConvTranspose2d(cin, cout, kernel_size=2, stride=2), weight [Cin, Cout, 2, 2]:
// every input pixel scatters w[c, o, ky, kx] * x[c, y, x] to out[o, y*2 + ky, x*2 + kx].
inline Tensor conv_transpose2x2(const Tensor& x, const std::vector<float>& weight, const float* bias, int cout) {
  const int k = 2, s = 2;
  if (weight.size() != static_cast<std::size_t>(x.c) * cout * k * k)
    throw std::invalid_argument("ref::conv_transpose2x2: weight size");
  Tensor y(cout, (x.h - 1) * s + k, (x.w - 1) * s + k);
  for (int o = 0; o < cout; ++o)
    for (int i = 0; i < y.h; ++i)
      for (int j = 0; j < y.w; ++j) y.at(o, i, j) = bias ? static_cast<double>(bias[o]) : 0.0;
  for (int c = 0; c < x.c; ++c)
    for (int yi = 0; yi < x.h; ++yi)
      for (int xi = 0; xi < x.w; ++xi)
        for (int o = 0; o < cout; ++o)
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx)
              y.at(o, yi * s + ky, xi * s + kx) +=
                  static_cast<double>(weight[((static_cast<std::size_t>(c) * cout + o) * k + ky) * k + kx]) *
                  x.at(c, yi, xi);
  return y;
}

// torch.nn.Linear: y[o] = b[o] + sum_i W[o, i] x[i], W [out, in].
inline std::vector<double> linear(const std::vector<double>& x, const std::vector<float>& weight, const float* bias,
                                  int in, int out) {
  if (x.size() != static_cast<std::size_t>(in) || weight.size() != static_cast<std::size_t>(in) * out)
    throw std::invalid_argument("ref::linear: sizes");
  std::vector<double> y(static_cast<std::size_t>(out));
  for (int o = 0; o < out; ++o) {
    double acc = bias ? static_cast<double>(bias[o]) : 0.0;
    for (int i = 0; i < in; ++i) acc += static_cast<double>(weight[static_cast<std::size_t>(o) * in + i]) * x[i];
    y[o] = acc;
  }
  return y;
}

// efficientnet_pytorch MBConv squeeze-excitation:
//   s = adaptive_avg_pool2d(x, 1); s = _se_expand(swish(_se_reduce(s))); x = sigmoid(s) * x
// reduce: 1x1 conv [Cs, C, 1, 1] + bias; expand: 1x1 conv [C, Cs, 1, 1] + bias.
inline Tensor squeeze_excite(const Tensor& x, const std::vector<float>& reduce_w, const std::vector<float>& reduce_b,
                             const std::vector<float>& expand_w, const std::vector<float>& expand_b, int squeezed) {
  const int c = x.c;
  std::vector<double> mean(static_cast<std::size_t>(c), 0.0);
  for (int ci = 0; ci < c; ++ci) {
    double s = 0.0;
    for (int i = 0; i < x.h; ++i)
      for (int j = 0; j < x.w; ++j) s += x.at(ci, i, j);
    mean[ci] = s / (static_cast<double>(x.h) * x.w);
  }
  std::vector<double> r = linear(mean, reduce_w, reduce_b.data(), c, squeezed);
  for (double& e : r) e = swish(e);
  std::vector<double> e = linear(r, expand_w, expand_b.data(), squeezed, c);
  for (double& v : e) v = sigmoid(v);
  Tensor y = x;
  for (int ci = 0; ci < c; ++ci)
    for (int i = 0; i < x.h; ++i)
      for (int j = 0; j < x.w; ++j) y.at(ci, i, j) = x.at(ci, i, j) * e[ci];
  return y;
}

// Softmax over every element: exp(x - max) / sum(exp(x - max)).
inline Tensor softmax_all(const Tensor& x) {
  Tensor y = x;
  double m = -INFINITY;
  for (double e : x.v) m = std::max(m, e);
  double sum = 0.0;
  for (double& e : y.v) {
    e = std::exp(e - m);
    sum += e;
  }
  for (double& e : y.v) e /= sum;
  return y;
}

// torch.nn.functional.normalize(x, p=2, dim=channel): x / max(||x||_2, 1e-12) per pixel.
inline Tensor l2_normalize_channels(const Tensor& x) {
  Tensor y = x;
  for (int i = 0; i < x.h; ++i)
    for (int j = 0; j < x.w; ++j) {
      double ss = 0.0;
      for (int c = 0; c < x.c; ++c) ss += x.at(c, i, j) * x.at(c, i, j);
      const double d = std::max(std::sqrt(ss), 1e-12);
      for (int c = 0; c < x.c; ++c) y.at(c, i, j) = x.at(c, i, j) / d;
    }
  return y;
}

// torch.cat(parts, dim=channel).
inline Tensor concat_channels(const std::vector<const Tensor*>& parts) {
  int c = 0;
  for (const Tensor* p : parts) {
    if (p->h != parts[0]->h || p->w != parts[0]->w) throw std::invalid_argument("ref::concat_channels: H/W");
    c += p->c;
  }
  Tensor y(c, parts[0]->h, parts[0]->w);
  int base = 0;
  for (const Tensor* p : parts) {
    for (int ci = 0; ci < p->c; ++ci)
      for (int i = 0; i < p->h; ++i)
        for (int j = 0; j < p->w; ++j) y.at(base + ci, i, j) = p->at(ci, i, j);
    base += p->c;
  }
  return y;
}

}  // namespace ref
