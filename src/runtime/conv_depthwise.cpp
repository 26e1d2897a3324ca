// Depthwise convs (groups == Cin == Cout, the encoders' 3x3 and 5x5): each
// channel its own filter, vectorised over channels, split over output rows.
#include "layer_util.hpp"

namespace ccvpe {

Tensor Conv2d::forward_depthwise(const Tensor& x, Context& ctx) const {
  LayerTimer timer(ctx, "conv.depthwise");
  const int64_t h = x.dim(0), w = x.dim(1), c = cin_;
  const int64_t ho = output_extent(x, 0), wo = output_extent(x, 1);
  Tensor out = Tensor::uninitialized({ho, wo, c});
  ctx.count_flops(2 * ho * wo * c * kh_ * kw_);
  const kernels::DepthwiseParams p{x.data(), depthwise_.data(), bias_.data(), out.data(), h, w, c, ho, wo,
                                   kh_,      kw_,              stride_,      pad_.top,   pad_.left,
                                   mode_ == PadMode::CircularW, detail::act_kind(act_)};
  const kernels::Table& kt = kernels::active();
  ctx.parallel_for(ho, [&](int64_t y, Scratch&) { kt.depthwise_rows(p, y, y + 1); });
  return out;
}

}  // namespace ccvpe
