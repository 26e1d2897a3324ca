#!/usr/bin/env bash
# The default (portable) build on emulated older x86-64 CPUs, with qemu-user
# (Debian's qemu-user), which traps instructions the CPU model lacks:
#   -cpu Haswell  (AVX2 + FMA, no AVX-512: the avx2 kernels): the VIGOR golden
#                 case's decoder stages against the golden tensors, then one
#                 estimate end to end from the PNGs;
#   -cpu Nehalem  (SSE4.2, no AVX: the baseline kernels): one estimate end to end.
# Each emulated estimate must give the native run's arg-max cell and, to 1e-6,
# its heading and probability at the same level (CCVPE_ISA forced natively).
# Usage: tests/run-emulated.sh [BUILD_DIR]   (default: build; needs build/models)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-$root/build}
command -v qemu-x86_64 >/dev/null || { echo "run-emulated.sh: qemu-x86_64 not found (apt-get install qemu-user)" >&2; exit 2; }
model=$build/models/vigor-s1.ccvpe
ground=$root/tests/data/golden/vigor-pano/ground.png
aerial=$root/tests/data/golden/vigor-pano/aerial.png
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# ccvpe estimate caches packed weights (default ~/.cache/ccvpe, 220 MB a
# model and kernel level): here in the build tree, beside ctest's.
export CCVPE_WEIGHT_CACHE=${CCVPE_WEIGHT_CACHE:-$build/weight-cache}
# qemu warns about CPUID bits TCG does not model; those lines are dropped.
emulate() { local cpu=$1; shift; qemu-x86_64 -cpu "$cpu" "$@" 2> >(grep -v "TCG doesn't support" >&2); }

compare() {  # compare NATIVE.json EMULATED.json LABEL
  "${PYTHON:-python3}" - "$1" "$2" "$3" <<'PY'
import json, sys
a, b, label = json.load(open(sys.argv[1])), json.load(open(sys.argv[2])), sys.argv[3]
ok = a["map_cell"] == b["map_cell"] and abs(a["heading_deg"] - b["heading_deg"]) <= 1e-6 * 360 \
    and abs(a["probability"] - b["probability"]) <= 1e-6 * max(a["probability"], 1e-30)
print(f"{label}: cell {b['map_cell']} heading {b['heading_deg']:.6f} probability {b['probability']:.6g}"
      f" (native {a['map_cell']} {a['heading_deg']:.6f} {a['probability']:.6g}) {'ok' if ok else 'MISMATCH'}")
sys.exit(0 if ok else 1)
PY
}

status=0
for pair in Haswell:avx2 Nehalem:baseline; do
  cpu=${pair%%:*} level=${pair##*:}
  CCVPE_ISA=$level "$build/ccvpe" estimate --model "$model" --ground "$ground" --aerial "$aerial" --threads 2 \
    --json "$work/native-$level.json" >/dev/null
  emulate "$cpu" "$build/ccvpe" info > "$work/info-$cpu.json"
  grep -q "\"isa\": \"$level\"" "$work/info-$cpu.json" || { echo "-cpu $cpu: expected the $level kernels:"; cat "$work/info-$cpu.json"; status=1; }
  if [ "$cpu" = Haswell ]; then
    emulate "$cpu" "$build/tests/ccvpe_tests" "golden: vigor-pano decoders*" || status=1
  fi
  emulate "$cpu" "$build/ccvpe" estimate --model "$model" --ground "$ground" --aerial "$aerial" --threads 2 \
    --json "$work/emulated-$level.json" >/dev/null || status=1
  compare "$work/native-$level.json" "$work/emulated-$level.json" "qemu -cpu $cpu ($level)" || status=1
done
exit $status
