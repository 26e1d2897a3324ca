// Picks the kernel table once per process (isa.hpp).
#include <cstdlib>
#include <mutex>
#include <string>

#include "ccvpe/error.hpp"
#include "ccvpe/isa.hpp"
#include "kernels/dispatch.hpp"

namespace ccvpe {
namespace {

bool cpu_runs(Isa isa) {
  switch (isa) {
#if defined(__x86_64__)
    case Isa::Baseline: return true;
    case Isa::Avx2:
      return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi") &&
             __builtin_cpu_supports("bmi2");
    case Isa::Avx512:
      return cpu_runs(Isa::Avx2) && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
             __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl") &&
             __builtin_cpu_supports("avx512cd");
#elif defined(__aarch64__)
    case Isa::Neon: return true;  // part of every ARMv8-A core
#else
    case Isa::Baseline: return true;
#endif
    default: return false;
  }
}

const kernels::Table& table_of(Isa isa) {
  switch (isa) {
#if defined(__x86_64__)
    case Isa::Avx512: return kernels::avx512::table();
    case Isa::Avx2: return kernels::avx2::table();
    case Isa::Baseline: return kernels::baseline::table();
#elif defined(__aarch64__)
    case Isa::Neon: return kernels::neon::table();
#else
    case Isa::Baseline: return kernels::baseline::table();
#endif
    default: throw Error(std::string("no kernels for ISA level ") + isa_name(isa) + " in this build");
  }
}

std::string names(const std::vector<Isa>& levels) {
  std::string s;
  for (Isa l : levels) s += std::string(s.empty() ? "" : ", ") + isa_name(l);
  return s;
}

Isa choose() {
  const std::vector<Isa> levels = available_isas();
  const char* env = std::getenv("CCVPE_ISA");
  if (!env || !*env) return levels.back();
  for (Isa l : {Isa::Baseline, Isa::Avx2, Isa::Avx512, Isa::Neon})
    if (std::string(env) == isa_name(l)) {
      for (Isa a : levels)
        if (a == l) return l;
      throw Error(std::string("CCVPE_ISA=") + env + ": this CPU or build cannot run that level (available: " +
                  names(levels) + ")");
    }
  throw Error(std::string("CCVPE_ISA=") + env + ": unknown level (available: " + names(levels) + ")");
}

struct Choice {
  Isa isa = Isa::Baseline;
  const kernels::Table* table = nullptr;
  std::string error;
};

const Choice& choice() {
  static const Choice c = [] {
    Choice r;
    try {
      r.isa = choose();
      r.table = &table_of(r.isa);
    } catch (const Error& e) {
      r.error = e.what();
    }
    return r;
  }();
  if (!c.error.empty()) throw Error(c.error);
  return c;
}

}  // namespace

const char* isa_name(Isa isa) {
  switch (isa) {
    case Isa::Baseline: return "baseline";
    case Isa::Avx2: return "avx2";
    case Isa::Avx512: return "avx512";
    case Isa::Neon: return "neon";
  }
  return "?";
}

std::vector<Isa> available_isas() {
  std::vector<Isa> levels;
  for (Isa l : {Isa::Baseline, Isa::Avx2, Isa::Avx512, Isa::Neon})
    if (cpu_runs(l)) levels.push_back(l);
  return levels;
}

Isa active_isa() { return choice().isa; }

namespace kernels {
const Table& active() { return *choice().table; }
}  // namespace kernels

}  // namespace ccvpe
