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

// n bytes (a multiple of 4 KiB) of fresh anonymous memory at a 2 MiB boundary
// (one 2 MiB more is mapped, the misaligned head and tail unmapped), marked
// for transparent huge pages (advice only: without THP they stay 4 KiB
// pages); nullptr when the kernel refuses.
constexpr std::size_t kTwoMiB = std::size_t{2} << 20;
char* map_huge_aligned(std::size_t n) {
  void* r = mmap(nullptr, n + kTwoMiB, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (r == MAP_FAILED) return nullptr;
  char* raw = static_cast<char*>(r);
  char* p = reinterpret_cast<char*>((reinterpret_cast<std::uintptr_t>(raw) + kTwoMiB - 1) / kTwoMiB * kTwoMiB);
  if (p > raw) munmap(raw, static_cast<std::size_t>(p - raw));
  if (raw + n + kTwoMiB > p + n) munmap(p + n, static_cast<std::size_t>(raw + n + kTwoMiB - (p + n)));
  madvise(p, n, MADV_HUGEPAGE);
  return p;
}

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
// at most twice the request, 16 MiB in all). Large blocks are whole pages,
// and freed ones go to a page pool (192 MiB at most) of free address ranges,
// each merged with the free ranges it touches: a request takes the
// best-fitting range (its unused tail stays free) or, when none is large
// enough, a new address range into which free pieces are moved with mremap
// (their pages move, nothing is copied or faulted) and fresh pages fill the
// rest. A range may span several mappings; it records them as pieces, since
// mremap moves one mapping's pages at a time. Resident memory then stays near
// the largest set of live tensors, whatever the mix of sizes. Large sizes
// round up to 2 MiB: memory put together from smaller moved pieces writes
// slower (a page-table effect; docs/performance.md).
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
      give_pages(reinterpret_cast<void*>(reinterpret_cast<std::uintptr_t>(p) / kPage * kPage));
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

  // Free pooled bytes and bytes of live large blocks.
  std::pair<std::size_t, std::size_t> usage() {
    std::lock_guard<std::mutex> lock(mutex_);
    return {pooled_, live_bytes_};
  }

  // Makes the pool hold at least `bytes` free: fresh huge pages, faulted in
  // outside the lock (other threads' tensors come and go meanwhile). On a VM
  // the first write to each 4 KiB page costs about 1 us even after
  // MAP_POPULATE (the hypervisor's page tables): 60 ms for one estimate's
  // tensors, against 1-2 ms in 2 MiB pages.
  void reserve(std::size_t bytes) {
    std::size_t n;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (bytes <= pooled_) return;
      n = (bytes - pooled_ + kGranule - 1) / kGranule * kGranule;
    }
    char* p = map_huge(n);
    if (!p) return;  // advice only: the pages then come as tensors need them
    std::lock_guard<std::mutex> lock(mutex_);
    insert_free(p, n, Pieces{{p, n, next_id_++}});
  }

 private:
  // map_huge_aligned's n bytes, faulted in now.
  static char* map_huge(std::size_t n) {
    char* p = map_huge_aligned(n);
    if (!p) return nullptr;
#ifdef MADV_POPULATE_WRITE
    if (madvise(p, n, MADV_POPULATE_WRITE) != 0)
#endif
      for (std::size_t i = 0; i < n; i += kPage) p[i] = 0;
    return p;
  }

  // A piece of a range lies within one mapping (mremap can move it); `id`
  // names that mapping, so neighbouring pieces of the same one merge.
  struct Piece {
    char* p;
    std::size_t n;
    uint64_t id;
  };
  using Pieces = std::vector<Piece>;  // in address order, tiling a range

  void* take_pages(std::size_t n) {
    auto best = by_size_.lower_bound(n);  // best fit: the smallest free range that holds n
    if (best != by_size_.end()) {
      char* p = best->second;
      Pieces pieces = std::move(free_[p]);
      const std::size_t size = best->first;
      erase_free(p, size);
      Pieces tail = split(pieces, n);
      if (size > n) insert_free(p + n, size - n, std::move(tail));
      live_.emplace(p, std::move(pieces));
      live_bytes_ += n;
      return p;
    }
    // None: reserve n bytes of addresses, move free pieces in (largest range
    // first; their pages move, nothing is copied or faulted), fill the rest
    // fresh (MAP_POPULATE: one call faults them all in, not one fault a page).
    void* r = mmap(nullptr, n, PROT_NONE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
    if (r == MAP_FAILED) throw std::bad_alloc();
    char* base = static_cast<char*>(r);
    Pieces pieces;
    std::size_t off = 0;
    bool failed = false;
    while (off < n && !failed && !by_size_.empty()) {
      auto largest = std::prev(by_size_.end());
      char* p = largest->second;
      const std::size_t size = largest->first;
      Pieces from = std::move(free_[p]);
      erase_free(p, size);
      std::size_t used = 0;  // bytes of this range moved
      for (Piece& q : from) {
        if (off == n) break;
        const std::size_t k = std::min(q.n, n - off);
        if (mremap(q.p, k, k, MREMAP_MAYMOVE | MREMAP_FIXED, base + off) == MAP_FAILED) {
          failed = true;  // the rest comes fresh
          break;
        }
        unpoison(q.p, k);  // the range is unmapped now; whatever is mapped there next starts clean
        pieces.push_back({base + off, k, next_id_++});
        off += k;
        used += k;
        if (k < q.n) break;
      }
      Pieces rest = split(from, used);  // what was not moved stays free (the moved part is unmapped)
      if (used < size) insert_free(p + used, size - used, std::move(rest));
    }
    if (off < n) {
      if (mmap(base + off, n - off, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_FIXED | MAP_POPULATE, -1, 0) ==
          MAP_FAILED) {
        for (const Piece& q : pieces) insert_free(q.p, q.n, Pieces{q});
        unpoison(base + off, n - off);
        munmap(base + off, n - off);
        throw std::bad_alloc();
      }
      pieces.push_back({base + off, n - off, next_id_++});
    }
    live_.emplace(base, std::move(pieces));
    live_bytes_ += n;
    return base;
  }

  // A freed block merges with the free ranges beside it: a forward pass asks
  // for the same sizes each time, so after the first few its blocks come out
  // of ranges without moving anything (breaking blocks back into their
  // pieces on every free and moving them again cost 4-5 % of an estimate in
  // mremap's page-table updates). The block's size is its pieces' (its
  // pages), not the bytes asked for.
  void give_pages(void* block) {
    char* p = static_cast<char*>(block);
    auto it = live_.find(p);
    std::size_t size = 0;
    for (const Piece& q : it->second) size += q.n;
    insert_free(p, size, std::move(it->second));
    live_.erase(it);
    live_bytes_ -= size;
    while (pooled_ > kMaxPooled) {  // over the cap: unmap the largest range (munmap spans mappings)
      auto last = std::prev(by_size_.end());
      char* q = last->second;
      const std::size_t n = last->first;
      erase_free(q, n);
      unpoison(q, n);
      munmap(q, n);
    }
  }

  // pieces -> the first n bytes; returns the rest (a piece cut in two keeps its id in both halves).
  static Pieces split(Pieces& pieces, std::size_t n) {
    std::size_t off = 0, i = 0;
    while (i < pieces.size() && off + pieces[i].n <= n) off += pieces[i++].n;  // wholly within the first n
    Pieces rest;
    if (i < pieces.size() && off < n) {  // pieces[i] straddles n
      Piece& cut = pieces[i++];
      rest.push_back({cut.p + (n - off), cut.n - (n - off), cut.id});
      cut.n = n - off;
    }
    rest.insert(rest.end(), pieces.begin() + static_cast<std::ptrdiff_t>(i), pieces.end());
    pieces.resize(i);
    return rest;
  }

  // A free range [p, p + n), merged with free neighbours that touch it.
  void insert_free(char* p, std::size_t n, Pieces pieces) {
    poison(p, n);  // a use after free or an overflow into pooled pages is reported
    auto next = free_.lower_bound(p);
    if (next != free_.end() && next->first == p + n) {
      const std::size_t m = range_size(next);
      Pieces after = std::move(next->second);
      erase_free(next->first, m);
      append(pieces, after);
      n += m;
    }
    auto prev = free_.lower_bound(p);
    if (prev != free_.begin() && (prev = std::prev(prev), prev->first + range_size(prev) == p)) {
      char* q = prev->first;
      const std::size_t m = range_size(prev);
      Pieces before = std::move(prev->second);
      erase_free(q, m);
      append(before, pieces);
      pieces = std::move(before);
      p = q;
      n += m;
    }
    free_.emplace(p, std::move(pieces));
    by_size_.emplace(n, p);
    pooled_ += n;
  }

  static void append(Pieces& a, const Pieces& b) {
    for (const Piece& q : b) {
      if (!a.empty() && a.back().id == q.id && a.back().p + a.back().n == q.p)
        a.back().n += q.n;
      else
        a.push_back(q);
    }
  }

  static std::size_t range_size(std::map<char*, Pieces>::const_iterator it) {
    std::size_t n = 0;
    for (const Piece& q : it->second) n += q.n;
    return n;
  }

  void erase_free(char* p, std::size_t n) {
    auto range = by_size_.equal_range(n);
    for (auto it = range.first; it != range.second; ++it)
      if (it->second == p) {
        by_size_.erase(it);
        break;
      }
    free_.erase(p);
    pooled_ -= n;
  }

  std::mutex mutex_;
  std::multimap<std::size_t, void*> small_;
  std::size_t small_bytes_ = 0;
  std::map<char*, Pieces> free_;              // free ranges by address
  std::multimap<std::size_t, char*> by_size_;  // the same by size
  std::size_t pooled_ = 0;                     // bytes in them
  std::map<char*, Pieces> live_;               // large blocks in use
  std::size_t live_bytes_ = 0;                 // their pages
  uint64_t next_id_ = 0;                       // mappings made so far
  std::size_t colour_ = 0;  // the next large block's offset into its first page
};

}  // namespace

namespace {
constexpr std::size_t kHugeMin = 2 * kTwoMiB;
}  // namespace

void* allocate_weight_storage(std::size_t bytes) {
  if (bytes < kHugeMin) {
    const std::size_t a = Tensor::kAlignment;
    void* p = std::aligned_alloc(a, (bytes + a - 1) / a * a);
    if (!p) throw std::bad_alloc();
    return p;
  }
  char* p = map_huge_aligned((bytes + BlockCache::kPage - 1) / BlockCache::kPage * BlockCache::kPage);
  if (!p) throw std::bad_alloc();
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

WeightBuffer::WeightBuffer(std::size_t n) : size_(n), owned_(true) {
  if (n == 0) return;
  const std::size_t bytes = n * sizeof(float);
  float* p = static_cast<float*>(allocate_weight_storage(bytes));
  keep_ = std::shared_ptr<const void>(p, [bytes](const void* q) { free_weight_storage(const_cast<void*>(q), bytes); });
  data_ = p;
}

WeightBuffer::WeightBuffer(std::shared_ptr<const void> keep, const float* data, std::size_t n)
    : keep_(std::move(keep)), data_(data), size_(n) {}

float* WeightBuffer::mutable_data() {
  if (!owned_) throw Error("WeightBuffer: the weights are a read-only view (a mapped weight cache)");
  return const_cast<float*>(data_);
}

TensorPoolUsage tensor_pool_usage() {
  const auto [free, live] = BlockCache::instance().usage();
  return {free, live};
}

void reserve_tensor_pool(std::size_t bytes) { BlockCache::instance().reserve(bytes); }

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
