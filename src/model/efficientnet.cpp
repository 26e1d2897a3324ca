#include "ccvpe/efficientnet.hpp"

#include <algorithm>

#include "ccvpe/family.hpp"
#include "ccvpe/weights.hpp"

namespace ccvpe {
namespace {

BatchNorm load_bn(const WeightFile& w, const std::string& name, int64_t channels) {
  const Shape s{channels};
  auto vec = [&](const char* leaf) {
    const float* p = w.get(name + "." + leaf, s);
    return std::vector<float>(p, p + channels);
  };
  BatchNorm bn;
  bn.gamma = vec("weight");
  bn.beta = vec("bias");
  bn.mean = vec("running_mean");
  bn.var = vec("running_var");
  bn.eps = 1e-3f;
  return bn;
}

// A bias-free conv followed by its BatchNorm, folded.
Conv2d conv_bn(const WeightFile& w, const std::string& conv, const std::string& bn, int cin, int cout, int k,
               int stride, int groups, PadMode mode, Activation act) {
  const float* weight = w.get(conv + ".weight", {cout, cin / groups, k, k});
  Conv2d c(weight, nullptr, cin, cout, k, k, stride, static_same_padding(k, stride), groups, mode, act);
  c.fold_batchnorm(load_bn(w, bn, cout));
  return c;
}

constexpr int64_t kExpandedBandFloats = int64_t{2} << 20;  // 8 MiB

}  // namespace

EfficientNetB0::EfficientNetB0(const WeightFile& w, const std::string& prefix, PadMode mode) {
  const EfficientNetB0Table& b0 = efficientnet_b0();
  stem_ = conv_bn(w, prefix + "._conv_stem", prefix + "._bn0", 3, b0.stem_channels, 3, 2, 1, mode, Activation::Swish);
  int index = 0;
  for (const B0Stage& st : b0.stages) {
    for (int r = 0; r < st.repeats; ++r, ++index) {
      const int in = r == 0 ? st.in : st.out, stride = r == 0 ? st.stride : 1, c = in * st.expand;
      const std::string b = prefix + "._blocks." + std::to_string(index);
      Block blk;
      if (st.expand != 1) {
        blk.has_expand = true;
        blk.expand = conv_bn(w, b + "._expand_conv", b + "._bn0", in, c, 1, 1, 1, mode, Activation::Swish);
      }
      blk.depthwise =
          conv_bn(w, b + "._depthwise_conv", b + "._bn1", c, c, st.kernel, stride, c, mode, Activation::Swish);
      const int squeezed = std::max(1, static_cast<int>(in * b0.se_ratio));
      blk.se = SqueezeExcite(w.get(b + "._se_reduce.weight", {squeezed, c, 1, 1}),
                             w.get(b + "._se_reduce.bias", {squeezed}),
                             w.get(b + "._se_expand.weight", {c, squeezed, 1, 1}),
                             w.get(b + "._se_expand.bias", {c}), c, squeezed);
      blk.project = conv_bn(w, b + "._project_conv", b + "._bn2", c, st.out, 1, 1, 1, mode, Activation::None);
      blk.residual = stride == 1 && in == st.out;
      blocks_.push_back(std::move(blk));
    }
  }
  head_ = conv_bn(w, prefix + "._conv_head", prefix + "._bn1", b0.stages.back().out, b0.head_channels, 1, 1, 1, mode,
                  Activation::Swish);
}

Tensor EfficientNetB0::forward(const Tensor& image, Context& ctx, std::vector<Tensor>* taps) const {
  const std::array<int, 5>& tapped = efficientnet_b0().skip_blocks;
  if (taps) taps->clear();
  Tensor x = stem_.forward(image, ctx);
  for (std::size_t i = 0; i < blocks_.size(); ++i) {
    const Block& blk = blocks_[i];
    // The expanded maps of the first stages (up to 25 MB at 256 x 256 x 96)
    // go band by band straight into the depthwise conv; smaller ones whole,
    // where the rows bands would share cost more than they save.
    const bool large = blk.has_expand && x.dim(0) * x.dim(1) * blk.expand.cout() >= kExpandedBandFloats;
    Tensor y = large            ? blk.depthwise.forward_expanded(blk.expand, x, ctx)
               : blk.has_expand ? blk.depthwise.forward(blk.expand.forward(x, ctx), ctx)
                                : blk.depthwise.forward(x, ctx);
    blk.se.apply(y, ctx);
    y = blk.project.forward(y, ctx);
    if (blk.residual) add_inplace(y, x);
    x = std::move(y);
    if (taps && std::find(tapped.begin(), tapped.end(), static_cast<int>(i)) != tapped.end()) taps->push_back(x);
  }
  return head_.forward(x, ctx);
}

}  // namespace ccvpe
