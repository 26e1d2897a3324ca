#!/usr/bin/env python3
"""The ODR trap check (src/runtime/kernels/kernels.hpp).

    check_kernel_symbols.py LEVELS NATIVE LIB...

LEVELS is the ';'-separated list of kernel levels the build compiled. In the
static libraries LIB:
- each kernels.cpp.o member (one per level) defines global symbols only inside
  its own namespace ccvpe::kernels::<level>:: , so no inline or template
  instantiation it holds can replace the one other code links to;
- unless NATIVE is ON, no other member holds an AVX or AVX-512 instruction
  (a ymm or zmm register), so the code outside the kernels runs on a baseline
  x86-64 CPU.
Exits 1 naming the member and symbol or instruction at fault.
"""
import re
import subprocess
import sys


def members(lib):
    out = subprocess.run(["ar", "t", lib], check=True, capture_output=True, text=True).stdout
    return out.split()


def nm_by_member(lib):
    out = subprocess.run(["nm", "-C", "--defined-only", lib], check=True, capture_output=True, text=True).stdout
    result, current = [], None
    for line in out.splitlines():
        if line.endswith(".o:"):
            current = {"name": line[:-1], "symbols": []}
            result.append(current)
        elif current is not None and line.strip():
            parts = line.split(None, 2)
            if len(parts) == 3:
                current["symbols"].append((parts[1], parts[2]))
    return result


def main():
    levels = [l for l in re.split(r"[;,]", sys.argv[1]) if l]
    native = sys.argv[2].upper() in ("ON", "1", "TRUE", "YES")
    libs = sys.argv[3:]
    failures = []
    seen = []
    for lib in libs:
        for m in nm_by_member(lib):
            if m["name"] != "kernels.cpp.o":
                continue
            globals_ = [(t, s) for t, s in m["symbols"] if t.isupper() or t in "uvw"]
            spaces = {re.match(r"ccvpe::kernels::(\w+)::", s).group(1) if s.startswith("ccvpe::kernels::") else None
                      for _, s in globals_}
            if None in spaces or len(spaces) != 1:
                bad = [s for _, s in globals_ if not s.startswith("ccvpe::kernels::")]
                failures.append(f"{lib}({m['name']}): global symbol outside ccvpe::kernels::<level>:: : {bad[:3]}")
                continue
            seen.append(spaces.pop())
    if sorted(seen) != sorted(levels):
        failures.append(f"kernel objects found for levels {sorted(seen)}, the build has {sorted(levels)}")
    if not native:
        for lib in libs:
            dis = subprocess.run(["objdump", "-d", "--no-show-raw-insn", lib], check=True, capture_output=True,
                                 text=True).stdout
            member = None
            for line in dis.splitlines():
                if line.startswith("In archive") or line.endswith("file format elf64-x86-64"):
                    member = line.split(":")[0].split("(")[-1].rstrip(")")
                    continue
                if member and member != "kernels.cpp.o" and re.search(r"%[yz]mm\d", line):
                    failures.append(f"{lib}({member}): AVX instruction outside the kernels: {line.strip()}")
                    break
    for f in failures:
        print("FAIL:", f)
    print(f"kernel levels {sorted(seen)}; {len(failures)} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
