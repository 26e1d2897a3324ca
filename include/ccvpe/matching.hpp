// Rolling and matching (docs/reference.md section 4): cosine similarity of a ground
// descriptor with every rolled window of an aerial descriptor map.
#pragma once

#include <cstdint>
#include <vector>

#include "ccvpe/context.hpp"
#include "ccvpe/tensor.hpp"
#include "ccvpe/family.hpp"

namespace ccvpe {

// map [N, M, C], g [g_len] -> scores [N, M, R] with
//   scores[i, j, r] = <g, w> / (|w| |g|),  w[c] = map[i, j, (start + c + r * step) mod C],
// start = 0 (front) or int(C/2 - g_len/2) (centre), c = 0 .. g_len-1.
// Deviation from the reference: where the cosine is undefined in float, |w| = 0,
// |g| = 0 or |w|^2 overflowing, the score is 0 instead of NaN (or 0 / NaN).
// zero_windows, when given, receives the number of (i, j, r) so scored.
Tensor match_descriptor(const Tensor& map, const float* g, int64_t g_len, int orientations, int roll_step,
                        MatchingWindow window, Context& ctx, int64_t* zero_windows = nullptr);

// The localisation decoder's input at each level, in one pass:
// scores [N, M, R], map [N, M, C] -> [N, M, 1 + C] =
// cat(max over the listed channels of the scores (all when empty), l2_normalize_channels(map)).
Tensor localization_input(const Tensor& scores, const std::vector<int>& channels, const Tensor& map, Context& ctx);

}  // namespace ccvpe
