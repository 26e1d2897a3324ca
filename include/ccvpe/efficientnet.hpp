// EfficientNet-B0 feature encoder (docs/reference.md section 2), as the `efficientnet_pytorch`
// package names it, with BatchNorm folded into each conv at load.
#pragma once

#include <string>
#include <vector>

#include "ccvpe/context.hpp"
#include "ccvpe/layers.hpp"
#include "ccvpe/tensor.hpp"

namespace ccvpe {

class WeightFile;

class EfficientNetB0 {
 public:
  EfficientNetB0() = default;
  // prefix: "grd_efficientnet" or "sat_efficientnet". CircularW wraps the W
  // padding of every conv (360 deg panoramas); H padding stays zero.
  EfficientNetB0(const WeightFile& weights, const std::string& prefix, PadMode mode);

  // [H, W, 3] -> head output [H/32-ish, W/32-ish, 1280]. When taps is given it
  // receives the outputs (after the residual add) of the blocks the aerial
  // decoder taps, efficientnet_b0().skip_blocks, in block order (0, 2, 4, 10, 15).
  Tensor forward(const Tensor& image, Context& ctx, std::vector<Tensor>* taps = nullptr) const;
  // Every field, through a weight-cache archive (weight_cache.cpp reads and writes the packed weights with it).
  template <class Archive>
  void serialize(Archive& ar);

 private:
  struct Block {
    bool has_expand = false;
    Conv2d expand;     // 1x1 in -> C, swish
    Conv2d depthwise;  // k x k, groups C, swish
    SqueezeExcite se;
    Conv2d project;    // 1x1 C -> out
    bool residual = false;
  };
  Conv2d stem_;  // 3x3 s2 3 -> 32, swish
  std::vector<Block> blocks_;
  Conv2d head_;  // 1x1 320 -> 1280, swish
};

}  // namespace ccvpe
