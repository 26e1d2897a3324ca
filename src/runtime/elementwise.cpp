// Element-wise layers and tensor plumbing: activations, softmax, L2 norm,
// concatenation, padding.
#include <algorithm>
#include <cmath>

#include "layer_util.hpp"

namespace ccvpe {

void apply_activation(Tensor& x, Activation act) { kernels::active().activate(x.data(), x.size(), detail::act_kind(act)); }
void relu_inplace(Tensor& x) { apply_activation(x, Activation::ReLU); }
void swish_inplace(Tensor& x) { apply_activation(x, Activation::Swish); }
void sigmoid_inplace(Tensor& x) { apply_activation(x, Activation::Sigmoid); }

void add_inplace(Tensor& y, const Tensor& x) {
  if (y.shape() != x.shape())
    throw Error("add_inplace: shapes " + shape_string(y.shape()) + " and " + shape_string(x.shape()) + " differ");
  kernels::active().add(y.data(), x.data(), y.size());
}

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
    const float* v = x.data() + p * c;
    double norm2 = 0.0;
    for (int64_t k = 0; k < c; ++k) norm2 += static_cast<double>(v[k]) * v[k];
    const float inv = static_cast<float>(1.0 / std::max(std::sqrt(norm2), 1e-12));
    float* o = out.data() + p * c;
    for (int64_t k = 0; k < c; ++k) o[k] = v[k] * inv;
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
