#!/usr/bin/env bash
# ThreadSanitizer run: the concurrency tests, then the fast part of the suite.
#
#   tests/run-tsan.sh [BUILD_DIR]      (default: build-tsan next to this script's repo)
#
# Built with clang++ and LLVM's libomp: GCC's libgomp is not instrumented, so
# TSan cannot see its barriers and reports races between OpenMP workers that
# do not exist. libomp's OMPT interface lets the Archer tool (libarcher.so,
# loaded through OMP_TOOL_LIBRARIES) tell TSan about every OpenMP
# synchronisation, so the threads >= 2 paths are checked too.
# Not covered: code inside uninstrumented libraries (OpenCV's image decoding,
# libstdc++'s compiled parts, zlib); the tests decode images before threads start.
# Exits non-zero on any TSan report (halt_on_error) or test failure.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-$root/build-tsan}
llvm_lib=${LLVM_LIB:-/usr/lib/llvm-14/lib}
archer=$llvm_lib/libarcher.so
for f in "$archer" "$llvm_lib/libomp.so"; do
  [[ -e $f ]] || { echo "run-tsan.sh: $f not found (Debian: apt-get install libomp-14-dev)" >&2; exit 2; }
done
command -v clang++ >/dev/null || { echo "run-tsan.sh: clang++ not found" >&2; exit 2; }

cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++ -DCCVPE_SANITIZE=thread \
  -DOpenMP_CXX_FLAGS=-fopenmp=libomp -DOpenMP_CXX_LIB_NAMES=omp -DOpenMP_omp_LIBRARY="$llvm_lib/libomp.so"
cmake --build "$build" -j"${JOBS:-2}" --target ccvpe_tests ccvpe-seeded-weights
# The seeded models (the make_models fixture; skipped when already there).
ctest --test-dir "$build" -R '^make_models$' --output-on-failure

export OMP_TOOL_LIBRARIES=$archer
export LD_LIBRARY_PATH=$llvm_lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
# ignore_noninstrumented_modules: no reports from inside OpenCV / libstdc++
# (as Archer's documentation asks); halt_on_error: the first report fails the run.
export TSAN_OPTIONS="halt_on_error=1 exitcode=66 second_deadlock_stack=1 ignore_noninstrumented_modules=1 ${TSAN_OPTIONS:-}"
export ARCHER_OPTIONS="verbose=1 ${ARCHER_OPTIONS:-}"

tests=$build/tests/ccvpe_tests
# Archer says "Archer detected OpenMP application with TSan, supplying OpenMP
# synchronization semantics" when it is loaded; without it the run is not valid.
"$tests" "[threads]" 2>&1 | tee "$build/tsan-threads.log"
grep -q "Archer detected OpenMP application" "$build/tsan-threads.log" ||
  { echo "run-tsan.sh: Archer did not load; OpenMP synchronisation would be invisible to TSan" >&2; exit 3; }
# The rest, minus the minutes-long golden / model / weights / numerics / localizer cases (estimates
# whose threads the [threads] cases above already cover)
# and the resident-memory checks ([rss]: TSan's shadow memory grows with every new address range).
"$tests" "~[threads]~[golden]~[model]~[weights]~[numerics]~[rss]~[localizer]"
echo "run-tsan.sh: no ThreadSanitizer reports"
