#include "ccvpe/context.hpp"

#include <omp.h>

#include <atomic>
#include <chrono>
#include <exception>
#include <mutex>

namespace ccvpe {

float* Scratch::floats(std::size_t n) {
  if (buffer_.size() < static_cast<int64_t>(n)) buffer_ = Tensor::uninitialized({static_cast<int64_t>(n)});
  return buffer_.data();
}

struct Context::Stats {
  std::atomic<int64_t> flops{0};
  std::atomic<bool> record_layers{false};
  mutable std::mutex mutex;
  std::map<std::string, double> seconds;
};

Context::Context(int threads) : Context(ThreadCount([threads] { return threads; })) {}

Context::Context(ThreadCount threads) : threads_(std::move(threads)), stats_(std::make_shared<Stats>()) {}

int Context::threads() const {
  const int t = threads_ ? threads_() : 1;
  return t < 1 ? 1 : t;
}

void Context::parallel_for(int64_t n, const std::function<void(int64_t, Scratch&)>& body) {
  if (n <= 0) return;
  const int64_t asked = threads();
  const int team = static_cast<int>(n < asked ? n : asked);
  while (workers_.size() < static_cast<std::size_t>(team)) workers_.push_back(std::make_unique<Scratch>());
  if (team <= 1) {
    for (int64_t i = 0; i < n; ++i) body(i, *workers_[0]);
    return;
  }
  // Each thread starts on its own contiguous share of the indices, the same
  // every call: consecutive layers split a map alike, so each core mostly
  // reads rows it wrote itself (taken one index at a time, half of every
  // tensor moved between the cores: a 16 -> 16 Winograd band on 2 threads
  // took 0.65-0.79 ms, as long as on one; 0.43-0.56 ms by shares). A thread
  // whose share is done takes what is left of the others', so one that
  // starts late (a VM's vCPU descheduled) does not hold the call up.
  struct Share {
    alignas(64) std::atomic<int64_t> next;
    int64_t end;
  };
  const std::unique_ptr<Share[]> shares(new Share[static_cast<std::size_t>(team)]);
  for (int t = 0; t < team; ++t) {
    shares[t].next = n * t / team;
    shares[t].end = n * (t + 1) / team;
  }
  std::exception_ptr error;
  std::mutex error_mutex;
  std::atomic<bool> failed{false};
#pragma omp parallel num_threads(team)
  {
    const int me = omp_get_thread_num();
    Scratch& scratch = *workers_[static_cast<std::size_t>(me)];
    for (int k = 0; k < team; ++k) {
      Share& share = shares[(me + k) % team];
      for (int64_t i; !failed.load(std::memory_order_relaxed) &&
                      (i = share.next.fetch_add(1, std::memory_order_relaxed)) < share.end;) {
        try {
          body(i, scratch);
        } catch (...) {
          std::lock_guard<std::mutex> lock(error_mutex);
          if (!error) error = std::current_exception();
          failed = true;
        }
      }
    }
  }
  if (error) std::rethrow_exception(error);
}

void Context::count_flops(int64_t n) { stats_->flops.fetch_add(n, std::memory_order_relaxed); }
int64_t Context::flops() const { return stats_->flops.load(std::memory_order_relaxed); }

void Context::add_time(const std::string& name, double seconds) {
  std::lock_guard<std::mutex> lock(stats_->mutex);
  stats_->seconds[name] += seconds;
}

std::map<std::string, double> Context::timings() const {
  std::lock_guard<std::mutex> lock(stats_->mutex);
  return stats_->seconds;
}

void Context::record_layers(bool on) { stats_->record_layers = on; }
bool Context::recording_layers() const { return stats_->record_layers.load(std::memory_order_relaxed); }

Context Context::beside(ThreadCount threads) const {
  Context c(std::move(threads));
  c.stats_ = stats_;
  return c;
}

namespace {
int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

LayerTimer::LayerTimer(Context& ctx, const char* name) : ctx_(ctx), name_(name) {
  if (ctx.recording_layers()) start_ns_ = now_ns();
}

LayerTimer::LayerTimer(Context& ctx, const char* name, const Shape& input, int64_t outputs) : ctx_(ctx), name_(name) {
  if (!ctx.recording_layers()) return;
  shape_ = std::string(name) + " " + shape_string(input) + " -> " + std::to_string(outputs);
  start_ns_ = now_ns();
}

LayerTimer::~LayerTimer() {
  if (start_ns_ < 0) return;
  const double s = static_cast<double>(now_ns() - start_ns_) * 1e-9;
  ctx_.add_time(name_, s);
  if (!shape_.empty()) ctx_.add_time(shape_, s);
}

}  // namespace ccvpe
