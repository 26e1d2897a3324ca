// Many threads calling estimate() on one Model: every result must equal, bit
// for bit, the sequential result for the same input. tests/run-tsan.sh runs
// this under ThreadSanitizer (clang, LLVM's libomp with its Archer tool).
#include <catch2/catch.hpp>

#include <atomic>
#include <cstring>
#include <thread>

#include <opencv2/core.hpp>

#include "ccvpe/image_io.hpp"
#include "golden.hpp"

using namespace ccvpe;
using namespace ccvpe::test;

namespace {

bool same_bits(const Tensor& a, const Tensor& b) {
  return a.shape() == b.shape() && std::memcmp(a.data(), b.data(), sizeof(float) * a.size()) == 0;
}

bool same(const Estimate& a, const Estimate& b) {
  return a.row == b.row && a.col == b.col && a.heading_deg == b.heading_deg && a.probability == b.probability &&
         a.flags == b.flags && same_bits(a.logits, b.logits) && same_bits(a.heatmap, b.heatmap) &&
         same_bits(a.orientation, b.orientation);
}

}  // namespace

TEST_CASE("concurrency: 8 threads on one model give the sequential results bit for bit", "[threads]") {
  const Model& m = cached_model("vigor");
  // Decoded here, once: estimate() itself calls no OpenCV code.
  const cv::Mat pano = read_image(golden_path("vigor-pano", "ground.png"));
  cv::Mat flipped;
  cv::flip(pano, flipped, 1);
  const cv::Mat aerials[2] = {read_image(golden_path("vigor-pano", "aerial.png")),
                              read_image(golden_path("oxford", "aerial.png"))};
  const cv::Mat grounds[2] = {pano, flipped};
  // threads = 1 stays on the calling thread (parallel.cpp); 2 enters OpenMP
  // and runs the orientation decoder on a std::async thread.
  EstimateOptions options[2];
  options[0].keep_maps = options[1].keep_maps = true;
  options[1].threads = 2;
  options[1].heading_prior_deg = 90;
  options[1].prior_halfwidth_deg = 45;
  constexpr int kJobs = 4;  // (ground, aerial, options) = (j % 2, j / 2, j % 2)
  auto ground_of = [&](int j) { return view_of(grounds[j % 2]); };
  auto aerial_of = [&](int j) { return view_of(aerials[j / 2]); };

  Estimate sequential[kJobs];
  for (int j = 0; j < kJobs; ++j) sequential[j] = m.estimate(ground_of(j), aerial_of(j), options[j % 2]);
  // One encoding shared read-only by every thread (the reuse path).
  const AerialEncoding shared = m.encode_aerial(m.aerial_input(aerial_of(0)));
  // The four problems really differ.
  for (int j = 1; j < kJobs; ++j) CHECK_FALSE(same_bits(sequential[j].logits, sequential[0].logits));

  constexpr int kThreads = 8, kRounds = 2;
  std::atomic<int> mismatches{0}, errors{0};
  std::vector<std::thread> pool;
  for (int t = 0; t < kThreads; ++t)
    pool.emplace_back([&, t] {
      for (int r = 0; r < kRounds; ++r) {
        const int j = (t + r) % kJobs;
        try {
          // Odd threads reuse the shared aerial encoding where the job's aerial is aerials[0].
          const Estimate e = (t % 2 == 1 && j / 2 == 0)
                                 ? m.estimate(ground_of(j), shared, aerials[0].cols, aerials[0].rows, options[j % 2])
                                 : m.estimate(ground_of(j), aerial_of(j), options[j % 2]);
          if (!same(e, sequential[j])) ++mismatches;
        } catch (...) {
          ++errors;
        }
      }
    });
  for (std::thread& th : pool) th.join();
  CHECK(errors == 0);
  CHECK(mismatches == 0);
}
