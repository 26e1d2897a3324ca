// Depthwise convs (groups == Cin == Cout, the encoders' 3x3 and 5x5): each
// channel its own filter, vectorised over channels, split over output rows;
// and the same after a 1x1 expansion made band by band (forward_expanded).
#include <algorithm>

#include "layer_util.hpp"

namespace ccvpe {

Tensor Conv2d::forward_depthwise(const Tensor& x, Context& ctx) const {
  LayerTimer timer(ctx, "conv.depthwise", x.shape(), cout_);
  const int64_t h = x.dim(0), w = x.dim(1), c = cin_;
  const int64_t ho = output_extent(x, 0), wo = output_extent(x, 1);
  Tensor out = Tensor::uninitialized({ho, wo, c});
  ctx.count_flops(2 * ho * wo * c * kh_ * kw_);
  const kernels::DepthwiseParams p{x.data(), depthwise_.data(), bias_.data(), out.data(), h, w, c, ho, wo,
                                   kh_,      kw_,              stride_,      pad_.top,   pad_.left,
                                   mode_ == PadMode::CircularW, detail::act_kind(act_), 0};
  const kernels::Table& kt = kernels::active();
  ctx.parallel_for(ho, [&](int64_t y, Scratch&) { kt.depthwise_rows(p, y, y + 1); });
  return out;
}

Tensor Conv2d::forward_expanded(const Conv2d& expand, const Tensor& x, Context& ctx, int64_t rows_per_band) const {
  if (!depthwise() || !expand.pointwise() || expand.cout_ != cin_)
    throw Error("Conv2d::forward_expanded: needs a depthwise conv after a 1x1, stride 1, unpadded conv to its " +
                std::to_string(cin_) + " channels; got " + std::to_string(expand.cin_) + " -> " +
                std::to_string(expand.cout_) + " (" + std::to_string(expand.kh_) + "x" + std::to_string(expand.kw_) +
                ") before " + std::to_string(cin_) + " -> " + std::to_string(cout_) + " in groups of " +
                std::to_string(groups_));
  detail::require_hwc(x, expand.cin_, "Conv2d::forward_expanded");
  LayerTimer timer(ctx, "conv.expand_depthwise", x.shape(), cout_);
  const int64_t h = x.dim(0), w = x.dim(1), ci = expand.cin_, c = cin_;
  const int64_t ho = output_extent(x, 0), wo = output_extent(x, 1);
  Tensor out = Tensor::uninitialized({ho, wo, c});
  ctx.count_flops(2 * h * w * c * ci + 2 * ho * wo * c * kh_ * kw_);  // as the two layers
  // Fixed bands (the result does not depend on the thread count): each
  // recomputes the kh - stride rows it shares with the next, so not too thin.
  const int64_t rows = rows_per_band > 0 ? rows_per_band
                                         : std::clamp<int64_t>((int64_t{1} << 20) / (w * c * stride_), 1,
                                                               std::max<int64_t>(1, (ho + 3) / 4));
  const int64_t bands = (ho + rows - 1) / rows;
  const kernels::Table& kt = kernels::active();
  ctx.parallel_for(bands, [&](int64_t b, Scratch& scratch) {
    const int64_t y0 = b * rows, y1 = std::min(ho, y0 + rows);
    // Expanded rows [r0, r1): those inside the map that the windows of outputs y0 .. y1 read.
    const int64_t r0 = std::clamp<int64_t>(y0 * stride_ - pad_.top, 0, h);
    const int64_t r1 = std::clamp<int64_t>((y1 - 1) * stride_ - pad_.top + kh_, r0, h);
    float* band = scratch.floats(static_cast<std::size_t>(std::max<int64_t>(1, (r1 - r0) * w * c)));
    // [rows, W, Cin'] -> [rows, W, C], as Conv2d::forward_gemm makes them (the same bits)
    expand.packed_[0].multiply((r1 - r0) * w, x.data() + r0 * w * ci, ci, band, c, false, 0, -1, 0, -1,
                               detail::epilogue_of(expand.bias_.data(), expand.act_));
    const kernels::DepthwiseParams p{band, depthwise_.data(), bias_.data(), out.data(), h, w, c, ho, wo,
                                     kh_,  kw_,              stride_,      pad_.top,   pad_.left,
                                     mode_ == PadMode::CircularW, detail::act_kind(act_), r0};
    kt.depthwise_rows(p, y0, y1);
  });
  return out;
}

}  // namespace ccvpe
