// Helpers shared by the ccvpe subcommands, and the way a subcommand in its
// own source file registers with main().
#pragma once

#include <sys/resource.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include "ccvpe/atomic_file.hpp"
#include "ccvpe/model.hpp"
#include "ccvpe/weight_cache.hpp"

namespace ccvpe::cli {

using Clock = std::chrono::steady_clock;

inline double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// The process's peak resident set so far, in bytes (Linux reports KiB).
inline double peak_rss_bytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss * 1024.0;
}

// --weight-cache DIR: where Model::load keeps packed weights ("off": nowhere);
// the default is default_weight_cache_dir() ($CCVPE_WEIGHT_CACHE, else
// $XDG_CACHE_HOME/ccvpe or ~/.cache/ccvpe).
inline void add_weight_cache_option(CLI::App* s, std::string& dir) {
  dir = default_weight_cache_dir();
  if (dir.empty()) dir = "off";
  s->add_option("--weight-cache", dir,
                "directory of the packed-weights cache, which makes loading ~10x faster ('off' = none)")
      ->capture_default_str();
}

// Model::load with the cache; a cache that could not be written is said on stderr (the load goes on).
inline Model load_model(const std::string& path, const std::string& cache_dir, LoadInfo* info = nullptr) {
  LoadInfo local;
  LoadInfo& li = info ? *info : local;
  LoadOptions o;
  o.cache_dir = cache_dir == "off" ? "" : cache_dir;
  Model m = Model::load(path, o, &li);
  if (li.cache.rfind("not written", 0) == 0)
    std::fprintf(stderr, "ccvpe: note: weight cache %s %s\n", li.cache_path.c_str(), li.cache.c_str());
  return m;
}

// Writes text to `path` ("-" = stdout) through a temporary file and a rename.
inline void write_text_atomically(const std::string& path, const std::string& text) {
  if (path == "-") {
    std::cout << text;
    return;
  }
  AtomicFile out(path);
  out.write(text);
  out.commit();
}

// A number option's check: finite (CLI11's ranges let NaN through, and
// CLI11 itself refuses trailing characters).
inline CLI::Validator finite_number() {
  return CLI::Validator(
      [](std::string& s) {
        char* end = nullptr;
        const double x = std::strtod(s.c_str(), &end);
        return std::isfinite(x) ? std::string() : "'" + s + "' is not a finite number";
      },
      "FINITE");
}
// An output option's check: not empty (an empty path would write nothing).
inline CLI::Validator output_path() {
  return CLI::Validator(
      [](std::string& s) { return s.empty() ? std::string("an output path must not be empty") : std::string(); },
      "PATH");
}

// "\r<label> [#####     ] 12/40  1.90 <unit>/s  ETA 0:00:15" on stderr, only
// when stderr is a terminal (quiet when piped or redirected).
class ProgressBar {
 public:
  ProgressBar(std::string label, std::string unit, std::size_t total)
      : label_(std::move(label)), unit_(std::move(unit)), total_(total), on_(isatty(STDERR_FILENO) == 1),
        t0_(Clock::now()) {}
  void step(std::size_t done) {
    if (!on_) return;
    const double s = seconds_since(t0_), rate = done / std::max(s, 1e-9);
    char eta[32] = "--:--:--";
    if (done > 0) {
      const long left = std::lround((total_ - done) / rate);
      std::snprintf(eta, sizeof eta, "%ld:%02ld:%02ld", left / 3600, left / 60 % 60, left % 60);
    }
    const int width = 30, filled = static_cast<int>(width * done / std::max<std::size_t>(total_, 1));
    std::fprintf(stderr, "\r%s [%s%s] %zu/%zu  %.2f %s/s  ETA %s ", label_.c_str(), std::string(filled, '#').c_str(),
                 std::string(width - filled, ' ').c_str(), done, total_, rate, unit_.c_str(), eta);
    drawn_ = true;
    if (done == total_) end_line();
    std::fflush(stderr);
  }
  // Ends the bar's line (before an error message, say).
  void end_line() {
    if (on_ && drawn_) std::fprintf(stderr, "\n");
    drawn_ = false;
  }

 private:
  std::string label_, unit_;
  std::size_t total_;
  bool on_;
  bool drawn_ = false;
  Clock::time_point t0_;
};

// A subcommand: main() runs `run` when `app` was given on the command line.
// run returns the exit status; it may throw (status 1, one-line message).
// Usage errors found after parsing return 2 after printing "ccvpe: error: ...".
struct Command {
  CLI::App* app = nullptr;
  std::function<int()> run;
};
using Commands = std::vector<Command>;

}  // namespace ccvpe::cli

namespace ccvpe::cli {
// Defined in track.cpp and eval.cpp.
void add_track_command(CLI::App& app, Commands& commands);
void add_eval_commands(CLI::App& app, Commands& commands);
}  // namespace ccvpe::cli
