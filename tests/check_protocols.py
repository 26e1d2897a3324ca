#!/usr/bin/env python3
"""The paper's test protocols, end to end (ctest `protocols`):

    check_protocols.py CCVPE_CLI MODELS_DIR SOURCE_DIR

On the fake VIGOR, KITTI and Oxford RobotCar trees of tests/data/protocol
(tests/support/make_protocol_fixtures.py)
ccvpe-lists + ccvpe eval + ccvpe eval-report --protocol reference must give,
pair by pair, the ground-truth and predicted cells the authors' own test
scripts gave on the same files with the same seeded weights
(tests/data/protocol/expected.json, written once by
tests/support/pin_protocol_reference.py), each pair's errors within 0.005 m
and 0.5 deg, and the mean and median errors within 0.005 m and 0.05 deg. Python 3 standard library only.
"""
import json
import os
import subprocess
import sys
import tempfile

CLI, MODELS, SRC = sys.argv[1:4]
DATA = os.path.join(SRC, 'tests', 'data', 'protocol')
LISTS = [sys.executable, os.path.join(SRC, 'tools', 'ccvpe-lists')]
EXPECTED = json.load(open(os.path.join(DATA, 'expected.json')))
failures = []


def run(cmd, ok=True):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if ok and p.returncode != 0:
        sys.exit('FAILED: %s\n%s%s' % (' '.join(map(str, cmd)), p.stdout, p.stderr))
    return p


def check(what, got, want, tol):
    if not abs(got - want) <= tol:
        failures.append('%s: %.9g, the authors\' script %.9g (tolerance %g)' % (what, got, want, tol))


def compare(name, report, expected, keys):
    got, want = report['pairs'], expected['pairs']
    if len(got) != len(want):
        failures.append('%s: %d pairs, the authors\' script %d' % (name, len(got), len(want)))
        return
    for k, (g, w) in enumerate(zip(got, want)):
        for cell in ('gt_cell', 'pred_cell'):
            if g[cell] != w[cell]:
                failures.append('%s pair %d (%s): %s %s, the authors\' script %s' % (name, k, g['id'], cell, g[cell], w[cell]))
        check('%s pair %d localization_m' % (name, k), g['localization_m'], w['localization_m'], 0.005)
        # a pair's angle carries the network's float32 differences (cos, sin within 1e-3 of the
        # authors', tests/data/golden/README.md): 0.5 deg; the means and medians hold 0.05
        check('%s pair %d orientation_deg' % (name, k), g['orientation_deg'], w['orientation_deg'], 0.5)
    for key in keys:
        tol = 0.05 if key.endswith('deg') else 0.005
        for stat in ('mean', 'median'):
            check('%s %s.%s' % (name, key, stat), report[key][stat], expected[key][stat], tol)
    if report['protocol'] != 'reference':
        failures.append('%s: protocol %r' % (name, report['protocol']))


def evaluate(tmp, name, model, lists_args):
    pairs = os.path.join(tmp, name + '.csv')
    run(LISTS + lists_args + ['--out', pairs])
    results = os.path.join(tmp, name + '.jsonl')
    run([CLI, 'eval', '--model', os.path.join(MODELS, model), '--pairs', pairs, '--out', results, '--threads', 2])
    report = os.path.join(tmp, name + '-reference.json')
    run([CLI, 'eval-report', results, '--protocol', 'reference', '--json', report])
    return pairs, results, json.load(open(report))


with tempfile.TemporaryDirectory() as tmp:
    vigor = os.path.join(DATA, 'VIGOR')
    pairs, results, report = evaluate(tmp, 'vigor', 'vigor-s1.ccvpe', [
        'vigor', vigor, '--area', 'crossarea', '--subset', 'test', '--labels', os.path.join(vigor, 'splits_new'),
        '--orientation-test', os.path.join(vigor, 'crossarea_orientation_test.npy')])
    compare('VIGOR crossarea', report, EXPECTED['vigor_crossarea'], ['localization_m', 'orientation_deg'])
    if report['lateral_m'] is not None:
        failures.append('VIGOR: lateral_m should be null (the VIGOR loop has none)')
    # the project's own metrics of the same results stay as they were
    project = json.loads(run([CLI, 'eval-report', results, '--json', '-']).stdout)
    if project['protocol'] != 'project' or not isinstance(project['pairs'], int) or 'ranking' not in project:
        failures.append('eval-report without --protocol: %r' % {k: project.get(k) for k in ('protocol', 'pairs')})
    # --plot (Fig. 8) is the project protocol's; results without ref_* columns name the missing block
    p = run([CLI, 'eval-report', results, '--protocol', 'reference', '--plot', os.path.join(tmp, 'p.png')], ok=False)
    if p.returncode == 0:
        failures.append('eval-report --protocol reference --plot was accepted')
    plain = os.path.join(tmp, 'plain.csv')
    with open(pairs) as f, open(plain, 'w') as g:
        rows = [l for l in f if not l.startswith('#')]
        header = rows[0].rstrip('\n').split(',')
        keep = [i for i, h in enumerate(header) if not h.startswith('ref_')]
        for l in rows:
            cells = l.rstrip('\n').split(',')
            g.write(','.join(cells[i] for i in keep) + '\n')
    run([CLI, 'eval', '--model', os.path.join(MODELS, 'vigor-s1.ccvpe'), '--pairs', plain, '--out',
         os.path.join(tmp, 'plain.jsonl'), '--threads', 2])
    p = run([CLI, 'eval-report', os.path.join(tmp, 'plain.jsonl'), '--protocol', 'reference'], ok=False)
    if p.returncode == 0 or "no 'reference' block" not in p.stderr or 'plain.jsonl:2' not in p.stderr:
        failures.append('reference protocol on results without ref_*: rc %d, %s' % (p.returncode, p.stderr.strip()))
    # a list with VIGOR's roll is refused with another family's model
    p = run([CLI, 'eval', '--model', os.path.join(MODELS, 'kitti-s1.ccvpe'), '--pairs', pairs, '--out',
             os.path.join(tmp, 'wrong.jsonl')], ok=False)
    if p.returncode == 0 or 'ground_roll_deg' not in p.stderr or 'kitti' not in p.stderr:
        failures.append('a VIGOR roll list with the KITTI model: rc %d, %s' % (p.returncode, p.stderr.strip()))

    kitti = os.path.join(DATA, 'KITTI')
    for rng in (180, 10):
        name = 'kitti%d' % rng
        pairs, results, report = evaluate(tmp, name, 'kitti-s1.ccvpe', [
            'kitti', kitti, '--split-file', os.path.join(kitti, 'test1_files.txt'), '--rotation-range', rng])
        compare('KITTI rotation range %d' % rng, report, EXPECTED['kitti_rotation_range_%d' % rng],
                ['localization_m', 'orientation_deg', 'lateral_m', 'longitudinal_m'])
    p = run([CLI, 'eval', '--model', os.path.join(MODELS, 'vigor-s1.ccvpe'), '--pairs', pairs, '--out',
             os.path.join(tmp, 'wrong.jsonl')], ok=False)
    if p.returncode == 0 or 'kitti_*' not in p.stderr:
        failures.append('a KITTI test list with the VIGOR model: rc %d, %s' % (p.returncode, p.stderr.strip()))

    oxford = os.path.join(DATA, 'Oxford')
    pairs, results, report = evaluate(tmp, 'oxford', 'oxford-s1.ccvpe', [
        'oxford', oxford, '--split', 'test', '--traversal', 1])
    compare('Oxford test 1', report, EXPECTED['oxford_test'],
            ['localization_m', 'orientation_deg', 'lateral_m', 'longitudinal_m'])

for f in failures:
    print('FAILED: ' + f)
print('%d failures' % len(failures))
sys.exit(1 if failures else 0)
