// Splitting work over threads. Kernels split over output rows or channels so
// one image pair (batch 1) keeps every thread busy.
#pragma once

#include <cstdint>
#include <functional>

namespace ccvpe {

// Calls body(i) for every i in [0, n) on up to `threads` threads (<= 1: the
// calling thread only). Returns when all calls have returned; the first
// exception thrown by a body is rethrown here.
void parallel_for(int64_t n, int threads, const std::function<void(int64_t)>& body);

// Threads for the next layer, asked as each layer starts: a stage running
// beside another takes more threads once the other is done. Kernels split
// work independently of the thread count, so results do not change.
using ThreadCount = std::function<int()>;

}  // namespace ccvpe
