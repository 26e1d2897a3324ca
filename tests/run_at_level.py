#!/usr/bin/env python3
"""run_at_level.py CCVPE LEVEL COMMAND...

Runs COMMAND with CCVPE_ISA=LEVEL (isa.hpp) and exits with its status; exits
77 (ctest: skipped) when `CCVPE info` says this CPU cannot run LEVEL.
"""
import json
import os
import subprocess
import sys


def main():
    ccvpe, level, command = sys.argv[1], sys.argv[2], sys.argv[3:]
    info = json.loads(subprocess.run([ccvpe, "info"], check=True, capture_output=True, text=True).stdout)
    if level not in info["isa_available"]:
        print(f"skipped: this CPU runs {info['isa_available']}, not {level}")
        return 77
    if level == info["isa"]:
        print(f"skipped: {level} is the level the rest of the suite runs at")
        return 77
    env = dict(os.environ, CCVPE_ISA=level)
    return subprocess.run(command, env=env).returncode


if __name__ == "__main__":
    sys.exit(main())
