// Tensor storage: blocks from the cache and the page pool (tensor.cpp) keep
// their contents, start zeroed when asked, are aligned, and a repeated mix of
// sizes neither grows the resident set nor the number of mappings.
#include <catch2/catch.hpp>

#include <cstdint>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "ccvpe/tensor.hpp"

namespace {

// Value k of tensor `id`: a pattern no other tensor shares.
float pattern(int id, int64_t k) { return static_cast<float>((id * 7919 + k * 31) % 1000003); }

long resident_kib() {
  std::ifstream f("/proc/self/statm");
  long pages = 0, resident = 0;
  f >> pages >> resident;
  return resident * 4;
}

long mapping_count() {
  std::ifstream f("/proc/self/maps");
  long n = 0;
  for (std::string line; std::getline(f, line);) ++n;
  return n;
}

// Sizes from 1 KiB to 24 MiB, spread evenly in log scale, as floats.
int64_t random_size(std::mt19937& rng) {
  std::uniform_real_distribution<double> log2_bytes(10.0, 24.6);
  return static_cast<int64_t>(std::exp2(log2_bytes(rng)) / 4) + 1;
}

}  // namespace

TEST_CASE("tensor storage keeps every live tensor's contents through a random mix of sizes") {
  std::mt19937 rng(12345);
  struct Live {
    int id;
    ccvpe::Tensor t;
  };
  std::vector<Live> live;
  int next_id = 0;
  for (int step = 0; step < 600; ++step) {
    if (live.size() > 12 || (!live.empty() && rng() % 3 == 0)) {
      const std::size_t victim = rng() % live.size();
      // Check it, then free it.
      const Live& v = live[victim];
      for (int64_t k = 0; k < v.t.size(); k += 97)
        if (v.t[k] != pattern(v.id, k)) FAIL("tensor " << v.id << " changed at element " << k);
      live.erase(live.begin() + static_cast<std::ptrdiff_t>(victim));
      continue;
    }
    const int64_t n = random_size(rng);
    const bool zeroed = rng() % 2 == 0;
    ccvpe::Tensor t = zeroed ? ccvpe::Tensor({n}) : ccvpe::Tensor::uninitialized({n});
    REQUIRE(reinterpret_cast<std::uintptr_t>(t.data()) % ccvpe::Tensor::kAlignment == 0);
    if (zeroed)
      for (int64_t k = 0; k < n; k += 61)
        if (t[k] != 0.0f) FAIL("a zero-filled tensor of " << n << " floats holds " << t[k] << " at " << k);
    for (int64_t k = 0; k < n; ++k) t[k] = pattern(next_id, k);
    live.push_back({next_id++, std::move(t)});
  }
  for (const Live& v : live)
    for (int64_t k = 0; k < v.t.size(); ++k)
      if (v.t[k] != pattern(v.id, k)) FAIL("tensor " << v.id << " changed at element " << k);
}

TEST_CASE("tensor storage: repeating a pass of mixed sizes reuses its memory", "[rss]") {
  // One "pass": up to four large tensors live at once, sizes that differ
  // from pass to pass, as ground and aerial images of different sizes give.
  auto pass = [](int p) {
    std::vector<ccvpe::Tensor> live;
    const int64_t sizes[] = {5'000'000, 1'300'000, 4'200'000, 700'000, 3'100'000, 2'600'000, 6'000'000};
    for (int k = 0; k < 7; ++k) {
      if (live.size() == 4) live.erase(live.begin());
      const int64_t n = sizes[(k + p) % 7] + 4096 * p;
      ccvpe::Tensor t = ccvpe::Tensor::uninitialized({n});
      for (int64_t i = 0; i < n; i += 1024) t[i] = 1.0f;  // touch every page
      live.push_back(std::move(t));
    }
  };
  for (int p = 0; p < 5; ++p) pass(p);  // warm up
  const long rss0 = resident_kib(), maps0 = mapping_count();
  for (int p = 5; p < 60; ++p) pass(p);
  const long rss1 = resident_kib(), maps1 = mapping_count();
  INFO("resident " << rss0 << " KiB -> " << rss1 << " KiB, mappings " << maps0 << " -> " << maps1);
  // A pass needs at most 4 x 24 MB live; anything beyond a few MiB of growth
  // over 55 passes means freed blocks are not reused.
  CHECK(rss1 - rss0 < 8 * 1024);
  CHECK(maps1 - maps0 < 64);
}
