// ccvpe-soak: many estimates on one Model from several threads, watching
// resident memory and reproducibility.
//
//   ccvpe-soak --model M.ccvpe --data tests/data [--estimates 1000] [--workers 4] [--block 50]
//              [--warmup-blocks 2] [--max-growth-mb 20] [--max-growth-pct 10]
//
// Eight jobs cycle: two ground images (the VIGOR golden panorama and its
// mirror) x two aerial images (the VIGOR and Oxford golden ones) x a fresh or
// a shared, pre-computed aerial encoding; options vary with the job (1 or 2
// threads per estimate, heading prior, keep_maps, keep_scores). Workers stop
// after each block of estimates, and RSS (/proc/self/statm) is printed then.
// Exit 1 if a result differs from the first one of its job (bit for bit), or
// if RSS after any block past the warm-up exceeds the warm-up plateau (the
// largest RSS after its blocks) by more than max(max-growth-mb, max-growth-pct %).
// The plateau is a maximum, not the first block's value: with several workers
// glibc's arenas and the tensor block cache settle over a few blocks, and RSS
// at a block's end varies by some tens of MiB from block to block.
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unistd.h>
#include <vector>

#include <opencv2/core.hpp>

#include "ccvpe/model.hpp"
#include "ccvpe/image_io.hpp"

namespace {

double rss_mib() {
  std::ifstream f("/proc/self/statm");
  long pages = 0, resident = 0;
  f >> pages >> resident;
  return static_cast<double>(resident) * static_cast<double>(sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
}

// FNV-1a over the bits of a tensor (empty tensors hash to the basis).
uint64_t hash_bits(const ccvpe::Tensor& t, uint64_t h = 1469598103934665603ull) {
  const auto* p = reinterpret_cast<const unsigned char*>(t.data());
  for (std::size_t i = 0; i < sizeof(float) * static_cast<std::size_t>(t.size()); ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

struct Fingerprint {
  int row, col;
  double heading, probability;
  unsigned flags;
  uint64_t maps;
  bool operator==(const Fingerprint& o) const {
    return row == o.row && col == o.col && std::memcmp(&heading, &o.heading, sizeof heading) == 0 &&
           std::memcmp(&probability, &o.probability, sizeof probability) == 0 && flags == o.flags && maps == o.maps;
  }
};

Fingerprint fingerprint(const ccvpe::Estimate& e) {
  uint64_t h = hash_bits(e.orientation, hash_bits(e.heatmap, hash_bits(e.logits)));
  for (const ccvpe::Tensor& s : e.scores) h = hash_bits(s, h);
  return {e.row, e.col, e.heading_deg, e.probability, e.flags, h};
}

[[noreturn]] void usage(const char* why) {
  std::fprintf(stderr,
               "ccvpe-soak: %s\nusage: ccvpe-soak --model M.ccvpe --data DIR [--estimates N] [--workers W] "
               "[--block B] [--warmup-blocks K] [--max-growth-mb X] [--max-growth-pct P]\n",
               why);
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  std::string model_path, data;
  long estimates = 1000, workers = 4, block = 50, warmup = 2;
  double max_mb = 20, max_pct = 10;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) usage(("missing value after " + a).c_str());
    const char* v = argv[++i];
    char* end = nullptr;
    auto number = [&](double lo) {
      const double x = std::strtod(v, &end);
      if (end == v || *end || !(x >= lo)) usage((a + ": expected a number >= " + std::to_string(lo) + ", got " + v).c_str());
      return x;
    };
    if (a == "--model") model_path = v;
    else if (a == "--data") data = v;
    else if (a == "--estimates") estimates = static_cast<long>(number(1));
    else if (a == "--workers") workers = static_cast<long>(number(1));
    else if (a == "--block") block = static_cast<long>(number(1));
    else if (a == "--warmup-blocks") warmup = static_cast<long>(number(1));
    else if (a == "--max-growth-mb") max_mb = number(0);
    else if (a == "--max-growth-pct") max_pct = number(0);
    else usage(("unknown option " + a).c_str());
  }
  if (model_path.empty() || data.empty()) usage("--model and --data are required");

  try {
    const ccvpe::Model model = ccvpe::Model::load(model_path);
    const cv::Mat pano = ccvpe::read_image(data + "/golden/vigor-pano/ground.png");
    cv::Mat mirrored;
    cv::flip(pano, mirrored, 1);
    const cv::Mat grounds[2] = {pano, mirrored};
    const cv::Mat aerials[2] = {ccvpe::read_image(data + "/golden/vigor-pano/aerial.png"),
                                ccvpe::read_image(data + "/golden/oxford/aerial.png")};
    const ccvpe::AerialEncoding encoded[2] = {model.encode_aerial(model.aerial_input(ccvpe::view_of(aerials[0]))),
                                              model.encode_aerial(model.aerial_input(ccvpe::view_of(aerials[1])))};
    constexpr int kJobs = 8;
    auto options_of = [](int job) {
      ccvpe::EstimateOptions o;
      o.threads = 1 + job % 2;
      if (job % 3 == 0) o.heading_prior_deg = 45.0 * job, o.prior_halfwidth_deg = 60;
      o.keep_maps = job % 4 != 1;
      o.keep_scores = job == 6;
      return o;
    };
    auto run_job = [&](int job) {
      const int g = job % 2, a = (job / 2) % 2;
      const ccvpe::EstimateOptions o = options_of(job);
      const ccvpe::ImageView gv = ccvpe::view_of(grounds[g]);
      return job / 4 ? model.estimate(gv, encoded[a], aerials[a].cols, aerials[a].rows, o)
                     : model.estimate(gv, ccvpe::view_of(aerials[a]), o);
    };

    std::mutex mutex;
    std::condition_variable cv;
    std::optional<Fingerprint> first[kJobs];
    long released = 0;  // estimates [0, released) may run
    std::atomic<long> next{0}, finished{0}, mismatches{0}, errors{0};
    auto worker = [&] {
      for (;;) {
        long i;
        {
          std::unique_lock<std::mutex> lock(mutex);
          cv.wait(lock, [&] { return next.load() < released || released >= estimates; });
          if (next.load() >= estimates) return;
          if (next.load() >= released) continue;
          i = next++;
        }
        const int job = static_cast<int>(i % kJobs);
        try {
          const Fingerprint f = fingerprint(run_job(job));
          std::lock_guard<std::mutex> lock(mutex);
          if (!first[job]) first[job] = f;
          else if (!(f == *first[job])) {
            ++mismatches;
            std::fprintf(stderr, "ccvpe-soak: estimate %ld (job %d) differs from the job's first result\n", i, job);
          }
        } catch (const std::exception& e) {
          ++errors;
          std::fprintf(stderr, "ccvpe-soak: estimate %ld (job %d): %s\n", i, job, e.what());
        }
        std::lock_guard<std::mutex> lock(mutex);
        ++finished;
        cv.notify_all();
      }
    };

    std::printf("ccvpe-soak: %ld estimates, %ld workers, blocks of %ld; rss before %.1f MiB\n", estimates, workers,
                block, rss_mib());
    std::fflush(stdout);
    std::vector<std::thread> pool;
    for (long w = 0; w < workers; ++w) pool.emplace_back(worker);
    double baseline = 0, worst = 0;
    bool grew = false;
    const auto t_start = std::chrono::steady_clock::now();
    auto t0 = t_start;
    for (long b = 0; b * block < estimates; ++b) {
      const long end = std::min(estimates, (b + 1) * block);
      {
        std::unique_lock<std::mutex> lock(mutex);
        released = end;
        cv.notify_all();
        cv.wait(lock, [&] { return finished.load() >= end; });  // block done, workers idle
      }
      const auto t1 = std::chrono::steady_clock::now();
      const double rss = rss_mib(), secs = std::chrono::duration<double>(t1 - t0).count();
      t0 = t1;
      if (b < warmup) baseline = std::max(baseline, rss);
      const double bound = baseline + std::max(max_mb, baseline * max_pct / 100.0);
      worst = std::max(worst, rss);
      if (b >= warmup && rss > bound) grew = true;
      std::printf("block %ld%s: estimates %ld, rss %.1f MiB (%+.1f vs warm-up plateau; bound %.1f), %.3f s/estimate\n",
                  b, b < warmup ? " (warm-up)" : "", end, rss, rss - baseline, bound,
                  secs / static_cast<double>(end - b * block) * static_cast<double>(workers));
      std::fflush(stdout);
    }
    {
      std::lock_guard<std::mutex> lock(mutex);
      released = estimates;
      cv.notify_all();
    }
    for (std::thread& t : pool) t.join();
    const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    std::printf("ccvpe-soak: %ld estimates in %.1f s; warm-up plateau %.1f MiB, max %.1f MiB; %ld mismatches, %ld "
                "errors\n",
                estimates, total, baseline, worst, mismatches.load(), errors.load());
    if (grew) std::fprintf(stderr, "ccvpe-soak: RSS grew beyond the bound after the warm-up\n");
    return grew || mismatches > 0 || errors > 0 ? 1 : 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ccvpe-soak: error: %s\n", e.what());
    return 1;
  }
}
