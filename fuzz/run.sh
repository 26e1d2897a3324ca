#!/usr/bin/env bash
# Builds the libFuzzer targets (CCVPE_FUZZ, clang, ASan + UBSan) in
# build-fuzz and runs each for SECONDS_PER_TARGET seconds (default 20), one
# after the other on one core, on a copy of fuzz/corpus/<target> (new inputs
# stay in build-fuzz/corpus). Exits non-zero when a target crashes, leaks,
# hangs (-timeout), runs out of memory (-rss_limit_mb) or trips a sanitizer;
# the input that did it is saved as build-fuzz/artifacts/<target>/crash-*
# (re-run it with: build-fuzz/fuzz/fuzz_<target> FILE).
# Needs clang-14, libclang-rt-14-dev and libomp-14-dev (Debian), or set CXX.
# Usage: fuzz/run.sh [SECONDS_PER_TARGET] [TARGET...]
set -euo pipefail

seconds=${1:-20}
shift || true
root=$(cd "$(dirname "$0")/.." && pwd)
build=${CCVPE_FUZZ_BUILD:-$root/build-fuzz}
cxx=${CXX:-$(command -v clang++-14 || command -v clang++)}
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(weights npy npz geo csv image preprocess)

cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER="$cxx" \
  -DCCVPE_FUZZ=ON -DCCVPE_BUILD_TESTS=OFF -DCCVPE_BUILD_CLI=OFF >/dev/null
cmake --build "$build" --target "${targets[@]/#/fuzz_}" -j "${CCVPE_FUZZ_BUILD_JOBS:-2}"

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
export OMP_NUM_THREADS=1
status=0
for t in "${targets[@]}"; do
  work=$build/corpus/$t
  artifacts=$build/artifacts/$t
  mkdir -p "$work" "$artifacts"
  cp -n "$root/fuzz/corpus/$t"/* "$work"/ 2>/dev/null || true
  log=$build/fuzz-$t.log
  echo "== fuzz_$t: ${seconds}s"
  if "$build/fuzz/fuzz_$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
       -print_final_stats=1 -artifact_prefix="$artifacts/" "$work" >"$log" 2>&1; then
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
    echo "   ok: ${execs:-?} runs, corpus $(ls "$work" | wc -l) files"
  else
    status=1
    echo "   FAILED (log $log):"
    grep -E "ERROR|SUMMARY|runtime error|Test unit written" "$log" | head -n 20 || tail -n 30 "$log"
  fi
done
exit $status
