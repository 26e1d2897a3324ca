#!/usr/bin/env bash
# The ARM64 build under emulation: cross-builds the base, runtime, format,
# image and model layers (no OpenCV: -DCCVPE_WITH_OPENCV=OFF,
# cmake/aarch64-linux-gnu.cmake) into build-aarch64/ and runs, under qemu-aarch64,
#   - the unit tests of those layers (ccvpe_tests, filter below): every layer
#     kernel against the naive reference on odd shapes, GEMM and packed
#     products, matching, at the one aarch64 level (neon); the weight-file,
#     .npy/.npz and byte-layout tests (bad input refused with the x86
#     messages; bytes >= 0x80, unaligned buffers); pose, family table,
#     tensor storage, CSV, atomic files. Not run: [golden] (every stage of
#     the three cases, with all four models: some 14 CPU-minutes under qemu;
#     the end-to-end case below covers the pipeline) and the [rss] storage
#     test (the emulator's memory, not ARM's);
#   - the golden case vigor-pano end to end from its network inputs, and each
#     --case DIR:MODEL (a directory in the golden layout and its weight file),
#     through ccvpe-golden-case with the tolerances of tests/test_golden.cpp.
# Prints one line per step and per case, with its time; exits non-zero on any
# failure.
#
#   tools/test-aarch64.sh [--case DIR:MODEL]... [--jobs N] [--no-golden] [--all-golden]
#
# --no-golden skips the bundled vigor-pano case (about 130 CPU-seconds under
# qemu; --case ones still run); --all-golden also makes the seeded KITTI and
# Oxford models under qemu and runs the bundled kitti and oxford cases (CI
# does: about as much again per case). Needs g++-aarch64-linux-gnu, qemu-user and
# zlib1g-dev:arm64 (installed here when missing, adding the arm64
# architecture to dpkg) and /usr/bin/python3 with numpy for the seeded model.
set -euo pipefail
cd "$(dirname "$0")/.."

cases=("tests/data/golden/vigor-pano:build-aarch64/models/vigor-s1.ccvpe")
jobs=2
usage="usage: tools/test-aarch64.sh [--case DIR:MODEL]... [--jobs N] [--no-golden] [--all-golden]"
all_golden=0
while [ $# -gt 0 ]; do
  case "$1" in
    --case) [ $# -ge 2 ] && [[ "$2" == *:* ]] || { echo "test-aarch64: --case needs DIR:MODEL" >&2; exit 2; }
            cases+=("$2"); shift 2 ;;
    --jobs) [ $# -ge 2 ] && [[ "$2" =~ ^[1-9][0-9]*$ ]] || { echo "test-aarch64: --jobs needs a number >= 1" >&2; exit 2; }
            jobs="$2"; shift 2 ;;
    --no-golden) cases[0]=""; shift ;;
    --all-golden) all_golden=1; shift ;;
    *) echo "test-aarch64: unknown argument $1 ($usage)" >&2; exit 2 ;;
  esac
done
for c in "${cases[@]:1}"; do
  [ -f "${c%%:*}/case.json" ] || { echo "test-aarch64: ${c%%:*}/case.json not found" >&2; exit 2; }
  [ -f "${c#*:}" ] || { echo "test-aarch64: weight file ${c#*:} not found" >&2; exit 2; }
done

tools/install-packages.sh g++-aarch64-linux-gnu qemu-user zlib1g-dev:arm64

python=/usr/bin/python3
[ -x "$python" ] || python=python3
start=$SECONDS
cmake -S . -B build-aarch64 -G Ninja --no-warn-unused-cli -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake -DCCVPE_WITH_OPENCV=OFF \
  -DPython3_EXECUTABLE="$python" >/dev/null
cmake --build build-aarch64 -j"$jobs" --target ccvpe_tests ccvpe-golden-case ccvpe-seeded-weights >/dev/null
# The seeded VIGOR model, made by the ARM generator under qemu unless one is
# already there (the same bytes as the x86 build's: a deterministic generator).
cmake --build build-aarch64 --target sample-model >/dev/null
# As in the toolchain file (it says why LD_LIBRARY_PATH).
emu=(qemu-aarch64 -L /usr/aarch64-linux-gnu -E LD_LIBRARY_PATH=/usr/aarch64-linux-gnu/lib)
if [ $all_golden = 1 ]; then
  cmake -DGENERATOR=build-aarch64/ccvpe-seeded-weights -DCONVERTER=tools/ccvpe-convert -DPYTHON="$python" \
    -DDATA=tests/data -DOUT=build-aarch64/models "-DMODELS=kitti;oxford" "-DEMULATOR=$(IFS=';'; echo "${emu[*]}")" \
    -P tests/make_models.cmake >/dev/null
  cases+=("tests/data/golden/kitti:build-aarch64/models/kitti-s1.ccvpe"
          "tests/data/golden/oxford:build-aarch64/models/oxford-s1.ccvpe")
fi
echo "aarch64 cross build and seeded models: $((SECONDS - start)) s"
# Idle OpenMP workers sleep instead of spinning: emulated spinning costs the
# other thread its core.
export OMP_WAIT_POLICY=passive
failed=0
filter='layers:*,gemm*,matching*,[weights],[npy],[pose],[family],tensor storage keeps*,csv:*,atomic file:*'
start=$SECONDS
if out=$("${emu[@]}" build-aarch64/tests/ccvpe_tests "$filter" 2>&1); then
  echo "aarch64 unit tests: $(echo "$out" | tail -n 1) ($((SECONDS - start)) s)"
else
  echo "$out" | tail -n 60
  echo "aarch64 unit tests: FAILED ($((SECONDS - start)) s)"
  failed=1
fi
for c in "${cases[@]}"; do
  [ -n "$c" ] || continue
  start=$SECONDS
  if "${emu[@]}" build-aarch64/ccvpe-golden-case --case "${c%%:*}" --model "${c#*:}" --threads "$jobs"; then
    echo "aarch64 case ${c%%:*}: ok ($((SECONDS - start)) s)"
  else
    echo "aarch64 case ${c%%:*}: FAILED ($((SECONDS - start)) s)"
    failed=1
  fi
done
exit $failed
