// Image decoding: decode_image (read_image's header checks, then
// cv::imdecode) on arbitrary bytes, and the decoded image through
// preprocess. The pixel limit is lowered to 2^20 here so that forged
// headers of legal but large sizes do not make each run slow; the header
// parsing is the same as with the default limit.
#include <cmath>
#include <cstdlib>

#include "ccvpe/error.hpp"
#include "ccvpe/image_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const cv::Mat m = ccvpe::decode_image(data, size, "fuzz.img", int64_t{1} << 20);
    if (m.type() != CV_8UC3 || m.empty()) std::abort();
    const ccvpe::Tensor t = ccvpe::preprocess(m, 8, 16);
    for (int64_t i = 0; i < t.size(); ++i)
      if (!std::isfinite(t.data()[i])) std::abort();
  } catch (const ccvpe::Error&) {
  }
  return 0;
}
