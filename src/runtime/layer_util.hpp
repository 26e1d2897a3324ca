// Helpers the runtime's layer files share (private to src/runtime).
#pragma once

#include <string>

#include "ccvpe/error.hpp"
#include "ccvpe/layers.hpp"
#include "kernels/dispatch.hpp"

namespace ccvpe::detail {

inline int act_kind(Activation a) {
  switch (a) {
    case Activation::ReLU: return kernels::kActReLU;
    case Activation::Swish: return kernels::kActSwish;
    case Activation::Sigmoid: return kernels::kActSigmoid;
    default: return kernels::kActNone;
  }
}

// A conv's bias and activation as a product's epilogue.
inline Epilogue epilogue_of(const float* bias, Activation a) {
  return Epilogue{bias, static_cast<Epilogue::Act>(act_kind(a))};
}

inline void require_hwc(const Tensor& x, int64_t channels, const char* layer) {
  if (x.rank() != 3 || x.dim(2) != channels)
    throw Error(std::string(layer) + ": expected input [H, W, " + std::to_string(channels) + "], got " +
                shape_string(x.shape()));
}

}  // namespace ccvpe::detail
