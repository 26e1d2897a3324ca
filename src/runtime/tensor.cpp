#include "ccvpe/tensor.hpp"

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <map>
#include <mutex>
#include <new>
#include <sstream>
#include <utility>
#include <vector>

#include <sys/mman.h>

#include "ccvpe/error.hpp"

#if defined(__SANITIZE_ADDRESS__)
#define CCVPE_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define CCVPE_ASAN 1
#endif
#endif
#ifdef CCVPE_ASAN
#include <sanitizer/asan_interface.h>
#endif

namespace ccvpe {

std::string shape_string(const Shape& shape) {
  std::ostringstream s;
  s << '[';
  for (std::size_t i = 0; i < shape.size(); ++i) s << (i ? ", " : "") << shape[i];
  s << ']';
  return s.str();
}

namespace {

// AddressSanitizer cannot see inside the page pool's mappings; it is told.
#ifdef CCVPE_ASAN
void poison(const void* p, std::size_t n) { __asan_poison_memory_region(p, n); }
void unpoison(const void* p, std::size_t n) { __asan_unpoison_memory_region(p, n); }
#else
void poison(const void*, std::size_t) {}
void unpoison(const void*, std::size_t) {}
#endif

// Storage for tensors, recycled: a forward pass allocates and frees about a
// gigabyte of activations, and fresh pages from the OS cost a page fault each.
//
// Small blocks (64 KiB .. 1 MiB) wait in a cache of freed blocks (best fit,
// at most twice the request, 16 MiB in all). Large blocks are whole pages of
// their own mappings, and freed ones go to a page pool (192 MiB at most): a
// request takes the best-fitting pooled piece (its unused tail stays pooled)
// or, when no piece is large enough, a new address range into which pooled
// pieces are moved with mremap (their pages move, nothing is copied or
// faulted) and fresh pages fill the rest. Resident memory then stays near the
// largest set of live tensors, whatever the mix of sizes. Large sizes round
// up to 2 MiB: memory put together from smaller moved pieces writes slower (a
// page-table effect; README "Speed").
class BlockCache {
 public:
  static constexpr std::size_t kMinCached = std::size_t{1} << 16;
  static constexpr std::size_t kMaxCached = std::size_t{16} << 20;
  static constexpr std::size_t kMinPooled = std::size_t{1} << 20;
  static constexpr std::size_t kGranule = std::size_t{2} << 20;  // large sizes round up to this
  static constexpr std::size_t kMaxPooled = std::size_t{192} << 20;
  static constexpr std::size_t kPage = 4096;

  static BlockCache& instance() {
    static BlockCache* cache = new BlockCache;  // never destroyed: tensors may outlive statics
    return *cache;
  }

  // Returns a block of `bytes` or more; `block` receives its real size.
  void* take(std::size_t bytes, std::size_t& block) {
    if (bytes >= kMinPooled) {
      block = (bytes + kPage + kGranule - 1) / kGranule * kGranule;
      std::lock_guard<std::mutex> lock(mutex_);
      // Start each block at a different offset into its first page: tensors
      // that all began on a page boundary would alias in the caches and in
      // the CPU's 4 KiB store-to-load check, and streaming kernels slow down
      // severalfold.
      colour_ = (colour_ + 7 * Tensor::kAlignment) % kPage;
      char* base = static_cast<char*>(take_pages(block));
      // Under AddressSanitizer all but the tensor's own bytes stay poisoned.
      poison(base, block);
      unpoison(base + colour_, bytes);
      return base + colour_;
    }
    block = bytes;
    if (bytes >= kMinCached) {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = small_.lower_bound(bytes);
      if (it != small_.end() && it->first <= 2 * bytes) {
        void* p = it->second;
        block = it->first;
        small_bytes_ -= it->first;
        small_.erase(it);
        return p;
      }
    }
    void* p = std::aligned_alloc(Tensor::kAlignment, bytes);
    if (!p) throw std::bad_alloc();
    return p;
  }

  // `bytes` is the block's real size, as take() reported it.
  void give(void* p, std::size_t bytes) {
    if (bytes >= kMinPooled) {
      std::lock_guard<std::mutex> lock(mutex_);
      give_pages(reinterpret_cast<void*>(reinterpret_cast<std::uintptr_t>(p) / kPage * kPage), bytes);
      return;
    }
    if (bytes >= kMinCached) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (small_bytes_ + bytes <= kMaxCached) {
        small_.emplace(bytes, p);
        small_bytes_ += bytes;
        return;
      }
    }
    std::free(p);
  }

 private:
  using Piece = std::pair<char*, std::size_t>;  // lies within one mapping, so mremap can move it

  void* take_pages(std::size_t n) {
    auto it = pool_.lower_bound(n);
    if (it != pool_.end()) {  // best fit; the tail stays pooled
      char* p = it->second;
      const std::size_t size = it->first;
      pool_.erase(it);
      pooled_ -= size;
      if (size > n) put(p + n, size - n);
      return p;
    }
    // Assemble: reserve n bytes of addresses, move pooled pieces in (largest first), fill the rest fresh.
    void* r = mmap(nullptr, n, PROT_NONE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
    if (r == MAP_FAILED) throw std::bad_alloc();
    char* base = static_cast<char*>(r);
    std::vector<Piece> pieces;
    std::size_t off = 0;
    while (off < n && !pool_.empty()) {
      auto last = std::prev(pool_.end());
      char* p = last->second;
      const std::size_t size = last->first, k = std::min(size, n - off);
      pool_.erase(last);
      pooled_ -= size;
      if (mremap(p, k, k, MREMAP_MAYMOVE | MREMAP_FIXED, base + off) == MAP_FAILED) {
        put(p, size);
        break;  // the rest comes fresh
      }
      unpoison(p, k);  // the range is unmapped now; whatever is mapped there next starts clean
      if (size > k) put(p + k, size - k);
      pieces.emplace_back(base + off, k);
      off += k;
    }
    if (off < n) {
      if (mmap(base + off, n - off, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_FIXED, -1, 0) ==
          MAP_FAILED) {
        for (const Piece& q : pieces) put(q.first, q.second);
        unpoison(base + off, n - off);
        munmap(base + off, n - off);
        throw std::bad_alloc();
      }
      pieces.emplace_back(base + off, n - off);
    }
    if (pieces.size() > 1) assembled_.emplace(base, std::move(pieces));
    return base;
  }

  void give_pages(void* block, std::size_t n) {
    char* p = static_cast<char*>(block);
    auto it = assembled_.find(p);
    if (it == assembled_.end()) {
      put(p, n);
    } else {
      for (const Piece& q : it->second) put(q.first, q.second);
      assembled_.erase(it);
    }
    while (pooled_ > kMaxPooled) {  // over the cap: unmap the largest pieces
      auto last = std::prev(pool_.end());
      unpoison(last->second, last->first);
      munmap(last->second, last->first);
      pooled_ -= last->first;
      pool_.erase(last);
    }
  }

  void put(char* p, std::size_t n) {
    poison(p, n);  // a use after free or an overflow into pooled pages is reported
    pool_.emplace(n, p);
    pooled_ += n;
  }

  std::mutex mutex_;
  std::multimap<std::size_t, void*> small_;
  std::size_t small_bytes_ = 0;
  std::multimap<std::size_t, char*> pool_;          // free pieces by size
  std::size_t pooled_ = 0;
  std::map<char*, std::vector<Piece>> assembled_;
  std::size_t colour_ = 0;  // live blocks made of several pieces
};

}  // namespace

namespace {
constexpr std::size_t kHugePage = BlockCache::kGranule;  // 2 MiB
constexpr std::size_t kHugeMin = 2 * kHugePage;
}  // namespace

void* allocate_weight_storage(std::size_t bytes) {
  if (bytes < kHugeMin) {
    const std::size_t a = Tensor::kAlignment;
    void* p = std::aligned_alloc(a, (bytes + a - 1) / a * a);
    if (!p) throw std::bad_alloc();
    return p;
  }
  // Map one huge page more than needed, then unmap the misaligned head and tail.
  const std::size_t n = (bytes + BlockCache::kPage - 1) / BlockCache::kPage * BlockCache::kPage;
  void* r = mmap(nullptr, n + kHugePage, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (r == MAP_FAILED) throw std::bad_alloc();
  char* raw = static_cast<char*>(r);
  char* p = reinterpret_cast<char*>((reinterpret_cast<std::uintptr_t>(raw) + kHugePage - 1) / kHugePage * kHugePage);
  if (p > raw) munmap(raw, static_cast<std::size_t>(p - raw));
  if (raw + n + kHugePage > p + n) munmap(p + n, static_cast<std::size_t>(raw + n + kHugePage - (p + n)));
  madvise(p, n, MADV_HUGEPAGE);  // advice only: without THP these stay 4 KiB pages
  return p;
}

void free_weight_storage(void* p, std::size_t bytes) noexcept {
  if (!p) return;
  if (bytes < kHugeMin) {
    std::free(p);
    return;
  }
  munmap(p, (bytes + BlockCache::kPage - 1) / BlockCache::kPage * BlockCache::kPage);
}

void Tensor::Free::operator()(float* p) const { BlockCache::instance().give(p, bytes); }

static int64_t element_count(const Shape& shape) {
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d < 0) throw Error("negative tensor dimension in " + shape_string(shape));
    if (d != 0 && n > std::numeric_limits<int64_t>::max() / 4 / d)
      throw Error("tensor too large: " + shape_string(shape));
    n *= d;
  }
  return n;
}

Tensor::Tensor(Shape shape, bool zero) : shape_(std::move(shape)), size_(element_count(shape_)) {
  if (size_ == 0) return;
  std::size_t bytes = static_cast<std::size_t>(size_) * sizeof(float);
  bytes = (bytes + kAlignment - 1) / kAlignment * kAlignment;
  std::size_t block = 0;
  void* p = BlockCache::instance().take(bytes, block);
  data_ = std::unique_ptr<float[], Free>(static_cast<float*>(p), Free{block});
  if (zero) std::fill_n(data_.get(), size_, 0.0f);
}

Tensor::Tensor(Shape shape) : Tensor(std::move(shape), true) {}

Tensor Tensor::uninitialized(Shape shape) { return Tensor(std::move(shape), false); }

Tensor::Tensor(const Tensor& other) : Tensor(other.shape_) {
  std::copy_n(other.data(), size_, data());
}

Tensor& Tensor::operator=(const Tensor& other) {
  if (this != &other) *this = Tensor(other);
  return *this;
}

void Tensor::reshape(Shape shape) {
  if (element_count(shape) != size_)
    throw Error("cannot reshape " + shape_string(shape_) + " to " + shape_string(shape));
  shape_ = std::move(shape);
}

Tensor from_chw(const float* chw, int64_t c, int64_t h, int64_t w) {
  Tensor out({h, w, c});
  for (int64_t k = 0; k < c; ++k)
    for (int64_t i = 0; i < h * w; ++i) out[i * c + k] = chw[k * h * w + i];
  return out;
}

Tensor from_chw(const Tensor& chw) {
  if (chw.rank() != 3) throw Error("from_chw: expected [C, H, W], got " + shape_string(chw.shape()));
  return from_chw(chw.data(), chw.dim(0), chw.dim(1), chw.dim(2));
}

Tensor to_chw(const Tensor& hwc) {
  if (hwc.rank() != 3) throw Error("to_chw: expected [H, W, C], got " + shape_string(hwc.shape()));
  const int64_t h = hwc.dim(0), w = hwc.dim(1), c = hwc.dim(2);
  Tensor out({c, h, w});
  for (int64_t k = 0; k < c; ++k)
    for (int64_t i = 0; i < h * w; ++i) out[k * h * w + i] = hwc[i * c + k];
  return out;
}

}  // namespace ccvpe
