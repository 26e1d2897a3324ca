#!/usr/bin/env python3
"""Two ccvpe builds side by side: interleaved rounds of `ccvpe bench`.

    tools/bench_compare.py --this build/ccvpe --other ../prev/build/ccvpe \\
        --model build/models/vigor-s1.ccvpe --ground G.png --aerial A.png \\
        [--threads 1,2] [--isa avx512,avx2] [--rounds 4] [--runs 3]

A VM's speed drifts by 10-30 % within minutes, so figures from different
runs do not compare; here every round runs each build once per thread
count and kernel level (CCVPE_ISA), alternating which goes first. Each
bench call reports the median of --runs estimates; the table gives the
median of the rounds and their range, and --target T:MS (e.g. 2:95) says
whether this build's medians met a time in every round. Standard library
only; both builds share one weight cache directory per ISA level.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile


def bench(binary, args, threads, isa, cache, out):
    env = dict(os.environ, CCVPE_ISA=isa, CCVPE_WEIGHT_CACHE=cache)
    cmd = [binary, 'bench', '--model', args.model, '--ground', args.ground, '--aerial', args.aerial,
           '--threads', str(threads), '--runs', str(args.runs), '--one-shot', '0', '--json', out]
    r = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        sys.exit('bench_compare: %s failed (%d): %s' % (' '.join(cmd), r.returncode, r.stderr.strip()))
    with open(out) as f:
        j = json.load(f)
    # peak_rss_mb (MiB, the whole bench) is in every release's JSON; the estimates' own peak only in newer ones.
    est = j.get('estimate_peak_rss_bytes')
    return j['median_s']['estimate'] * 1e3, (j['peak_rss_mb'], est / 2**20 if est else None)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--this', required=True, help='ccvpe binary of this build')
    p.add_argument('--other', required=True, help='ccvpe binary to compare with (e.g. the previous release)')
    p.add_argument('--model', required=True)
    p.add_argument('--ground', required=True)
    p.add_argument('--aerial', required=True)
    p.add_argument('--threads', default='1,2')
    p.add_argument('--isa', default='avx512', help='CCVPE_ISA levels, comma-separated')
    p.add_argument('--rounds', type=int, default=4)
    p.add_argument('--runs', type=int, default=3, help='estimates per bench call (their median)')
    p.add_argument('--target', action='append', default=[], metavar='THREADS:MS[:ISA]',
                   help="this build's estimate must take at most MS in every round")
    args = p.parse_args()
    threads = [int(t) for t in args.threads.split(',')]
    isas = args.isa.split(',')
    builds = [('this', args.this), ('other', args.other)]
    times = {}  # (build, isa, threads) -> [ms per round]
    rss = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, 'bench.json')
        for r in range(args.rounds):
            order = builds if r % 2 == 0 else builds[::-1]
            for isa in isas:
                for t in threads:
                    for name, binary in order:
                        ms, mib = bench(binary, args, t, isa, os.path.join(tmp, 'cache-' + name), out)
                        times.setdefault((name, isa, t), []).append(ms)
                        rss.setdefault((name, isa, t), []).append(mib)
            print('round %d/%d done' % (r + 1, args.rounds), file=sys.stderr)
    print('| build | kernels | threads | estimate, median of %d rounds (range) | this / other '
          "| peak RSS of the bench | of its estimates |" % args.rounds)
    print('|---|---|--:|--:|--:|--:|--:|')
    for isa in isas:
        for t in threads:
            for name, _ in builds:
                v = times[(name, isa, t)]
                ratio = statistics.median(v) / statistics.median(times[('other', isa, t)])
                bench_rss = max(b for b, _ in rss[(name, isa, t)])
                est = [e for _, e in rss[(name, isa, t)] if e is not None]
                print('| %s | %s | %d | %.1f ms (%.1f-%.1f) | %s | %.0f MiB | %s |'
                      % (name, isa, t, statistics.median(v), min(v), max(v),
                         '%.3f' % ratio if name == 'this' else '', bench_rss,
                         '%.0f MiB' % max(est) if est else '-'))
    failed = False
    for target in args.target:
        parts = target.split(':')
        t, limit = int(parts[0]), float(parts[1])
        isa = parts[2] if len(parts) > 2 else isas[0]
        v = times.get(('this', isa, t))
        if v is None:
            sys.exit('bench_compare: --target %s: no run at %d threads with %s' % (target, t, isa))
        met = max(v) <= limit
        failed |= not met
        print('target %d thread(s) %s <= %.0f ms: %s (rounds %s)'
              % (t, isa, limit, 'met' if met else 'NOT met', ', '.join('%.1f' % x for x in v)))
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
