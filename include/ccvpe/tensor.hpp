// Tensor: float32 storage, 64-byte aligned, with an explicit shape.
//
// Activation maps are kept as [H, W, C] (channels innermost, "HWC"): 1x1
// convolutions and im2col rows are then plain row-major GEMM operands and
// per-pixel operations (L2 norm, matching) read contiguous vectors. The
// reference and its golden tensors use NCHW; from_chw()/to_chw() are the only
// conversions between the two.
//
// Storage of large tensors is recycled process-wide (tensor.cpp): freed
// blocks of 1 MiB and more go to a pool of pages (192 MiB at most) from which
// a block of any size can be put together without copying or faulting, so
// resident memory stays near the largest set of live tensors; smaller ones
// to a cache of freed blocks (16 MiB). A forward pass allocates and frees
// about a gigabyte of activations, and fresh pages cost a page fault each.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace ccvpe {

using Shape = std::vector<int64_t>;

std::string shape_string(const Shape& shape);  // "[3, 320, 640]"

class Tensor {
 public:
  static constexpr std::size_t kAlignment = 64;

  Tensor() = default;
  explicit Tensor(Shape shape);  // zero-filled
  Tensor(std::initializer_list<int64_t> shape) : Tensor(Shape(shape)) {}
  // Contents undefined: for outputs a kernel overwrites completely.
  static Tensor uninitialized(Shape shape);
  Tensor(const Tensor& other);
  Tensor& operator=(const Tensor& other);
  Tensor(Tensor&&) noexcept = default;
  Tensor& operator=(Tensor&&) noexcept = default;

  const Shape& shape() const { return shape_; }
  int rank() const { return static_cast<int>(shape_.size()); }
  int64_t dim(int i) const { return shape_.at(static_cast<std::size_t>(i)); }
  int64_t size() const { return size_; }
  bool empty() const { return size_ == 0; }

  float* data() { return data_.get(); }
  const float* data() const { return data_.get(); }
  float& operator[](int64_t i) { return data_[i]; }
  float operator[](int64_t i) const { return data_[i]; }

  // Same element count, new shape; throws ccvpe::Error otherwise.
  void reshape(Shape shape);

  // [H, W, C] element access (rank-3 tensors).
  float& at(int64_t y, int64_t x, int64_t c) { return data_[(y * shape_[1] + x) * shape_[2] + c]; }
  float at(int64_t y, int64_t x, int64_t c) const { return data_[(y * shape_[1] + x) * shape_[2] + c]; }

 private:
  struct Free {
    Free() : bytes(0) {}
    explicit Free(std::size_t n) : bytes(n) {}
    std::size_t bytes;  // the block's size, for the block cache
    void operator()(float* p) const;
  };
  Tensor(Shape shape, bool zero);
  Shape shape_;
  int64_t size_ = 0;
  std::unique_ptr<float[], Free> data_;
};

// The pool large tensors (1 MiB and more) are taken from and given back to:
// its free and its live bytes.
struct TensorPoolUsage {
  std::size_t free_bytes = 0, live_bytes = 0;
};
TensorPoolUsage tensor_pool_usage();
// Makes the pool hold at least `bytes` free, its pages faulted in now (a
// process's first forward pass then takes no fresh pages: Model::load
// reserves what one estimate uses).
void reserve_tensor_pool(std::size_t bytes);

// Storage for packed weights, which live as long as the model: buffers of
// 4 MiB and more are their own 2 MiB-aligned mappings marked for transparent
// huge pages, so the ~220 MB of a model take a few hundred page faults at
// load instead of ~56,000 of 4 KiB pages, and the decoders' weight streams
// miss the TLB less.
void* allocate_weight_storage(std::size_t bytes);
void free_weight_storage(void* p, std::size_t bytes) noexcept;

// n packed weights: owned (allocate_weight_storage, uninitialised until the
// packing loops write every element) or a read-only view into memory kept
// alive by `keep` (a mapped weight cache, weight_cache.hpp). Copies share
// the storage: weights are written only while a layer is made.
class WeightBuffer {
 public:
  WeightBuffer() = default;
  explicit WeightBuffer(std::size_t n);
  WeightBuffer(std::shared_ptr<const void> keep, const float* data, std::size_t n);

  const float* data() const { return data_; }
  std::size_t size() const { return size_; }
  float operator[](std::size_t i) const { return data_[i]; }
  // Owned storage only (ccvpe::Error for a view): where a layer packs its weights.
  float* mutable_data();

 private:
  std::shared_ptr<const void> keep_;
  const float* data_ = nullptr;
  std::size_t size_ = 0;
  bool owned_ = false;
};

// [C, H, W] (planar, the reference's layout) <-> [H, W, C].
Tensor from_chw(const float* chw, int64_t c, int64_t h, int64_t w);
Tensor from_chw(const Tensor& chw);  // rank 3 [C, H, W]
Tensor to_chw(const Tensor& hwc);    // rank 3 [H, W, C] -> [C, H, W]

}  // namespace ccvpe
