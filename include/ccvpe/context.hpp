// The execution context every layer's forward() runs in: how many threads it
// may use, the scratch memory of each worker, and what the call counts (FLOPs)
// and times. Nothing about execution lives in globals or thread_locals, so
// several estimates can run at once, each in its own Context.
//
// A Context belongs to one caller at a time. Stages that run side by side get
// their own Context from beside(), which shares the FLOP count and timings
// with its parent but not the scratch.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "ccvpe/tensor.hpp"

namespace ccvpe {

// Threads for the next layer, asked as each layer starts: a stage running
// beside another takes more threads once the other is done. Kernels split
// work independently of the thread count, so results do not change.
using ThreadCount = std::function<int()>;

// A worker's scratch memory, reused across the layers of one Context.
// 64-byte aligned like every Tensor, so vector code rounds the same way in
// every call.
class Scratch {
 public:
  float* floats(std::size_t n);  // contents undefined; valid until the next floats() of this worker

 private:
  Tensor buffer_;
};

class Context {
 public:
  explicit Context(int threads = 1);
  explicit Context(ThreadCount threads);

  // The thread count for the layer starting now (>= 1).
  int threads() const;

  // body(i, scratch) for every i in [0, n) on up to threads() threads, each
  // taking a contiguous share of the indices; scratch is the running
  // worker's own. Returns when all calls have returned; the first exception
  // thrown is rethrown, and no index starts after it.
  void parallel_for(int64_t n, const std::function<void(int64_t, Scratch&)>& body);

  // Multiply-adds count 2 FLOP; direct-convolution counts for Winograd layers.
  void count_flops(int64_t n);
  int64_t flops() const;

  // Wall time by name (seconds, summed over calls). record_layers(true) makes
  // every layer add its own, under its algorithm's name ("conv.winograd", ...).
  void add_time(const std::string& name, double seconds);
  std::map<std::string, double> timings() const;
  void record_layers(bool on);
  bool recording_layers() const;

  // A context for a stage running beside this one, with its own thread count
  // and scratch, counting into the same FLOPs and timings.
  Context beside(ThreadCount threads) const;

 private:
  struct Stats;
  ThreadCount threads_;
  std::shared_ptr<Stats> stats_;
  std::vector<std::unique_ptr<Scratch>> workers_;
};

// Times a scope into ctx under `name` when the context records layers, and
// with a shape (`input` [H, W, C], `outputs` channels) also under
// "NAME [H, W, C] -> OUTPUTS" (one entry per distinct layer shape).
class LayerTimer {
 public:
  LayerTimer(Context& ctx, const char* name);
  LayerTimer(Context& ctx, const char* name, const Shape& input, int64_t outputs);
  ~LayerTimer();
  LayerTimer(const LayerTimer&) = delete;
  LayerTimer& operator=(const LayerTimer&) = delete;

 private:
  Context& ctx_;
  const char* name_;
  std::string shape_;  // "" without a shape or when not recording
  int64_t start_ns_ = -1;
};

}  // namespace ccvpe
