#include "ccvpe/tensor.hpp"

#include <algorithm>
#include <cstdlib>
#include <limits>
#include <map>
#include <mutex>
#include <new>
#include <sstream>
#include <stdexcept>

namespace ccvpe {

std::string shape_string(const Shape& shape) {
  std::ostringstream s;
  s << '[';
  for (std::size_t i = 0; i < shape.size(); ++i) s << (i ? ", " : "") << shape[i];
  s << ']';
  return s.str();
}

namespace {

// Freed blocks of at least kMinCached bytes wait here, up to kMaxCached bytes
// in all, for an allocation of a size they fit (best fit, at most twice the
// request). Beyond the cap blocks go back to the OS.
class BlockCache {
 public:
  static constexpr std::size_t kMinCached = std::size_t{1} << 16;
  static constexpr std::size_t kMaxCached = std::size_t{192} << 20;

  static BlockCache& instance() {
    static BlockCache* cache = new BlockCache;  // never destroyed: tensors may outlive statics
    return *cache;
  }

  // Returns a block of `bytes` or more; `block` receives its real size.
  void* take(std::size_t bytes, std::size_t& block) {
    block = bytes;
    if (bytes >= kMinCached) {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = free_.lower_bound(bytes);
      if (it != free_.end() && it->first <= 2 * bytes) {
        void* p = it->second;
        block = it->first;
        cached_ -= it->first;
        free_.erase(it);
        return p;
      }
    }
    void* p = std::aligned_alloc(Tensor::kAlignment, bytes);
    if (!p) throw std::bad_alloc();
    return p;
  }

  // `bytes` is the block's real size, as take() reported it.
  void give(void* p, std::size_t bytes) {
    if (bytes >= kMinCached) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (cached_ + bytes <= kMaxCached) {
        free_.emplace(bytes, p);
        cached_ += bytes;
        return;
      }
    }
    std::free(p);
  }

 private:
  std::mutex mutex_;
  std::multimap<std::size_t, void*> free_;
  std::size_t cached_ = 0;
};

}  // namespace

void Tensor::Free::operator()(float* p) const { BlockCache::instance().give(p, bytes); }

static int64_t element_count(const Shape& shape) {
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d < 0) throw std::invalid_argument("negative tensor dimension in " + shape_string(shape));
    if (d != 0 && n > std::numeric_limits<int64_t>::max() / 4 / d)
      throw std::length_error("tensor too large: " + shape_string(shape));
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
    throw std::invalid_argument("cannot reshape " + shape_string(shape_) + " to " + shape_string(shape));
  shape_ = std::move(shape);
}

Tensor from_chw(const float* chw, int64_t c, int64_t h, int64_t w) {
  Tensor out({h, w, c});
  for (int64_t k = 0; k < c; ++k)
    for (int64_t i = 0; i < h * w; ++i) out[i * c + k] = chw[k * h * w + i];
  return out;
}

Tensor from_chw(const Tensor& chw) {
  if (chw.rank() != 3) throw std::invalid_argument("from_chw: expected [C, H, W], got " + shape_string(chw.shape()));
  return from_chw(chw.data(), chw.dim(0), chw.dim(1), chw.dim(2));
}

Tensor to_chw(const Tensor& hwc) {
  if (hwc.rank() != 3) throw std::invalid_argument("to_chw: expected [H, W, C], got " + shape_string(hwc.shape()));
  const int64_t h = hwc.dim(0), w = hwc.dim(1), c = hwc.dim(2);
  Tensor out({c, h, w});
  for (int64_t k = 0; k < c; ++k)
    for (int64_t i = 0; i < h * w; ++i) out[k * h * w + i] = hwc[i * c + k];
  return out;
}

}  // namespace ccvpe
