// Layer tests: every layer of include/ccvpe/layers.hpp against the naive NCHW
// references in tests/reference_layers.hpp, on odd shapes over a parameter grid.
//
// Tolerance (float32 library vs double reference): for one output tensor,
//   rel = max_i |got_i - want_i| / max(max_i |want_i|, 1e-6)
// must stay below kTol = 1e-5. An element "differs" when
// |got_i - want_i| > kTol * max(max|want|, 1e-6), or when got_i is NaN/Inf
// where want_i is finite. Pure data movement (pad, concat) uses tolerance 0.
// Multi-threaded results are compared against the single-thread result with
// tolerance 1e-6 on the same scale.
//
// Failure messages name the first differing element as (c,h,w) -- channel,
// row, column -- together with both values and the parameter combination.

#include <catch2/catch.hpp>

#include <mutex>

#include <condition_variable>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "ccvpe/error.hpp"
#include "ccvpe/layers.hpp"
#include "ccvpe/tensor.hpp"
#include "reference_layers.hpp"

namespace {

// layer.forward in a context of `threads` threads.
template <class Layer>
ccvpe::Tensor run(const Layer& layer, const ccvpe::Tensor& x, int threads) {
  ccvpe::Context ctx(threads);
  return layer.forward(x, ctx);
}


constexpr double kTol = 1e-5;         // float32 vs double reference
// threads = 2, 3 vs threads = 1. The library's GEMM row tiles depend on the
// thread count, so Eigen blocks K differently and results may differ in the
// last bits (up to ~8e-7 of the scale seen here); every multi-threaded result
// is also compared against the reference at kTol.
constexpr double kThreadTol = 1e-6;
constexpr double kScaleFloor = 1e-6;  // denominator floor of the relative error

// ---------------------------------------------------------------------------
// Deterministic pseudo-random numbers (64-bit LCG, top 24 bits), in [-1, 1).

class Lcg {
 public:
  explicit Lcg(uint64_t seed) : s_(seed * 0x9E3779B97F4A7C15ULL + 0x2545F4914F6CDD1DULL) { next_bits(); }
  float uniform() {  // [-1, 1), exactly representable in float
    return static_cast<float>(next_bits()) / static_cast<float>(1 << 23) - 1.0f;
  }
  float uniform(float lo, float hi) { return lo + (hi - lo) * 0.5f * (uniform() + 1.0f); }
  uint32_t next_bits() {
    s_ = s_ * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<uint32_t>(s_ >> 40);  // 24 bits
  }

 private:
  uint64_t s_;
};

std::vector<float> random_vec(std::size_t n, uint64_t seed, float scale = 1.0f) {
  Lcg g(seed);
  std::vector<float> v(n);
  for (float& e : v) e = g.uniform() * scale;
  return v;
}

// ---------------------------------------------------------------------------
// Conversions, written here (not ccvpe::to_chw/from_chw) so that the tests do
// not depend on library code beyond Tensor's storage and at().

ccvpe::Tensor make_hwc(int h, int w, int c) { return ccvpe::Tensor(ccvpe::Shape{h, w, c}); }

ref::Tensor to_ref(const ccvpe::Tensor& hwc) {
  ref::Tensor r(static_cast<int>(hwc.dim(2)), static_cast<int>(hwc.dim(0)), static_cast<int>(hwc.dim(1)));
  for (int c = 0; c < r.c; ++c)
    for (int y = 0; y < r.h; ++y)
      for (int x = 0; x < r.w; ++x) r.at(c, y, x) = hwc.at(y, x, c);
  return r;
}

ccvpe::Tensor to_hwc(const ref::Tensor& r) {
  ccvpe::Tensor t = make_hwc(r.h, r.w, r.c);
  for (int c = 0; c < r.c; ++c)
    for (int y = 0; y < r.h; ++y)
      for (int x = 0; x < r.w; ++x) t.at(y, x, c) = static_cast<float>(r.at(c, y, x));
  return t;
}

struct Input {
  ccvpe::Tensor hwc;  // what the library gets
  ref::Tensor chw;    // the same float values, as double, for the reference
};

Input random_input(int c, int h, int w, uint64_t seed, float scale = 1.0f) {
  Input in{make_hwc(h, w, c), ref::Tensor(c, h, w)};
  Lcg g(seed);
  for (int ci = 0; ci < c; ++ci)
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const float v = g.uniform() * scale;
        in.chw.at(ci, y, x) = v;
        in.hwc.at(y, x, ci) = v;
      }
  return in;
}

// ---------------------------------------------------------------------------
// Comparison helper: returns a result object (so tests can also assert that a
// comparison fails), never asserts by itself.

struct Comparison {
  bool ok = true;
  bool shape_ok = true;
  double max_abs_err = 0.0;
  double scale = 0.0;    // max(max |want|, kScaleFloor)
  double rel_err = 0.0;  // max_abs_err / scale
  int64_t differing = 0;
  int c = -1, h = -1, w = -1;  // first differing element, (c,h,w), scanned in C,H,W order
  double got = 0.0, want = 0.0;
  std::string message;
};

std::string fmt(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

// got: library output, [H, W, C] (rank 3) or [C] (rank 1, compared as C x 1 x 1).
// want: reference, [C, H, W].
Comparison compare(const ccvpe::Tensor& got, const ref::Tensor& want, const std::string& params,
                   double tol = kTol) {
  Comparison r;
  std::ostringstream msg;
  msg << params << ": ";
  int gh = 0, gw = 0, gc = 0;
  if (got.rank() == 3) {
    gh = static_cast<int>(got.dim(0));
    gw = static_cast<int>(got.dim(1));
    gc = static_cast<int>(got.dim(2));
  } else if (got.rank() == 1) {
    gh = gw = 1;
    gc = static_cast<int>(got.dim(0));
  }
  const bool rank_ok = got.rank() == 3 || (got.rank() == 1 && want.h == 1 && want.w == 1);
  if (!rank_ok || gh != want.h || gw != want.w || gc != want.c) {
    r.ok = r.shape_ok = false;
    msg << "shape mismatch: got " << ccvpe::shape_string(got.shape()) << " (H,W,C), want [" << want.h << ", "
        << want.w << ", " << want.c << "] (H,W,C)";
    r.message = msg.str();
    return r;
  }
  double maxw = 0.0;
  for (double v : want.v)
    if (std::isfinite(v)) maxw = std::max(maxw, std::fabs(v));
  r.scale = std::max(maxw, kScaleFloor);
  const double limit = tol * r.scale;
  for (int c = 0; c < want.c; ++c)
    for (int y = 0; y < want.h; ++y)
      for (int x = 0; x < want.w; ++x) {
        const double g = got.rank() == 3 ? got.at(y, x, c) : got[c];
        const double e = want.at(c, y, x);
        double err = std::fabs(g - e);
        bool bad;
        if (std::isfinite(e)) {
          bad = !std::isfinite(g) || err > limit;
          if (!std::isfinite(g)) err = INFINITY;
        } else {
          bad = !(g == e || (std::isnan(g) && std::isnan(e)));
          err = bad ? INFINITY : 0.0;
        }
        r.max_abs_err = std::max(r.max_abs_err, err);
        if (bad) {
          if (r.differing == 0) {
            r.c = c;
            r.h = y;
            r.w = x;
            r.got = g;
            r.want = e;
          }
          ++r.differing;
        }
      }
  r.rel_err = r.max_abs_err / r.scale;
  r.ok = r.differing == 0;
  if (!r.ok) {
    msg << r.differing << " of " << want.size() << " elements differ; first at (c,h,w)=(" << r.c << "," << r.h << ","
        << r.w << "): got " << fmt(r.got) << " want " << fmt(r.want) << "; max rel err " << fmt(r.rel_err)
        << " (tol " << fmt(tol) << ", scale " << fmt(r.scale) << ")";
  } else {
    msg << "ok, max rel err " << fmt(r.rel_err);
  }
  r.message = msg.str();
  return r;
}

// Library vs library (e.g. threads = 3 vs threads = 1).
Comparison compare(const ccvpe::Tensor& got, const ccvpe::Tensor& want, const std::string& params,
                   double tol = kThreadTol) {
  if (want.rank() != 3) {
    Comparison r;
    r.ok = r.shape_ok = false;
    r.message = params + ": reference tensor has rank " + std::to_string(want.rank());
    return r;
  }
  return compare(got, to_ref(want), params, tol);
}

bool bit_identical(const ccvpe::Tensor& a, const ccvpe::Tensor& b) {
  return a.shape() == b.shape() && (a.size() == 0 || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

// Per-test-case tally: reports the first few failures in full, counts all.
class Tally {
 public:
  explicit Tally(std::string name) : name_(std::move(name)) {}
  // thread_vs_single: c compares a multi-threaded result with the single-thread one.
  bool check(const Comparison& c, bool thread_vs_single = false) {
    ++checks_;
    double& m = thread_vs_single ? max_thread_rel_ : max_rel_;
    if (c.shape_ok) m = std::max(m, c.rel_err);
    if (!c.ok) {
      ++failures_;
      if (failures_ <= kMaxReported) FAIL_CHECK(c.message);
    }
    return c.ok;
  }
  void combo() { ++combos_; }
  void skip() { ++skipped_; }
  void not_bit_identical() { ++not_bitwise_; }
  void finish() const {
    if (std::getenv("CCVPE_TEST_VERBOSE"))
      std::printf("[%s] %lld combinations, %lld comparisons, %lld skipped, %lld failed, %lld thread results "
                  "not bit-identical, max rel err %.3g vs reference, %.3g threads vs 1 thread\n",
                  name_.c_str(), static_cast<long long>(combos_), static_cast<long long>(checks_),
                  static_cast<long long>(skipped_), static_cast<long long>(failures_),
                  static_cast<long long>(not_bitwise_), max_rel_, max_thread_rel_);
    INFO(name_ << ": " << failures_ << " of " << checks_ << " comparisons failed (first " << kMaxReported
               << " reported above)");
    CHECK(failures_ == 0);
    CHECK(checks_ > 0);
  }

 private:
  static constexpr int64_t kMaxReported = 8;
  std::string name_;
  int64_t combos_ = 0, checks_ = 0, skipped_ = 0, failures_ = 0, not_bitwise_ = 0;
  double max_rel_ = 0.0, max_thread_rel_ = 0.0;
};

// ---------------------------------------------------------------------------
// Parameter names and conversions.

ref::Act to_ref(ccvpe::Activation a) {
  switch (a) {
    case ccvpe::Activation::None: return ref::Act::None;
    case ccvpe::Activation::ReLU: return ref::Act::ReLU;
    case ccvpe::Activation::Swish: return ref::Act::Swish;
    case ccvpe::Activation::Sigmoid: return ref::Act::Sigmoid;
  }
  return ref::Act::None;
}

const ccvpe::Activation kActs[] = {ccvpe::Activation::None, ccvpe::Activation::ReLU, ccvpe::Activation::Swish,
                                   ccvpe::Activation::Sigmoid};

ref::Pad to_ref(const ccvpe::Padding& p) {
  ref::Pad r;
  r.top = p.top;
  r.bottom = p.bottom;
  r.left = p.left;
  r.right = p.right;
  return r;
}

ccvpe::Padding make_pad(int t, int b, int l, int r) {
  ccvpe::Padding p;
  p.top = t;
  p.bottom = b;
  p.left = l;
  p.right = r;
  return p;
}

const char* mode_name(ccvpe::PadMode m) { return m == ccvpe::PadMode::Zero ? "Zero" : "CircularW"; }

struct ConvCase {
  int h, w, cin, cout, kh, kw, stride, groups;
  ccvpe::Padding pad;
  ccvpe::PadMode mode;
  ccvpe::Activation act;
  bool bias;

  std::string name(const char* what = "conv2d") const {
    std::ostringstream s;
    s << what << " H=" << h << " W=" << w << " Cin=" << cin << " Cout=" << cout << " groups=" << groups
      << " k=" << kh << "x" << kw << " stride=" << stride << " pad(t,b,l,r)=(" << pad.top << "," << pad.bottom << ","
      << pad.left << "," << pad.right << ") mode=" << mode_name(mode) << " act=" << ref::act_name(to_ref(act))
      << " bias=" << (bias ? "yes" : "no");
    return s.str();
  }
  bool output_nonempty() const {
    return ref::conv_output_size(h, kh, stride, pad.top, pad.bottom) >= 1 &&
           ref::conv_output_size(w, kw, stride, pad.left, pad.right) >= 1;
  }
  // Circular pads wider than the map are beyond what PyTorch's circular pad
  // accepts; they get their own test case.
  bool circular_wider_than_map() const {
    return mode == ccvpe::PadMode::CircularW && (pad.left > w || pad.right > w);
  }
};

struct ConvData {
  std::vector<float> weight, bias;
};

ConvData conv_data(const ConvCase& cc, uint64_t seed) {
  const int fan_in = cc.cin / cc.groups * cc.kh * cc.kw;
  ConvData d;
  // weights scaled by 1/sqrt(fan_in) so outputs stay O(1) and activations do not saturate
  d.weight = random_vec(static_cast<std::size_t>(cc.cout) * fan_in, seed,
                        static_cast<float>(1.0 / std::sqrt(static_cast<double>(fan_in))));
  if (cc.bias) d.bias = random_vec(static_cast<std::size_t>(cc.cout), seed + 1, 0.5f);
  return d;
}

ccvpe::Conv2d build_conv(const ConvCase& cc, const ConvData& d) {
  return ccvpe::Conv2d(d.weight.data(), cc.bias ? d.bias.data() : nullptr, cc.cin, cc.cout, cc.kh, cc.kw, cc.stride,
                       cc.pad, cc.groups, cc.mode, cc.act);
}

ref::Tensor ref_conv(const ConvCase& cc, const ConvData& d, const ref::Tensor& x) {
  return ref::conv2d(x, d.weight, cc.bias ? d.bias.data() : nullptr, cc.cout, cc.kh, cc.kw, cc.stride,
                     to_ref(cc.pad), cc.groups, cc.mode == ccvpe::PadMode::CircularW, to_ref(cc.act));
}

// Runs one conv case at threads 1, 2, 3: threads 1 against the reference,
// threads 2 and 3 against threads 1.
// winograd: switch the conv to its Winograd F(4x4, 3x3) path first.
void run_conv_case(const ConvCase& cc, uint64_t seed, Tally& tally, bool winograd = false) {
  tally.combo();
  const Input in = random_input(cc.cin, cc.h, cc.w, seed);
  const ConvData d = conv_data(cc, seed + 7);
  const ref::Tensor want = ref_conv(cc, d, in.chw);
  ccvpe::Tensor got1;
  try {
    ccvpe::Conv2d conv = build_conv(cc, d);
    if (winograd) conv.use_winograd();
    got1 = run(conv, in.hwc, 1);
    if (!tally.check(compare(got1, want, cc.name() + " threads=1"))) return;
    for (int t : {2, 3}) {
      const ccvpe::Tensor gt = run(conv, in.hwc, t);
      tally.check(compare(gt, want, cc.name() + " threads=" + std::to_string(t)));
      tally.check(compare(gt, got1, cc.name() + " threads=" + std::to_string(t) + " vs threads=1"), true);
      if (!bit_identical(gt, got1)) tally.not_bit_identical();
    }
  } catch (const std::exception& e) {
    Comparison c;
    c.ok = false;
    c.message = cc.name() + ": threw " + e.what();
    tally.check(c);
  }
}

}  // namespace

// ===========================================================================
// The comparison helper itself, and proof that the tests can fail.

TEST_CASE("context: parallel_for runs every index once, on at most threads() workers, and rethrows") {
  for (int threads : {1, 2, 3, 5})
    for (int64_t n : {1, 2, 3, 7, 100}) {
      INFO("threads " << threads << ", n " << n);
      ccvpe::Context ctx(threads);
      std::vector<std::atomic<int>> runs(static_cast<std::size_t>(n));
      std::vector<const ccvpe::Scratch*> worker(static_cast<std::size_t>(n));
      ctx.parallel_for(n, [&](int64_t i, ccvpe::Scratch& s) {
        ++runs[i];
        worker[i] = &s;
      });
      for (int64_t i = 0; i < n; ++i) CHECK(runs[i] == 1);
      std::sort(worker.begin(), worker.end());
      CHECK(std::unique(worker.begin(), worker.end()) - worker.begin() <= std::min<int64_t>(n, threads));
      // The first exception is rethrown; every index runs at most once.
      std::vector<std::atomic<int>> tries(static_cast<std::size_t>(n));
      CHECK_THROWS_WITH(ctx.parallel_for(n, [&](int64_t i, ccvpe::Scratch&) {
        ++tries[i];
        if (i == n / 2) throw std::runtime_error("index " + std::to_string(i));
      }), "index " + std::to_string(n / 2));
      CHECK(tries[n / 2] == 1);
      for (int64_t i = 0; i < n; ++i) CHECK(tries[i] <= 1);
    }
}

TEST_CASE("context: a worker stalled on its first index does not hold up the rest of its share") {
  // Two threads, shares [0, 5) and [5, 10): index 0 waits (a latch, not a
  // sleep) until every other index has finished, which happens only if the
  // other thread takes 1 .. 4 from the stalled share. The wait gives up after
  // 30 s, and the order then shows the stall.
  ccvpe::Context ctx(2);
  std::atomic<int> order{0};
  std::vector<int> finished(10, -1);
  std::mutex m;
  std::condition_variable others_done;
  int done = 0;
  bool released = false;
  ctx.parallel_for(10, [&](int64_t i, ccvpe::Scratch&) {
    if (i == 0) {
      std::unique_lock<std::mutex> lock(m);
      released = others_done.wait_for(lock, std::chrono::seconds(30), [&] { return done == 9; });
    }
    finished[static_cast<std::size_t>(i)] = order++;
    if (i != 0) {
      const std::lock_guard<std::mutex> lock(m);
      ++done;
      others_done.notify_all();
    }
  });
  CHECK(released);
  for (int i = 1; i < 10; ++i) {
    INFO("index " << i << " finished " << finished[i] << "th, index 0 " << finished[0] << "th");
    CHECK(finished[i] < finished[0]);
  }
}

TEST_CASE("layers: comparison helper names the first differing (c,h,w) index") {
  const Input in = random_input(3, 4, 5, 11);
  ref::Tensor want = in.chw;
  REQUIRE(compare(in.hwc, want, "identical").ok);

  ccvpe::Tensor got = in.hwc;
  got.at(2, 4, 1) += 0.01f;  // (h=2, w=4, c=1)
  got.at(3, 0, 2) += 0.01f;  // (h=3, w=0, c=2): later in C,H,W order
  const Comparison c = compare(got, want, "perturbed");
  CHECK_FALSE(c.ok);
  CHECK(c.differing == 2);
  CHECK(c.c == 1);
  CHECK(c.h == 2);
  CHECK(c.w == 4);
  CHECK(c.got == Approx(want.at(1, 2, 4) + 0.01).epsilon(1e-6));
  CHECK(c.want == want.at(1, 2, 4));
  CHECK(c.message.find("(c,h,w)=(1,2,4)") != std::string::npos);
  CHECK(c.message.find("perturbed") != std::string::npos);

  // A relative error just under the tolerance passes, just over fails.
  ccvpe::Tensor near = in.hwc;
  double maxw = 0;
  for (double v : want.v) maxw = std::max(maxw, std::fabs(v));
  ref::Tensor shifted = want;
  shifted.at(0, 0, 0) += 0.5 * kTol * maxw;
  CHECK(compare(near, shifted, "half tol").ok);
  shifted.at(0, 0, 0) += 2.0 * kTol * maxw;
  CHECK_FALSE(compare(near, shifted, "2.5 tol").ok);

  // NaN in the library output is always a difference.
  ccvpe::Tensor nan = in.hwc;
  nan.at(1, 1, 0) = std::numeric_limits<float>::quiet_NaN();
  const Comparison cn = compare(nan, want, "nan");
  CHECK_FALSE(cn.ok);
  CHECK((cn.c == 0 && cn.h == 1 && cn.w == 1));

  // Shape mismatches are reported, not indexed out of bounds.
  const Comparison cs = compare(make_hwc(4, 5, 2), want, "shape");
  CHECK_FALSE(cs.ok);
  CHECK_FALSE(cs.shape_ok);
}

TEST_CASE("layers: a deliberately perturbed conv weight is detected") {
  ConvCase cc{9, 11, 4, 5, 3, 3, 1, 1, make_pad(1, 1, 1, 1), ccvpe::PadMode::Zero, ccvpe::Activation::None, true};
  const Input in = random_input(cc.cin, cc.h, cc.w, 21);
  ConvData d = conv_data(cc, 22);
  const ccvpe::Tensor got = run(build_conv(cc, d), in.hwc, 1);
  REQUIRE(compare(got, ref_conv(cc, d, in.chw), cc.name()).ok);

  // Reference with weight [o=2, ci=1, ky=0, kx=2] moved by 1e-3: the library
  // output must now be reported as different, in output channel 2 only.
  ConvData bad = d;
  bad.weight[((2 * 4 + 1) * 3 + 0) * 3 + 2] += 1e-3f;
  const Comparison c = compare(got, ref_conv(cc, bad, in.chw), cc.name() + " perturbed reference");
  CHECK_FALSE(c.ok);
  CHECK(c.c == 2);
  // ky=0 with top pad 1 means output row 0 reads the zero pad row for this tap.
  CHECK(c.h == 1);
  CHECK(c.differing > 0);
  CHECK(c.differing <= cc.h * cc.w);
  CHECK(c.message.find("(c,h,w)=(2,") != std::string::npos);

  // Same for a perturbed bias.
  ConvData badb = d;
  badb.bias[4] += 1e-3f;
  const Comparison cb = compare(got, ref_conv(cc, badb, in.chw), cc.name() + " perturbed bias");
  CHECK_FALSE(cb.ok);
  CHECK((cb.c == 4 && cb.h == 0 && cb.w == 0));
  CHECK(cb.differing == cc.h * cc.w);
}

// ===========================================================================
// Padding rule and output size (docs/reference.md section 2).

TEST_CASE("layers: static_same_padding follows the 224-image static same rule") {
  for (int s : {1, 2})
    for (int k = 1; k <= 7; ++k) {
      const ref::Pad want = ref::static_same_padding(k, s);
      const ccvpe::Padding got = ccvpe::static_same_padding(k, s);
      INFO("kernel=" << k << " stride=" << s << " want (t,b,l,r)=(" << want.top << "," << want.bottom << ","
                     << want.left << "," << want.right << ") got (" << got.top << "," << got.bottom << ","
                     << got.left << "," << got.right << ")");
      CHECK(got.top == want.top);
      CHECK(got.bottom == want.bottom);
      CHECK(got.left == want.left);
      CHECK(got.right == want.right);
    }
  // The worked values of docs/reference.md section 2.
  CHECK(ccvpe::static_same_padding(3, 1).top == 1);
  CHECK(ccvpe::static_same_padding(3, 1).bottom == 1);
  CHECK(ccvpe::static_same_padding(5, 1).left == 2);
  CHECK(ccvpe::static_same_padding(5, 1).right == 2);
  CHECK(ccvpe::static_same_padding(3, 2).top == 0);
  CHECK(ccvpe::static_same_padding(3, 2).bottom == 1);
  CHECK(ccvpe::static_same_padding(5, 2).left == 1);
  CHECK(ccvpe::static_same_padding(5, 2).right == 2);
}

TEST_CASE("layers: conv_output_size is floor((n + pad_total - k) / stride) + 1") {
  int combos = 0;
  for (int n = 1; n <= 40; ++n)
    for (int k = 1; k <= 5; ++k)
      for (int s = 1; s <= 2; ++s)
        for (int pb = 0; pb <= 3; ++pb)
          for (int pa = 0; pa <= 3; ++pa) {
            if (n + pb + pa < k) continue;  // no output at all
            ++combos;
            const int64_t want = ref::conv_output_size(n, k, s, pb, pa);
            const int64_t got = ccvpe::conv_output_size(n, k, s, pb, pa);
            if (got != want) {
              FAIL_CHECK("conv_output_size(n=" << n << ", k=" << k << ", s=" << s << ", pads " << pb << "," << pa
                                               << "): got " << got << " want " << want);
            }
          }
  CHECK(combos > 0);
  // The Oxford chain of docs/reference.md section 2: 154 x 231 -> 77x115, 38x57, 19x28, 9x14, 4x7 (stride-2 convs, k 3 or 5).
  int64_t h = 154, w = 231;
  const int ks[] = {3, 3, 5, 3, 5};
  const int64_t eh[] = {77, 38, 19, 9, 4}, ew[] = {115, 57, 28, 14, 7};
  for (int i = 0; i < 5; ++i) {
    const ccvpe::Padding p = ccvpe::static_same_padding(ks[i], 2);
    h = ccvpe::conv_output_size(h, ks[i], 2, p.top, p.bottom);
    w = ccvpe::conv_output_size(w, ks[i], 2, p.left, p.right);
    CHECK(h == eh[i]);
    CHECK(w == ew[i]);
  }
}

// ===========================================================================
// Convolution.

TEST_CASE("layers: conv2d matches the NCHW reference across the parameter grid") {
  Tally tally("conv2d grid");
  const int sizes[][2] = {{1, 1}, {15, 7}, {7, 15}, {17, 33}, {33, 9}};
  const int kernels[][2] = {{1, 1}, {3, 3}, {5, 5}, {2, 3}};
  // (Cin, Cout, groups): dense, grouped, and depthwise (groups == Cin == Cout).
  const int channels[][3] = {
      {1, 1, 1},                                                              // also depthwise
      {1, 3, 1},   {3, 1, 1},   {3, 5, 1},   {5, 16, 1}, {16, 17, 1}, {17, 33, 1}, {33, 5, 1},  // dense
      {16, 16, 2}, {33, 33, 3}, {3, 33, 3},  {33, 3, 3}, {16, 16, 4},                          // grouped
      {3, 3, 3},   {5, 5, 5},   {16, 16, 16}, {17, 17, 17}, {33, 33, 33},                        // depthwise
  };
  // Hand-picked asymmetric paddings (t, b, l, r), including pads > 1.
  const int asym[][4] = {{1, 0, 0, 2}, {0, 2, 3, 1}, {2, 1, 1, 0}, {3, 3, 0, 0}, {0, 0, 2, 2}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (const auto& k : kernels)
      for (int stride : {1, 2})
        for (const auto& ch : channels)
          for (int padv = 0; padv < 2; ++padv)
            for (ccvpe::PadMode mode : {ccvpe::PadMode::Zero, ccvpe::PadMode::CircularW}) {
              ++idx;
              ConvCase cc{};
              cc.h = hw[0];
              cc.w = hw[1];
              cc.cin = ch[0];
              cc.cout = ch[1];
              cc.groups = ch[2];
              cc.kh = k[0];
              cc.kw = k[1];
              cc.stride = stride;
              if (padv == 0) {
                const ccvpe::Padding ph = ccvpe::static_same_padding(cc.kh, stride);
                const ccvpe::Padding pw = ccvpe::static_same_padding(cc.kw, stride);
                cc.pad = make_pad(ph.top, ph.bottom, pw.left, pw.right);
              } else {
                const auto& a = asym[idx % 5];
                cc.pad = make_pad(a[0], a[1], a[2], a[3]);
              }
              cc.mode = mode;
              cc.act = kActs[idx % 4];
              cc.bias = idx % 3 != 0;
              if (!cc.output_nonempty() || cc.circular_wider_than_map()) {
                tally.skip();
                continue;
              }
              run_conv_case(cc, 1000 + static_cast<uint64_t>(idx), tally);
            }
  tally.finish();
}

TEST_CASE("layers: conv2d with every activation on one shape per path") {
  // Each activation on each kernel path (GEMM 1x1, im2col, depthwise), both modes.
  Tally tally("conv2d activations");
  int idx = 0;
  for (ccvpe::Activation act : kActs)
    for (ccvpe::PadMode mode : {ccvpe::PadMode::Zero, ccvpe::PadMode::CircularW})
      for (int path = 0; path < 3; ++path) {
        ++idx;
        ConvCase cc{};
        cc.h = 13;
        cc.w = 10;
        cc.stride = 1 + (idx % 2);
        cc.mode = mode;
        cc.act = act;
        cc.bias = true;
        if (path == 0) {  // 1x1
          cc.cin = 17, cc.cout = 9, cc.kh = cc.kw = 1, cc.groups = 1, cc.stride = 1;
          cc.pad = make_pad(0, 0, 0, 0);
        } else if (path == 1) {  // dense 3x3
          cc.cin = 6, cc.cout = 11, cc.kh = cc.kw = 3, cc.groups = 1;
          cc.pad = ccvpe::static_same_padding(3, cc.stride);
        } else {  // depthwise 5x5
          cc.cin = cc.cout = cc.groups = 12, cc.kh = cc.kw = 5;
          cc.pad = ccvpe::static_same_padding(5, cc.stride);
        }
        run_conv_case(cc, 5000 + static_cast<uint64_t>(idx), tally);
      }
  tally.finish();
}

TEST_CASE("layers: forward_expanded (1x1 then depthwise by bands) equals the two convs, bit for bit, and the reference") {
  // An MBConv block's expand 1x1 + depthwise conv, with bands of 1, 2, 3 and
  // 5 output rows (each band recomputing the expanded rows it shares with the
  // next) and the automatic split, at 1 and 2 threads.
  Tally tally("conv2d forward_expanded");
  struct E {
    int h, w, cin, c, k, stride;
  };
  const E cases[] = {
      {15, 7, 5, 12, 3, 1},  {17, 33, 9, 24, 5, 2}, {16, 16, 8, 16, 3, 2},
      {9, 20, 3, 17, 5, 1},  {1, 9, 4, 8, 3, 1},    {2, 3, 6, 33, 5, 2},
  };
  int idx = 0;
  for (const E& e : cases)
    for (ccvpe::PadMode mode : {ccvpe::PadMode::Zero, ccvpe::PadMode::CircularW}) {
      ++idx;
      tally.combo();
      ConvCase ex{};
      ex.h = e.h, ex.w = e.w, ex.cin = e.cin, ex.cout = e.c, ex.kh = ex.kw = 1, ex.stride = 1, ex.groups = 1;
      ex.pad = make_pad(0, 0, 0, 0);
      ex.mode = mode;
      ex.act = ccvpe::Activation::Swish;
      ex.bias = true;
      ConvCase dw{};
      dw.h = e.h, dw.w = e.w, dw.cin = dw.cout = dw.groups = e.c, dw.kh = dw.kw = e.k, dw.stride = e.stride;
      dw.pad = ccvpe::static_same_padding(e.k, e.stride);
      dw.mode = mode;
      dw.act = kActs[idx % 4];
      dw.bias = idx % 3 != 0;
      const Input in = random_input(e.cin, e.h, e.w, 13000 + idx);
      const ConvData dx = conv_data(ex, 13100 + idx), dd = conv_data(dw, 13200 + idx);
      const ref::Tensor want = ref_conv(dw, dd, ref_conv(ex, dx, in.chw));
      const ccvpe::Conv2d expand = build_conv(ex, dx), depthwise = build_conv(dw, dd);
      ccvpe::Context one(1);
      const ccvpe::Tensor two_calls = depthwise.forward(expand.forward(in.hwc, one), one);
      for (int64_t rows : {0, 1, 2, 3, 5})
        for (int threads : {1, 2}) {
          const std::string name =
              dw.name("expand 1x1 -> depthwise") + " Cin'=" + std::to_string(e.cin) + " rows/band=" +
              std::to_string(rows) + " threads=" + std::to_string(threads);
          ccvpe::Context ctx(threads);
          const ccvpe::Tensor got = depthwise.forward_expanded(expand, in.hwc, ctx, rows);
          tally.check(compare(got, want, name));
          if (!bit_identical(got, two_calls)) {
            Comparison c = compare(got, two_calls, name + " vs the two calls");
            c.ok = false;
            c.message += " (not bit-identical)";
            tally.check(c);
          }
        }
    }
  tally.finish();
  // Only a depthwise conv after a 1x1, stride-1 conv to its channels.
  const ccvpe::Conv2d one_by_one(std::vector<float>(8 * 4, 0.1f).data(), nullptr, 4, 8, 1, 1, 1, make_pad(0, 0, 0, 0));
  const ccvpe::Conv2d dw8(std::vector<float>(8 * 9, 0.1f).data(), nullptr, 8, 8, 3, 3, 1, make_pad(1, 1, 1, 1), 8);
  const ccvpe::Conv2d dw6(std::vector<float>(6 * 9, 0.1f).data(), nullptr, 6, 6, 3, 3, 1, make_pad(1, 1, 1, 1), 6);
  ccvpe::Context ctx(1);
  const ccvpe::Tensor x = random_input(4, 5, 5, 1).hwc;
  CHECK(dw8.forward_expanded(one_by_one, x, ctx).shape() == ccvpe::Shape{5, 5, 8});
  CHECK_THROWS_WITH(dw6.forward_expanded(one_by_one, x, ctx), Catch::Contains("4 -> 8 (1x1) before 6 -> 6"));
  CHECK_THROWS_WITH(one_by_one.forward_expanded(one_by_one, x, ctx), Catch::Contains("needs a depthwise conv"));
  CHECK_THROWS_WITH(dw8.forward_expanded(dw8, x, ctx), Catch::Contains("8 -> 8 (3x3)"));
  CHECK_THROWS_WITH(dw8.forward_expanded(one_by_one, random_input(3, 5, 5, 1).hwc, ctx), Catch::Contains("forward_expanded"));
}

TEST_CASE("layers: 1x1 conv (GEMM path) on many channel counts") {
  Tally tally("conv2d 1x1");
  const int sizes[][2] = {{1, 1}, {15, 7}, {7, 15}, {17, 33}, {33, 9}, {16, 16}};
  const int channels[][2] = {{1, 1},  {1, 33}, {33, 1},   {3, 5},    {16, 17},   {17, 16},
                             {33, 33}, {96, 24}, {40, 240}, {320, 64}, {1280, 16}, {5, 1280}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (const auto& ch : channels) {
      ++idx;
      ConvCase cc{};
      cc.h = hw[0];
      cc.w = hw[1];
      cc.cin = ch[0];
      cc.cout = ch[1];
      cc.kh = cc.kw = 1;
      cc.stride = 1;
      cc.groups = 1;
      cc.pad = make_pad(0, 0, 0, 0);
      cc.mode = idx % 2 ? ccvpe::PadMode::Zero : ccvpe::PadMode::CircularW;
      cc.act = kActs[idx % 4];
      cc.bias = idx % 3 != 0;
      run_conv_case(cc, 7000 + static_cast<uint64_t>(idx), tally);
    }
  // 1x1 convs that are not the plain GEMM: stride 2, and padded.
  for (int stride : {1, 2})
    for (int p = 0; p < 3; ++p)
      for (ccvpe::PadMode mode : {ccvpe::PadMode::Zero, ccvpe::PadMode::CircularW}) {
        ++idx;
        if (stride == 1 && p == 0) continue;
        ConvCase cc{};
        cc.h = 15, cc.w = 7, cc.cin = 16, cc.cout = 5, cc.kh = cc.kw = 1, cc.stride = stride, cc.groups = 1;
        cc.pad = p == 0 ? make_pad(0, 0, 0, 0) : p == 1 ? make_pad(1, 1, 1, 1) : make_pad(0, 2, 3, 1);
        cc.mode = mode;
        cc.act = kActs[idx % 4];
        cc.bias = true;
        run_conv_case(cc, 7000 + static_cast<uint64_t>(idx), tally);
      }
  tally.finish();
}

TEST_CASE("layers: conv2d on larger maps (row tiling, thread splits)") {
  Tally tally("conv2d larger maps");
  struct L {
    int h, w, cin, cout, k, stride, groups;
  };
  const L cases[] = {
      {64, 64, 8, 8, 3, 1, 1},   {97, 31, 5, 7, 3, 2, 1},    {65, 70, 3, 32, 3, 2, 1},  // stem-like
      {40, 40, 24, 24, 5, 1, 24}, {41, 39, 24, 24, 5, 2, 24}, {130, 9, 16, 16, 3, 1, 16},
      {80, 48, 16, 4, 1, 1, 1},  {33, 65, 12, 10, 3, 1, 2},
  };
  int idx = 0;
  for (const L& l : cases)
    for (ccvpe::PadMode mode : {ccvpe::PadMode::Zero, ccvpe::PadMode::CircularW}) {
      ++idx;
      ConvCase cc{};
      cc.h = l.h, cc.w = l.w, cc.cin = l.cin, cc.cout = l.cout, cc.kh = cc.kw = l.k, cc.stride = l.stride;
      cc.groups = l.groups;
      cc.pad = ccvpe::static_same_padding(l.k, l.stride);
      cc.mode = mode;
      cc.act = kActs[idx % 4];
      cc.bias = idx % 2 == 0;
      run_conv_case(cc, 9000 + static_cast<uint64_t>(idx), tally);
    }
  tally.finish();
}

TEST_CASE("layers: conv2d circular padding wider than the map wraps modulo W") {
  // Not reachable with the published models (the smallest circular map is
  // 10 x 20 with pads <= 2) and beyond PyTorch's circular pad (pad <= size);
  // a library that rejects these with ccvpe::Error is accepted, one that
  // computes them must wrap modulo W like repeated circular padding.
  Tally tally("conv2d circular wide pads");
  int idx = 0, computed = 0, rejected = 0;
  for (int w : {1, 2, 3})
    for (int k : {3, 5})
      for (int stride : {1, 2})
        for (const auto& pp : {std::pair<int, int>{2, 2}, std::pair<int, int>{4, 1}, std::pair<int, int>{0, 3}}) {
          ++idx;
          ConvCase cc{};
          cc.h = 5, cc.w = w, cc.cin = 3, cc.cout = 4, cc.kh = cc.kw = k, cc.stride = stride, cc.groups = 1;
          if (idx % 2) cc.cin = cc.cout = cc.groups = 4;  // depthwise too
          cc.pad = make_pad(k / 2, k / 2, pp.first, pp.second);
          cc.mode = ccvpe::PadMode::CircularW;
          cc.act = ccvpe::Activation::None;
          cc.bias = true;
          if (!cc.output_nonempty() || !cc.circular_wider_than_map()) {
            tally.skip();
            continue;
          }
          tally.combo();
          const Input in = random_input(cc.cin, cc.h, cc.w, 9500 + idx);
          const ConvData d = conv_data(cc, 9600 + idx);
          try {
            const ccvpe::Tensor got = run(build_conv(cc, d), in.hwc, 1);
            tally.check(compare(got, ref_conv(cc, d, in.chw), cc.name()));
            ++computed;
          } catch (const ccvpe::Error&) {
            tally.skip();  // rejected: accepted behaviour for a shape, but not for all of them
            ++rejected;
          }
        }
  // The grid must reach the library's wide-pad path: a test where every
  // shape was skipped or refused would compare nothing.
  INFO(computed << " shapes computed, " << rejected << " refused");
  CHECK(computed > 0);
  if (std::getenv("CCVPE_TEST_VERBOSE")) tally.finish();
}

TEST_CASE("layers: conv2d fold_batchnorm equals reference conv then reference BN") {
  Tally tally("conv2d fold_batchnorm");
  struct F {
    int h, w, cin, cout, k, stride, groups;
  };
  const F cases[] = {
      {15, 7, 3, 32, 3, 2, 1},    // stem
      {17, 33, 16, 17, 1, 1, 1},  // expand / project (GEMM)
      {7, 15, 33, 33, 3, 1, 33},  // depthwise 3x3
      {33, 9, 17, 17, 5, 2, 17},  // depthwise 5x5 stride 2
      {1, 1, 5, 16, 1, 1, 1},     // 1x1 map
      {15, 7, 16, 16, 3, 1, 4},   // grouped
  };
  int idx = 0;
  for (const F& f : cases)
    for (bool bias : {false, true})
      for (int act_way = 0; act_way < 2; ++act_way)
        for (ccvpe::PadMode mode : {ccvpe::PadMode::Zero, ccvpe::PadMode::CircularW}) {
          ++idx;
          tally.combo();
          ConvCase cc{};
          cc.h = f.h, cc.w = f.w, cc.cin = f.cin, cc.cout = f.cout, cc.kh = cc.kw = f.k, cc.stride = f.stride;
          cc.groups = f.groups;
          cc.pad = ccvpe::static_same_padding(f.k, f.stride);
          cc.mode = mode;
          cc.bias = bias;
          const ccvpe::Activation act = kActs[idx % 4];
          const Input in = random_input(cc.cin, cc.h, cc.w, 11000 + idx);
          const ConvData d = conv_data(cc, 11100 + idx);
          ccvpe::BatchNorm bn;
          Lcg g(11200 + idx);
          for (int c = 0; c < cc.cout; ++c) {
            bn.gamma.push_back(g.uniform(-1.5f, 1.5f));
            bn.beta.push_back(g.uniform(-1.0f, 1.0f));
            bn.mean.push_back(g.uniform(-1.0f, 1.0f));
            bn.var.push_back(g.uniform(0.01f, 2.0f));
          }
          bn.eps = idx % 3 == 0 ? 1e-5f : 1e-3f;
          // Reference: conv without activation -> BN -> activation.
          ConvCase plain = cc;
          plain.act = ccvpe::Activation::None;
          const ref::Tensor want = ref::activation(
              ref::batchnorm(ref_conv(plain, d, in.chw), bn.gamma, bn.beta, bn.mean, bn.var, bn.eps), to_ref(act));
          std::ostringstream name;
          cc.act = act;
          name << cc.name("conv2d+fold_batchnorm") << " eps=" << bn.eps
               << (act_way == 0 ? " (activation given to the constructor, then fold)"
                                : " (fold, then set_activation)");
          try {
            ConvCase built = cc;
            if (act_way == 1) built.act = ccvpe::Activation::None;
            ccvpe::Conv2d conv = build_conv(built, d);
            conv.fold_batchnorm(bn);
            if (act_way == 1) conv.set_activation(act);
            const ccvpe::Tensor got = run(conv, in.hwc, 1);
            if (tally.check(compare(got, want, name.str() + " threads=1"))) {
              const ccvpe::Tensor got3 = run(conv, in.hwc, 3);
              tally.check(compare(got3, got, name.str() + " threads=3 vs threads=1"), true);
            }
          } catch (const std::exception& e) {
            Comparison c;
            c.ok = false;
            c.message = name.str() + ": threw " + e.what();
            tally.check(c);
          }
        }
  // Folding twice composes: bn2(bn1(conv(x))).
  {
    ConvCase cc{9, 8, 4, 6, 3, 3, 1, 1, make_pad(1, 1, 1, 1), ccvpe::PadMode::Zero, ccvpe::Activation::Swish, true};
    const Input in = random_input(cc.cin, cc.h, cc.w, 11900);
    const ConvData d = conv_data(cc, 11901);
    ccvpe::BatchNorm b1, b2;
    Lcg g(11902);
    for (ccvpe::BatchNorm* b : {&b1, &b2})
      for (int c = 0; c < cc.cout; ++c) {
        b->gamma.push_back(g.uniform(0.5f, 1.5f));
        b->beta.push_back(g.uniform());
        b->mean.push_back(g.uniform());
        b->var.push_back(g.uniform(0.1f, 1.0f));
      }
    ConvCase plain = cc;
    plain.act = ccvpe::Activation::None;
    const ref::Tensor want = ref::activation(
        ref::batchnorm(ref::batchnorm(ref_conv(plain, d, in.chw), b1.gamma, b1.beta, b1.mean, b1.var, b1.eps),
                       b2.gamma, b2.beta, b2.mean, b2.var, b2.eps),
        ref::Act::Swish);
    ccvpe::Conv2d conv = build_conv(cc, d);
    conv.fold_batchnorm(b1);
    conv.fold_batchnorm(b2);
    tally.combo();
    tally.check(compare(run(conv, in.hwc, 1), want, cc.name() + " fold_batchnorm twice"));
  }
  tally.finish();
}

TEST_CASE("layers: Conv2d accessors report the construction parameters") {
  const std::vector<float> w(static_cast<std::size_t>(6) * 2 * 2 * 3, 0.1f);
  const ccvpe::Conv2d conv(w.data(), nullptr, 4, 6, 2, 3, 2, make_pad(1, 0, 2, 1), 2, ccvpe::PadMode::CircularW,
                           ccvpe::Activation::ReLU);
  CHECK(conv.cin() == 4);
  CHECK(conv.cout() == 6);
  CHECK(conv.kernel_h() == 2);
  CHECK(conv.kernel_w() == 3);
  CHECK(conv.stride() == 2);
  CHECK(conv.padding().top == 1);
  CHECK(conv.padding().bottom == 0);
  CHECK(conv.padding().left == 2);
  CHECK(conv.padding().right == 1);
}

// ===========================================================================
// Transposed convolution, Linear, squeeze-excitation.

TEST_CASE("layers: ConvTranspose2x2 matches the reference on odd sizes") {
  Tally tally("conv_transpose2x2");
  // 5 x 64 and 4 x 70: rows of >= 64 pixels, whose products go straight
  // into the output where each (dy, dx) part starts a packed panel (Cout 16
  // without a skip, 32 beside one).
  const int sizes[][2] = {{1, 1}, {15, 7}, {7, 15}, {17, 33}, {33, 9}, {5, 64}, {4, 70}};
  // 200 and 300 outputs: 4 x Cout > 512, so maps under 256 pixels split the
  // product's columns into blocks whose edges fall inside a (dy, dx) group.
  const int channels[][2] = {{1, 1}, {3, 5}, {5, 3}, {16, 17}, {33, 16}, {17, 1}, {1, 33}, {65, 32}, {20, 200}, {9, 300}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (const auto& ch : channels) {
      ++idx;
      tally.combo();
      const int h = hw[0], w = hw[1], cin = ch[0], cout = ch[1];
      std::ostringstream name;
      name << "conv_transpose2x2 H=" << h << " W=" << w << " Cin=" << cin << " Cout=" << cout;
      const Input in = random_input(cin, h, w, 13000 + idx);
      const std::vector<float> wt = random_vec(static_cast<std::size_t>(cin) * cout * 4, 13100 + idx,
                                               static_cast<float>(1.0 / std::sqrt(static_cast<double>(cin))));
      const std::vector<float> b = random_vec(static_cast<std::size_t>(cout), 13200 + idx, 0.5f);
      const ref::Tensor want = ref::conv_transpose2x2(in.chw, wt, b.data(), cout);
      try {
        const ccvpe::ConvTranspose2x2 up(wt.data(), b.data(), cin, cout);
        CHECK(up.cin() == cin);
        CHECK(up.cout() == cout);
        const ccvpe::Tensor got = run(up, in.hwc, 1);
        if (tally.check(compare(got, want, name.str() + " threads=1")))
          for (int t : {2, 3}) {
            const ccvpe::Tensor gt = run(up, in.hwc, t);
            tally.check(compare(gt, want, name.str() + " threads=" + std::to_string(t)));
            tally.check(compare(gt, got, name.str() + " threads=" + std::to_string(t) + " vs threads=1"), true);
            if (!bit_identical(gt, got)) tally.not_bit_identical();
          }
        // Beside a skip of 1, 7 or 40 channels (vectors and a tail): cat(up(x), skip), written in place.
        for (int cs : {1, 7, 40}) {
          const Input skip = random_input(cs, 2 * h, 2 * w, 13300 + idx + cs);
          const ref::Tensor want_cat = ref::concat_channels({&want, &skip.chw});
          for (int t : {1, 2}) {
            ccvpe::Context ctx(t);
            tally.check(compare(up.forward(in.hwc, skip.hwc, ctx), want_cat,
                                name.str() + " beside a skip of " + std::to_string(cs) + ", threads=" + std::to_string(t)));
          }
          // Input rows [r0, r1): output rows [2 r0, 2 r1) of the whole, bit for bit, with and without the skip.
          ccvpe::Context ctx(2);
          const ccvpe::Tensor whole = up.forward(in.hwc, ctx), whole_cat = up.forward(in.hwc, skip.hwc, ctx);
          for (const auto& [r0, r1] : {std::pair{0, h}, std::pair{h / 3, h - h / 3}, std::pair{h - 1, h}}) {
            if (r1 <= r0) continue;
            for (const ccvpe::Tensor* full : {&whole, &whole_cat}) {
              const bool cat = full == &whole_cat;
              const ccvpe::Tensor got = up.forward_rows(in.hwc, r0, r1, cat ? &skip.hwc : nullptr, ctx);
              ccvpe::Tensor want_rows = ccvpe::Tensor::uninitialized({2 * (r1 - r0), 2 * w, full->dim(2)});
              std::copy_n(full->data() + 2 * r0 * want_rows.dim(1) * want_rows.dim(2), want_rows.size(), want_rows.data());
              Comparison c = compare(got, want_rows, name.str() + " input rows [" + std::to_string(r0) + ", " +
                                                         std::to_string(r1) + ")" + (cat ? " beside a skip" : ""));
              if (!bit_identical(got, want_rows)) c.ok = false, c.message += " (not bit-identical)";
              tally.check(c);
            }
          }
        }
      } catch (const std::exception& e) {
        Comparison c;
        c.ok = false;
        c.message = name.str() + ": threw " + e.what();
        tally.check(c);
      }
    }
  tally.finish();
  const ccvpe::ConvTranspose2x2 up(random_vec(12, 13400).data(), nullptr, 3, 1);
  ccvpe::Context ctx(1);
  CHECK_NOTHROW(up.forward(make_hwc(4, 5, 3), make_hwc(8, 10, 2), ctx));
  CHECK_THROWS_AS(up.forward(make_hwc(4, 5, 3), make_hwc(8, 9, 2), ctx), ccvpe::Error);  // skip not [2H, 2W, S]
  CHECK(up.forward_rows(make_hwc(4, 5, 3), 1, 3, nullptr, ctx).shape() == ccvpe::Shape{4, 10, 1});
  CHECK_THROWS_WITH(up.forward_rows(make_hwc(4, 5, 3), 3, 3, nullptr, ctx), Catch::Contains("rows [3, 3) of input [4, 5, 3]"));
  CHECK_THROWS_WITH(up.forward_rows(make_hwc(4, 5, 3), 2, 5, nullptr, ctx), Catch::Contains("rows [2, 5)"));
  CHECK_THROWS_WITH(up.forward_rows(make_hwc(4, 5, 3), -1, 2, nullptr, ctx), Catch::Contains("rows [-1, 2)"));
}

TEST_CASE("layers: Linear forward and apply match the reference") {
  Tally tally("linear");
  const int dims[][2] = {{1, 1}, {1, 5}, {3, 17}, {16, 33}, {33, 16}, {17, 1}, {1280, 7}, {5120, 64}};
  int idx = 0;
  for (const auto& d : dims)
    for (bool has_bias : {true, false}) {
      ++idx;
      tally.combo();
      const int in = d[0], out = d[1];
      std::ostringstream name;
      name << "linear in=" << in << " out=" << out << " bias=" << (has_bias ? "yes" : "no");
      const std::vector<float> x = random_vec(static_cast<std::size_t>(in), 14000 + idx);
      const std::vector<float> wt = random_vec(static_cast<std::size_t>(in) * out, 14100 + idx,
                                               static_cast<float>(1.0 / std::sqrt(static_cast<double>(in))));
      const std::vector<float> b = random_vec(static_cast<std::size_t>(out), 14200 + idx, 0.5f);
      const std::vector<double> xd(x.begin(), x.end());
      const std::vector<double> yd = ref::linear(xd, wt, has_bias ? b.data() : nullptr, in, out);
      ref::Tensor want(out, 1, 1);
      want.v = yd;
      try {
        const ccvpe::Linear lin(wt.data(), has_bias ? b.data() : nullptr, in, out);
        CHECK(lin.in() == in);
        CHECK(lin.out() == out);
        // rank-1 input
        ccvpe::Tensor x1(ccvpe::Shape{in});
        std::copy(x.begin(), x.end(), x1.data());
        const ccvpe::Tensor y1 = run(lin, x1, 1);
        CHECK(y1.rank() == 1);
        tally.check(compare(y1, want, name.str() + " forward([in])"));
        // any shape whose size is `in`: [1, in, 1]
        ccvpe::Tensor x3(ccvpe::Shape{1, in, 1});
        std::copy(x.begin(), x.end(), x3.data());
        const ccvpe::Tensor y3 = run(lin, x3, 1);
        CHECK(y3.rank() == 1);
        tally.check(compare(y3, want, name.str() + " forward([1, in, 1])"));
        // raw pointers
        ccvpe::Tensor ya(ccvpe::Shape{out});
        { ccvpe::Context c; lin.apply(x.data(), ya.data(), c); }
        tally.check(compare(ya, want, name.str() + " apply"));
      } catch (const std::exception& e) {
        Comparison c;
        c.ok = false;
        c.message = name.str() + ": threw " + e.what();
        tally.check(c);
      }
    }
  tally.finish();
}

TEST_CASE("layers: SqueezeExcite matches mean -> reduce -> swish -> expand -> sigmoid -> scale") {
  Tally tally("squeeze_excite");
  const int sizes[][2] = {{1, 1}, {15, 7}, {7, 15}, {17, 33}, {33, 9}};
  // (C, Cs): Cs = max(1, int(in * 0.25)) in the model, e.g. 16 -> 4 with C = 16, 96 -> 4 with in = 16.
  const int channels[][2] = {{1, 1}, {3, 1}, {16, 4}, {17, 4}, {33, 8}, {96, 4}, {5, 5}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (const auto& ch : channels) {
      ++idx;
      tally.combo();
      const int h = hw[0], w = hw[1], c = ch[0], cs = ch[1];
      std::ostringstream name;
      name << "squeeze_excite H=" << h << " W=" << w << " C=" << c << " Cs=" << cs;
      const Input in = random_input(c, h, w, 15000 + idx, 2.0f);
      const std::vector<float> rw = random_vec(static_cast<std::size_t>(cs) * c, 15100 + idx, 2.0f);
      const std::vector<float> rb = random_vec(static_cast<std::size_t>(cs), 15200 + idx);
      const std::vector<float> ew = random_vec(static_cast<std::size_t>(c) * cs, 15300 + idx, 2.0f);
      const std::vector<float> eb = random_vec(static_cast<std::size_t>(c), 15400 + idx);
      const ref::Tensor want = ref::squeeze_excite(in.chw, rw, rb, ew, eb, cs);
      try {
        const ccvpe::SqueezeExcite se(rw.data(), rb.data(), ew.data(), eb.data(), c, cs);
        ccvpe::Tensor got = in.hwc;
        { ccvpe::Context c; se.apply(got, c); }
        tally.check(compare(got, want, name.str()));
      } catch (const std::exception& e) {
        Comparison cmp;
        cmp.ok = false;
        cmp.message = name.str() + ": threw " + e.what();
        tally.check(cmp);
      }
    }
  tally.finish();
}

// ===========================================================================
// Element-wise and whole-map operations.

TEST_CASE("layers: activations match the reference") {
  Tally tally("activations");
  const Input in = random_input(5, 17, 33, 16000, 6.0f);  // [-6, 6)
  for (ccvpe::Activation act : kActs) {
    const ref::Tensor want = ref::activation(in.chw, to_ref(act));
    ccvpe::Tensor got = in.hwc;
    ccvpe::apply_activation(got, act);
    tally.check(compare(got, want, std::string("apply_activation ") + ref::act_name(to_ref(act))));
  }
  {
    ccvpe::Tensor t = in.hwc;
    ccvpe::relu_inplace(t);
    tally.check(compare(t, ref::activation(in.chw, ref::Act::ReLU), "relu_inplace"));
    t = in.hwc;
    ccvpe::swish_inplace(t);
    tally.check(compare(t, ref::activation(in.chw, ref::Act::Swish), "swish_inplace"));
    t = in.hwc;
    ccvpe::sigmoid_inplace(t);
    tally.check(compare(t, ref::activation(in.chw, ref::Act::Sigmoid), "sigmoid_inplace"));
  }
  tally.finish();

  // Extreme inputs: finite, and per-element |got - want| <= 1e-5 * max(1, |want|).
  const float xs[] = {-1e30f, -1e4f, -1000.f, -89.f, -88.f, -30.f, -1e-7f, 0.f, 1e-7f, 30.f, 88.f, 89.f, 1000.f, 1e4f};
  const int n = static_cast<int>(sizeof xs / sizeof xs[0]);
  for (ccvpe::Activation act : kActs) {
    ccvpe::Tensor t = make_hwc(1, n, 1);
    for (int i = 0; i < n; ++i) t.at(0, i, 0) = xs[i];
    ccvpe::apply_activation(t, act);
    for (int i = 0; i < n; ++i) {
      const double want = ref::activate(xs[i], to_ref(act));
      const double got = t.at(0, i, 0);
      INFO("activation " << ref::act_name(to_ref(act)) << " x=" << fmt(xs[i]) << " got " << fmt(got) << " want "
                         << fmt(want));
      CHECK(std::isfinite(got));
      CHECK(std::fabs(got - want) <= 1e-5 * std::max(1.0, std::fabs(want)));
    }
  }
}

TEST_CASE("layers: softmax over the whole map") {
  Tally tally("softmax_all");
  auto check_softmax = [&](const Input& in, const std::string& name) {
    ccvpe::Tensor got = in.hwc;
    ccvpe::softmax_all_inplace(got);
    tally.check(compare(got, ref::softmax_all(in.chw), name));
    double sum = 0.0;
    bool finite = true;
    for (int64_t i = 0; i < got.size(); ++i) {
      finite = finite && std::isfinite(got[i]) && got[i] >= 0.0f;
      sum += got[i];
    }
    INFO(name << ": sum " << fmt(sum));
    CHECK(finite);
    CHECK(std::fabs(sum - 1.0) < 1e-5);
  };
  check_softmax(random_input(1, 17, 33, 17000, 3.0f), "softmax 17x33x1 logits in [-3,3)");
  check_softmax(random_input(3, 5, 7, 17001, 3.0f), "softmax 5x7x3 (all channels together)");
  check_softmax(random_input(1, 1, 1, 17002), "softmax 1x1x1");
  {
    // 97 x 89 = 8633 elements: three blocks of 4096, the last short; 2 threads give the same bits as 1.
    const Input in = random_input(1, 97, 89, 17007, 8.0f);
    check_softmax(in, "softmax 97x89x1 logits in [-8,8)");
    ccvpe::Tensor one = in.hwc, two = in.hwc;
    ccvpe::Context c1(1), c2(2);
    ccvpe::softmax_all_inplace(one, c1);
    ccvpe::softmax_all_inplace(two, c2);
    tally.check(compare(two, one, "softmax 97x89x1, 2 vs 1 thread", 0.0), true);
  }
  {
    // Large-magnitude logits, 1e3 apart: {-3000 .. 3000}; the maximum occurs 3 times.
    Input in = random_input(1, 17, 33, 17003);
    Lcg g(17004);
    for (int y = 0; y < 17; ++y)
      for (int x = 0; x < 33; ++x) {
        const float v = 1000.0f * static_cast<float>(static_cast<int>(g.next_bits() % 6) - 3);  // -3000 .. 2000
        in.chw.at(0, y, x) = v;
        in.hwc.at(y, x, 0) = v;
      }
    for (const auto& p : {std::pair<int, int>{0, 0}, std::pair<int, int>{8, 17}, std::pair<int, int>{16, 32}}) {
      in.chw.at(0, p.first, p.second) = 3000.0;
      in.hwc.at(p.first, p.second, 0) = 3000.0f;
    }
    check_softmax(in, "softmax 17x33x1 logits in {-3000,...,3000}, max x3");
  }
  {
    // All logits large and negative, spread 1.
    Input in = random_input(1, 17, 33, 17005);
    for (int y = 0; y < 17; ++y)
      for (int x = 0; x < 33; ++x) {
        const float v = -5000.0f + in.hwc.at(y, x, 0);
        in.chw.at(0, y, x) = v;
        in.hwc.at(y, x, 0) = v;
      }
    check_softmax(in, "softmax 17x33x1 logits around -5000");
  }
  {
    // A single huge logit: exactly one-hot.
    Input in = random_input(1, 17, 33, 17006);
    in.chw.at(0, 4, 5) = 1e4;
    in.hwc.at(4, 5, 0) = 1e4f;
    check_softmax(in, "softmax 17x33x1 one logit 1e4");
  }
  tally.finish();
}

TEST_CASE("layers: per-pixel L2 normalisation over channels") {
  Tally tally("l2_normalize_channels");
  const int sizes[][2] = {{1, 1}, {15, 7}, {17, 33}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (int c : {1, 2, 5, 16, 33}) {
      ++idx;
      Input in = random_input(c, hw[0], hw[1], 18000 + idx);
      // pixel (0,0) all zero -> stays zero (divided by 1e-12, not NaN)
      for (int ci = 0; ci < c; ++ci) {
        in.chw.at(ci, 0, 0) = 0.0;
        in.hwc.at(0, 0, ci) = 0.0f;
      }
      // a tiny pixel whose norm is below 1e-12: x / 1e-12, not x / ||x||
      if (hw[0] > 1) {
        for (int ci = 0; ci < c; ++ci) {
          const float v = ci % 2 ? 1e-14f : -2e-14f;
          in.chw.at(ci, 1, 0) = v;
          in.hwc.at(1, 0, ci) = v;
        }
      }
      std::ostringstream name;
      name << "l2_normalize_channels H=" << hw[0] << " W=" << hw[1] << " C=" << c;
      const ccvpe::Tensor got = ccvpe::l2_normalize_channels(in.hwc);
      const ref::Tensor want = ref::l2_normalize_channels(in.chw);
      tally.check(compare(got, want, name.str()));
      // The relative check above uses the tensor-wide scale (~1); check the
      // tiny pixel on its own scale too.
      if (hw[0] > 1 && got.rank() == 3 && got.dim(0) == hw[0]) {
        for (int ci = 0; ci < c; ++ci) {
          INFO(name.str() << " tiny pixel (h=1,w=0) c=" << ci << " got " << fmt(got.at(1, 0, ci)) << " want "
                          << fmt(want.at(ci, 1, 0)));
          CHECK(std::fabs(got.at(1, 0, ci) - want.at(ci, 1, 0)) <= 1e-5 * std::fabs(want.at(ci, 1, 0)));
        }
      }
      if (got.rank() == 3 && got.size() == in.hwc.size())
        for (int ci = 0; ci < c; ++ci) CHECK(got.at(0, 0, ci) == 0.0f);
    }
  // 71 x 67 = 4757 pixels: two jobs of 4096, the second short; 2 threads
  // give the same bits as 1.
  for (int c : {3, 40}) {
    const Input in = random_input(c, 71, 67, 18100 + c);
    ccvpe::Context one(1), two(2);
    const ccvpe::Tensor got = ccvpe::l2_normalize_channels(in.hwc, two);
    tally.check(compare(got, ref::l2_normalize_channels(in.chw), "l2_normalize_channels 71x67x" + std::to_string(c)));
    tally.check(compare(got, ccvpe::l2_normalize_channels(in.hwc, one), "l2_normalize_channels 2 vs 1 thread", 0.0), true);
  }
  tally.finish();
}

TEST_CASE("layers: concat_channels keeps the given order") {
  Tally tally("concat_channels");
  const int sizes[][2] = {{1, 1}, {15, 7}, {17, 33}};
  int idx = 0;
  for (const auto& hw : sizes) {
    const std::vector<std::vector<int>> splits = {{1}, {1, 3}, {17, 1, 5}, {16, 33, 1, 2}};
    for (const auto& cs : splits) {
      ++idx;
      std::vector<Input> ins;
      for (std::size_t i = 0; i < cs.size(); ++i) ins.push_back(random_input(cs[i], hw[0], hw[1], 19000 + idx * 10 + i));
      std::vector<const ccvpe::Tensor*> parts;
      std::vector<const ref::Tensor*> rparts;
      for (const Input& in : ins) {
        parts.push_back(&in.hwc);
        rparts.push_back(&in.chw);
      }
      std::ostringstream name;
      name << "concat_channels H=" << hw[0] << " W=" << hw[1] << " C=";
      for (std::size_t i = 0; i < cs.size(); ++i) name << (i ? "+" : "") << cs[i];
      tally.check(compare(ccvpe::concat_channels(parts), ref::concat_channels(rparts), name.str(), 0.0));
    }
  }
  tally.finish();
}

TEST_CASE("layers: pad in both modes, including pads wider than 1") {
  Tally tally("pad");
  const int sizes[][2] = {{1, 1}, {15, 7}, {7, 15}, {4, 3}};
  const int pads[][4] = {{0, 0, 0, 0}, {1, 1, 1, 1}, {0, 1, 0, 1}, {2, 3, 1, 0}, {3, 0, 2, 2}, {0, 0, 3, 1}, {4, 4, 4, 4}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (const auto& p : pads)
      for (ccvpe::PadMode mode : {ccvpe::PadMode::Zero, ccvpe::PadMode::CircularW})
        for (int c : {1, 3}) {
          ++idx;
          const ccvpe::Padding pp = make_pad(p[0], p[1], p[2], p[3]);
          const bool wide = mode == ccvpe::PadMode::CircularW && (pp.left > hw[1] || pp.right > hw[1]);
          const Input in = random_input(c, hw[0], hw[1], 20000 + idx);
          std::ostringstream name;
          name << "pad H=" << hw[0] << " W=" << hw[1] << " C=" << c << " pad(t,b,l,r)=(" << p[0] << "," << p[1] << ","
               << p[2] << "," << p[3] << ") mode=" << mode_name(mode);
          try {
            tally.check(compare(ccvpe::pad(in.hwc, pp, mode), ref::pad(in.chw, to_ref(pp), mode != ccvpe::PadMode::Zero),
                                name.str(), 0.0));
          } catch (const ccvpe::Error& e) {
            if (!wide) {  // only circular pads wider than the map may be rejected
              Comparison cmp;
              cmp.ok = false;
              cmp.message = name.str() + ": threw " + e.what();
              tally.check(cmp);
            }
          }
        }
  // docs/reference.md section 2: the left pad takes the last columns, the right pad the first ones.
  {
    ccvpe::Tensor t = make_hwc(1, 4, 1);
    for (int x = 0; x < 4; ++x) t.at(0, x, 0) = static_cast<float>(x + 1);  // 1 2 3 4
    const ccvpe::Tensor p = ccvpe::pad(t, make_pad(1, 1, 2, 1), ccvpe::PadMode::CircularW);
    REQUIRE(p.rank() == 3);
    REQUIRE(p.dim(0) == 3);
    REQUIRE(p.dim(1) == 7);
    const float row[] = {3, 4, 1, 2, 3, 4, 1};
    for (int x = 0; x < 7; ++x) {
      CHECK(p.at(0, x, 0) == 0.0f);
      CHECK(p.at(1, x, 0) == row[x]);
      CHECK(p.at(2, x, 0) == 0.0f);
    }
  }
  tally.finish();
}

// ===========================================================================
// Bad input.

TEST_CASE("layers: bad input throws ccvpe::Error") {
  const std::vector<float> w(static_cast<std::size_t>(8) * 4 * 9, 0.1f);
  const ccvpe::Conv2d conv(w.data(), nullptr, 4, 8, 3, 3, 1, make_pad(1, 1, 1, 1));
  CHECK_THROWS_AS(run(conv, make_hwc(5, 5, 3), 1), ccvpe::Error);  // wrong channel count
  CHECK_THROWS_AS(ccvpe::Conv2d(w.data(), nullptr, 4, 8, 3, 3, 1, make_pad(1, 1, 1, 1), 3), ccvpe::Error);  // groups
  const ccvpe::Tensor a = make_hwc(3, 4, 2), b = make_hwc(3, 5, 2);
  CHECK_THROWS_AS(ccvpe::concat_channels({&a, &b}), ccvpe::Error);  // H/W differ
  const ccvpe::Linear lin(w.data(), nullptr, 6, 2);
  CHECK_THROWS_AS(run(lin, ccvpe::Tensor(ccvpe::Shape{5}), 1), ccvpe::Error);
  const ccvpe::ConvTranspose2x2 up(w.data(), w.data(), 4, 2);
  CHECK_THROWS_AS(run(up, make_hwc(3, 3, 5), 1), ccvpe::Error);
}

TEST_CASE("layers: Winograd F(4x4, 3x3) conv matches the NCHW reference") {
  Tally tally("winograd conv2d");
  const int sizes[][2] = {{1, 1}, {3, 5}, {4, 4}, {15, 7}, {17, 33}, {33, 9}, {64, 20}};
  const int channels[][2] = {{1, 1}, {3, 5}, {16, 17}, {33, 8}, {56, 40}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (const auto& c : channels) {
      ++idx;
      ConvCase cc{};
      cc.h = hw[0], cc.w = hw[1], cc.cin = c[0], cc.cout = c[1], cc.kh = cc.kw = 3, cc.stride = 1, cc.groups = 1;
      cc.pad = make_pad(1, 1, 1, 1);
      cc.mode = ccvpe::PadMode::Zero;
      cc.act = kActs[idx % 4];
      cc.bias = idx % 2 == 0;
      run_conv_case(cc, 12000 + static_cast<uint64_t>(idx), tally, true);
    }
  tally.finish();
}

TEST_CASE("layers: Winograd is refused for convs it does not compute") {
  const std::vector<float> w = random_vec(4 * 4 * 25, 5);
  const ccvpe::Padding p1 = make_pad(1, 1, 1, 1);
  auto refuses = [&](ccvpe::Conv2d c) { CHECK_THROWS_AS(c.use_winograd(), ccvpe::Error); };
  refuses(ccvpe::Conv2d(w.data(), nullptr, 4, 4, 3, 3, 2, p1));                         // stride 2
  refuses(ccvpe::Conv2d(w.data(), nullptr, 4, 4, 5, 5, 1, make_pad(2, 2, 2, 2)));       // 5x5
  refuses(ccvpe::Conv2d(w.data(), nullptr, 4, 4, 3, 3, 1, make_pad(0, 1, 1, 1)));       // other padding
  refuses(ccvpe::Conv2d(w.data(), nullptr, 4, 4, 3, 3, 1, p1, 2));                      // grouped
  refuses(ccvpe::Conv2d(w.data(), nullptr, 4, 4, 3, 3, 1, p1, 1, ccvpe::PadMode::CircularW));
  ccvpe::Conv2d ok(w.data(), nullptr, 4, 4, 3, 3, 1, p1);
  ok.use_winograd();
  CHECK(ok.winograd());
  ccvpe::BatchNorm bn;
  bn.gamma = bn.beta = bn.mean = bn.var = std::vector<float>(4, 1.0f);
  CHECK_THROWS_AS(ok.fold_batchnorm(bn), ccvpe::Error);
}

// Stride-1, zero-padded, ungrouped convs over sizes x channels x three kernels,
// with symmetric and asymmetric pads and every activation.
template <std::size_t S, std::size_t C>
void run_stride1_grid(const int (&sizes)[S][2], const int (&channels)[C][2], uint64_t seed, Tally& tally) {
  const int kernels[][2] = {{3, 3}, {5, 5}, {2, 3}};
  int idx = 0;
  for (const auto& hw : sizes)
    for (const auto& c : channels)
      for (const auto& k : kernels) {
        ++idx;
        ConvCase cc{};
        cc.h = hw[0], cc.w = hw[1], cc.cin = c[0], cc.cout = c[1], cc.kh = k[0], cc.kw = k[1], cc.stride = 1;
        cc.groups = 1;
        cc.pad = idx % 3 == 0 ? make_pad(0, 2, 3, 1) : make_pad(k[0] / 2, k[0] / 2, k[1] / 2, (k[1] - 1) / 2);
        cc.mode = ccvpe::PadMode::Zero;
        cc.act = kActs[idx % 4];
        cc.bias = idx % 2 == 0;
        if (cc.output_nonempty()) run_conv_case(cc, seed + static_cast<uint64_t>(idx), tally);
      }
}

TEST_CASE("layers: implicit-GEMM conv on wide rows matches the NCHW reference") {
  // Output rows of >= 64 pixels take the implicit-GEMM path (stride 1, zero
  // padding, ungrouped); narrower maps and other convs stay on im2col.
  Tally tally("implicit conv2d");
  const int sizes[][2] = {{1, 64}, {3, 67}, {5, 130}, {2, 200}};
  // 1-4 outputs: the inner pixels' kernel rows in one product (gemm_columns_segments).
  const int channels[][2] = {{1, 1}, {3, 2}, {16, 16}, {17, 5}, {40, 33}, {16, 3}, {5, 4}};
  run_stride1_grid(sizes, channels, 15000, tally);
  tally.finish();
}

TEST_CASE("layers: shifted-GEMM conv on narrow maps matches the NCHW reference") {
  // Output rows under 64 pixels (stride 1, zero padding, ungrouped) take the
  // shifted-GEMM path, in bands of >= 2048 padded pixels: 100 x 20 and
  // 70 x 63 span 2 and 3 bands. 300 outputs are two blocks of channels.
  Tally tally("shifted conv2d");
  const int sizes[][2] = {{100, 20}, {70, 63}, {9, 5}};
  const int channels[][2] = {{1, 1}, {3, 2}, {16, 16}, {40, 33}, {7, 300}};
  run_stride1_grid(sizes, channels, 17000, tally);
  tally.finish();
}
