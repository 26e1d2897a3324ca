#include "ccvpe/flops.hpp"

#include <atomic>

namespace ccvpe {
namespace {
std::atomic<int64_t> counter{0};
}
int64_t flops_counted() { return counter.load(std::memory_order_relaxed); }
void count_flops(int64_t n) { counter.fetch_add(n, std::memory_order_relaxed); }
}  // namespace ccvpe
