// Helpers shared by the ccvpe subcommands, and the way a subcommand in its
// own source file registers with main().
#pragma once

#include <sys/resource.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include "ccvpe/atomic_file.hpp"

namespace ccvpe::cli {

using Clock = std::chrono::steady_clock;

inline double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

inline double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;  // Linux reports KiB
}

inline double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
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
