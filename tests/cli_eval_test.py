#!/usr/bin/env python3
"""End-to-end tests of `ccvpe eval` and `ccvpe eval-report` (standard library only).

    cli_eval_test.py CCVPE_BINARY MODELS_DIR DATA_DIR

The pairs are the golden VIGOR case (tests/data/golden/vigor-pano) with
invented ground truth. With the seeded model its estimate is the arg-max cell
(119, 258) of the 640 px aerial image, i.e. pixel ((258 + 0.5) * 1.25,
(119 + 0.5) * 1.25) = (323.125, 149.375), heading 360 - 108.7736 deg, and
probability 9.541e-6 (the golden case's reference_decode, as in cli_test.py).
"""
import json
import math
import os
import shutil
import struct
import sys
import tempfile
import unittest

import cli_common
from cli_common import AERIAL, DATA, GROUND, VIGOR
EVAL_DATA = os.path.join(DATA, 'eval')

PRED_U, PRED_V = 258.5 * 1.25, 119.5 * 1.25
PRED_HEADING = 360 - 108.7736
PRED_P = 9.541e-6


def run(*args, cwd='/'):  # from / so that paths resolve against the CSV's folder, not the caller's
    return cli_common.run(*args, cwd=cwd)


def read_jsonl(path):
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def expected_errors(du_px, dv_px, gt_heading_deg, mpp):
    """pred - gt offset in pixels -> (loc, lateral, longitudinal) metres, by rotating
    the offset into the frame of the true heading (x' along it, y' across)."""
    h = math.radians(gt_heading_deg)
    # image axes: u right, v down; heading clockwise from up = direction (sin h, -cos h)
    x, y = du_px * mpp, dv_px * mpp
    along = x * math.sin(h) - y * math.cos(h)
    across = x * math.cos(h) + y * math.sin(h)
    return math.hypot(x, y), abs(across), abs(along)


class Eval(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp()
        d = cls.dir
        g, a = os.path.relpath(GROUND, d), os.path.relpath(AERIAL, d)  # relative to the CSV's folder
        # 0: full aerial, gt 20 px left of and 15 px below the estimate's pixel... (pred - gt = (-20, +15) px)
        # 1: a 512 px window of the aerial image, with a per-pair heading prior
        # 2: full aerial again (its encoding is reused within shard 0/2), gt = the estimate
        # 3: full aerial, far gt, heading 90, 0.2 m/px
        cls.rows = [
            ('offset', g, a, PRED_U + 20, PRED_V - 15, 0, 0.1, '', '', '', '', ''),
            ('window', g, a, 100, 100, 45, 0.1, 90, 30, 64, 64, 512),
            ('exact', g, a, PRED_U, PRED_V, PRED_HEADING, 0.1, '', '', '', '', ''),
            ('far', g, a, 600, 40, 90, 0.2, '', '', '', '', ''),
        ]
        cls.pairs = os.path.join(d, 'pairs.csv')
        with open(cls.pairs, 'w') as f:
            f.write('# invented ground truth for the golden VIGOR pair\n')
            f.write('id,ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel,heading_prior_deg,'
                    'prior_halfwidth_deg,aerial_x,aerial_y,aerial_size\n')
            for r in cls.rows:
                f.write(','.join(str(v) for v in r) + '\n')
        cls.out = []
        cls.stdout = []
        for i in range(2):
            out = os.path.join(d, 'results-%d.jsonl' % i)
            rc, stdout, stderr = run('eval', '--model', VIGOR, '--pairs', cls.pairs, '--shard', '%d/2' % i,
                                     '--threads', '2', '--out', out)
            assert rc == 0, stderr
            assert stderr == '', stderr  # no progress bar when stderr is not a terminal
            cls.out.append(out)
            cls.stdout.append(stdout)
        cls.listing = sorted(os.listdir(d))

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.dir)

    def lines(self):
        return [read_jsonl(p) for p in self.out]

    def test_shards_and_header(self):
        (h0, *p0), (h1, *p1) = self.lines()
        self.assertEqual([p['index'] for p in p0], [0, 2])
        self.assertEqual([p['index'] for p in p1], [1, 3])
        for h, i in ((h0, 0), (h1, 1)):
            self.assertEqual(h['ccvpe_eval_results'], 1)
            self.assertEqual(h['pairs_rows'], 4)
            self.assertEqual(h['shard'], {'index': i, 'count': 2})
            self.assertEqual(h['model_name'], 'vigor-s1.ccvpe')
            self.assertEqual(h['family'], 'vigor')
            self.assertEqual(h['model_bytes'], os.path.getsize(VIGOR))
            self.assertEqual(h['shard_pairs'], 2)
        self.assertEqual(h0['pairs_fnv1a64'], h1['pairs_fnv1a64'])
        # shard 0: rows 0 and 2 share the aerial image and window -> one encoding
        self.assertIn('2 of 4 pairs (shard 0/2), 1 aerial encodings', self.stdout[0])
        self.assertIn('2 of 4 pairs (shard 1/2), 2 aerial encodings', self.stdout[1])
        self.assertEqual(self.listing, ['pairs.csv', 'results-0.jsonl', 'results-1.jsonl'])  # no temporaries

    def test_pair_records(self):
        (_, offset, exact), (_, window, far) = self.lines()
        for p, row in ((offset, 0), (window, 1), (exact, 2), (far, 3)):
            self.assertEqual(p['id'], self.rows[row][0])
            self.assertEqual(p['line'], row + 3)  # comment, header, then the rows
            self.assertEqual(p['ground'], self.rows[row][1])
            for key in ('prediction', 'gt', 'errors', 'probability_at_gt', 'confidence', 'metres_per_pixel'):
                self.assertIn(key, p)
        for p in (offset, exact, far):  # the full aerial image: the golden estimate
            self.assertEqual((p['prediction']['row'], p['prediction']['col']), (119, 258))
            self.assertAlmostEqual(p['prediction']['u'], PRED_U, places=6)
            self.assertAlmostEqual(p['prediction']['v'], PRED_V, places=6)
            self.assertAlmostEqual(p['prediction']['heading_deg'], PRED_HEADING, delta=0.05)
            self.assertAlmostEqual(p['confidence'], PRED_P, delta=1e-8)
            self.assertIsNone(p['window'])
            self.assertIsNone(p['heading_prior'])
            self.assertEqual(p['aerial_size'], {'width': 640, 'height': 640})

        e = offset['errors']
        loc, lat, lon = expected_errors(-20, 15, 0, 0.1)
        self.assertAlmostEqual(loc, 2.5)
        self.assertAlmostEqual(e['localization_m'], 2.5, places=9)
        self.assertAlmostEqual(e['lateral_m'], 2.0, places=9)
        self.assertAlmostEqual(e['longitudinal_m'], 1.5, places=9)
        self.assertAlmostEqual(e['orientation_deg'], 360 - PRED_HEADING, delta=0.05)  # 108.77
        # gt cell: floor(343.125 * 512 / 640) = 274, floor(134.375 * 0.8) = 107
        self.assertEqual((offset['gt']['row'], offset['gt']['col']), (107, 274))
        self.assertLess(offset['probability_at_gt'], offset['confidence'])

        e = exact['errors']
        self.assertEqual(e['localization_m'], 0)
        self.assertLess(e['orientation_deg'], 0.05)
        self.assertEqual((exact['gt']['row'], exact['gt']['col']), (119, 258))
        self.assertEqual(exact['probability_at_gt'], exact['confidence'])  # the arg-max cell itself

        loc, lat, lon = expected_errors(PRED_U - 600, PRED_V - 40, 90, 0.2)
        e = far['errors']
        self.assertAlmostEqual(e['localization_m'], loc, places=6)
        self.assertAlmostEqual(e['lateral_m'], lat, places=6)    # = 21.875, the v offset
        self.assertAlmostEqual(e['longitudinal_m'], lon, places=6)  # = 55.375, the u offset
        self.assertAlmostEqual(lat, 21.875)

        self.assertEqual(window['window'], {'x': 64, 'y': 64, 'size': 512})
        self.assertEqual(window['aerial_size'], {'width': 512, 'height': 512})
        self.assertEqual(window['heading_prior'], {'heading_deg': 90, 'halfwidth_deg': 30})
        # a 512 window on the 512 grid: cell (i, j) has its centre at pixel (j + 0.5, i + 0.5)
        self.assertEqual(window['prediction']['u'], window['prediction']['col'] + 0.5)
        self.assertEqual(window['prediction']['v'], window['prediction']['row'] + 0.5)
        self.assertEqual((window['gt']['row'], window['gt']['col']), (100, 100))

    def test_report_merges_shards(self):
        d = tempfile.mkdtemp(dir=self.dir)
        js, png = os.path.join(d, 'metrics.json'), os.path.join(d, 'fig8.png')
        rc, stdout, stderr = run('eval-report', *self.out, '--json', js, '--plot', png)
        self.assertEqual(rc, 0, stderr)
        self.assertIn('pairs: 4 of 4 in 2 result file(s)', stdout)
        self.assertIn('missing: none', stdout)
        with open(js) as f:
            m = json.load(f)
        pairs = [p for lines in self.lines() for p in lines[1:]]
        locs = sorted(p['errors']['localization_m'] for p in pairs)
        self.assertEqual(m['pairs'], 4)
        self.assertEqual(m['missing'], [])
        self.assertAlmostEqual(m['localization_m']['mean'], sum(locs) / 4, places=9)
        self.assertAlmostEqual(m['localization_m']['median'], (locs[1] + locs[2]) / 2, places=9)
        self.assertAlmostEqual(m['localization_m']['share_below']['1m'], sum(v < 1 for v in locs) / 4)
        self.assertEqual([r['percent'] for r in m['ranking']], list(range(10, 101, 10)))
        self.assertEqual(m['ranking'][-1]['pairs'], 4)
        with open(png, 'rb') as f:
            head = f.read(24)
        self.assertEqual(head[:8], b'\x89PNG\r\n\x1a\n')
        self.assertEqual(struct.unpack('>II', head[16:24]), (960, 400))
        self.assertEqual(sorted(os.listdir(d)), ['fig8.png', 'metrics.json'])

    def test_report_names_missing_pairs(self):
        rc, stdout, stderr = run('eval-report', self.out[0])
        self.assertEqual(rc, 0, stderr)
        self.assertIn('pairs: 2 of 4 in 1 result file(s)', stdout)
        self.assertIn('missing: 2 pair(s), index 1, 3', stdout)

    def test_report_refuses_duplicates_and_foreign_shards(self):
        rc, _, stderr = run('eval-report', self.out[0], self.out[0])
        self.assertEqual(rc, 1)
        self.assertIn('ccvpe: error: %s:2: pair 0 is also in %s:2' % (self.out[0], self.out[0]), stderr)

        d = tempfile.mkdtemp(dir=self.dir)
        with open(self.out[1]) as f:
            header, *rest = f.read().splitlines(keepends=True)
        for key, value, what in (('pairs_fnv1a64', '0000000000000000', 'pair list'),
                                 ('pairs_rows', 5, 'pair list'),
                                 ('model_name', 'other.ccvpe', 'model'),
                                 ('family', 'kitti', 'model')):
            h = json.loads(header)
            h[key] = value
            other = os.path.join(d, 'other.jsonl')
            with open(other, 'w') as f:
                f.write(json.dumps(h) + '\n' + ''.join(rest))
            rc, _, stderr = run('eval-report', self.out[0], other)
            self.assertEqual(rc, 1, key)
            self.assertIn('results of another %s than %s' % (what, self.out[0]), stderr)
            self.assertIn("'%s' differs" % key, stderr)

        bad = os.path.join(d, 'bad.jsonl')
        with open(bad, 'w') as f:
            f.write(header + '{"index": 1, "errors": {}}\n')
        rc, _, stderr = run('eval-report', bad)
        self.assertEqual(rc, 1)
        self.assertIn("%s:2: no field 'localization_m'" % bad, stderr)
        with open(bad, 'w') as f:
            f.write(header + rest[0].replace('"index":1', '"index":2'))
        rc, _, stderr = run('eval-report', bad)
        self.assertEqual(rc, 1)
        self.assertIn('%s:2: pair 2 does not belong to shard 1/2' % bad, stderr)
        with open(bad, 'w') as f:
            f.write(''.join(rest))
        rc, _, stderr = run('eval-report', bad)
        self.assertEqual(rc, 1)
        self.assertIn('%s:1: not a ccvpe eval results file' % bad, stderr)

    def test_bad_pair_lists_name_file_and_line(self):
        g, a = '{G}', '{A}'  # replaced by paths relative to each list's folder
        cases = [
            ('ground,aerial,gt_u,gt_v,metres_per_pixel\n%s,%s,1,2,0.1\n' % (g, a),
             "pairs.csv: no column 'gt_heading_deg' in the header"),
            ('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel\n%s,%s,1,2,0,0.1\n%s,%s,x,2,0,0.1\n'
             % (g, a, g, a), "pairs.csv:3: column 'gt_u': 'x' is not a finite number"),
            ('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel\n%s,%s,1,2,0,0\n' % (g, a),
             "pairs.csv:2: column 'metres_per_pixel': 0 is not in (0, 1000] metres"),
            ('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel\n%s,%s,1,2,0,1e308\n' % (g, a),
             "pairs.csv:2: column 'metres_per_pixel': 1e308 is not in (0, 1000] metres"),
            ('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel,heading_prior_deg,prior_halfwidth_deg\n'
             '%s,%s,1,2,0,0.1,30,\n' % (g, a), "pairs.csv:2: give both 'heading_prior_deg'"),
            ('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel,aerial_x,aerial_y,aerial_size\n'
             '%s,%s,1,2,0,0.1,0,0,1.5\n' % (g, a), "pairs.csv:2: column 'aerial_size': 1.5 is not a whole number"),
            ('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel\nmissing.png,%s,1,2,0,0.1\n' % a,
             'pairs.csv:2: '),
            ('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel\n%s,%s,640,2,0,0.1\n' % (g, a),
             'pairs.csv:2: position (640, 2) is outside the 640 x 640 pixel image'),
        ]
        for text, message in cases:
            d = tempfile.mkdtemp(dir=self.dir)
            path = os.path.join(d, 'pairs.csv')
            with open(path, 'w') as f:
                f.write(text.replace(g, os.path.relpath(GROUND, d)).replace(a, os.path.relpath(AERIAL, d)))
            out = os.path.join(d, 'results.jsonl')
            rc, stdout, stderr = run('eval', '--model', VIGOR, '--pairs', path, '--out', out)
            self.assertEqual(rc, 1, text)
            self.assertIn('ccvpe: error: ' + path.replace('pairs.csv', '') + message, stderr)
            self.assertEqual(os.listdir(d), ['pairs.csv'])  # no output, no temporary

    def test_failure_after_some_pairs_leaves_no_output(self):
        d = tempfile.mkdtemp(dir=self.dir)
        g, a = os.path.relpath(GROUND, d), os.path.relpath(AERIAL, d)
        path = os.path.join(d, 'pairs.csv')
        with open(path, 'w') as f:
            f.write('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel,aerial_x,aerial_y,aerial_size\n'
                    '%s,%s,1,2,0,0.1,,,\n%s,%s,1,2,0,0.1,200,0,512\n' % (g, a, g, a))
        out = os.path.join(d, 'results.jsonl')
        with open(out, 'w') as f:
            f.write('old\n')
        rc, _, stderr = run('eval', '--model', VIGOR, '--pairs', path, '--out', out)
        self.assertEqual(rc, 1)
        self.assertIn('%s:3: aerial window x 200, y 0, size 512 does not fit' % path, stderr)
        self.assertEqual(sorted(os.listdir(d)), ['pairs.csv', 'results.jsonl'])
        with open(out) as f:
            self.assertEqual(f.read(), 'old\n')  # the old file is untouched

    def test_usage_errors(self):
        for shard in ('2/2', '1', '-1/2', '0/0', 'a/b'):
            rc, _, stderr = run('eval', '--model', VIGOR, '--pairs', self.pairs, '--out', '/tmp/x.jsonl',
                                '--shard', shard)
            self.assertEqual(rc, 2, shard)
            self.assertIn('--shard', stderr)
        rc, _, _ = run('eval', '--model', VIGOR, '--pairs', self.pairs)
        self.assertEqual(rc, 2)
        rc, _, _ = run('eval-report')
        self.assertEqual(rc, 2)


class NothingLost(unittest.TestCase):
    """A day's run is never lost to its last row: what a header tells is checked before the model loads, a
    failure later keeps the finished pairs in OUT.partial for --resume, and --keep-going records a pair's error."""

    def setUp(self):
        self.d = tempfile.mkdtemp()
        self.corrupt = os.path.join(self.d, 'corrupt.png')
        with open(GROUND, 'rb') as f:
            good = f.read()
        with open(self.corrupt, 'wb') as f:  # a valid PNG header over a body of garbage: only decoding finds it
            f.write(good[:64] + bytes(range(256)) * 64)
        self.out = os.path.join(self.d, 'results.jsonl')

    def tearDown(self):
        shutil.rmtree(self.d)

    def write_pairs(self, grounds):
        path = os.path.join(self.d, 'pairs.csv')
        with open(path, 'w') as f:
            f.write('ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel\n')
            for k, g in enumerate(grounds):
                f.write('%s,%s,%r,%r,%d,0.1\n' % (g, AERIAL, 300.0 + k, 150.0, 10 * k))
        return path

    def eval(self, pairs, *extra):
        return run('eval', '--model', VIGOR, '--pairs', pairs, '--out', self.out, '--threads', '2', *extra)

    def pair_lines(self, path):
        return {j['index']: {k: v for k, v in j.items() if k != 'seconds'} for j in read_jsonl(path)[1:]}

    def test_a_bad_last_row_is_found_before_the_model_loads(self):
        for last, message in ((os.path.join(self.d, 'missing.png'), 'missing.png'),
                              (os.path.join(self.d, 'notes.txt'), 'notes.txt')):
            with open(os.path.join(self.d, 'notes.txt'), 'w') as f:
                f.write('not an image')
            pairs = self.write_pairs([GROUND] * 3 + [last])
            rc, _, stderr = self.eval(pairs)
            self.assertEqual(rc, 1, stderr)
            self.assertIn('pairs.csv:5: ', stderr)
            self.assertIn(message, stderr)
            self.assertEqual(sorted(os.listdir(self.d)), ['corrupt.png', 'notes.txt', 'pairs.csv'])  # no output

    def test_a_failure_keeps_the_finished_pairs_and_resume_goes_on(self):
        want = self.pair_lines(self.out) if self.eval(self.write_pairs([GROUND] * 4))[0] == 0 else None
        self.assertEqual(sorted(want), [0, 1, 2, 3])
        os.remove(self.out)
        pairs = self.write_pairs([GROUND, GROUND, self.corrupt, GROUND])
        rc, _, stderr = self.eval(pairs)
        self.assertEqual(rc, 1)
        self.assertIn('pairs.csv:4: ', stderr)
        self.assertIn('corrupt.png', stderr)
        self.assertIn('2 pairs done are in %s.partial: --resume' % self.out, stderr)
        self.assertFalse(os.path.exists(self.out))
        self.assertEqual(sorted(self.pair_lines(self.out + '.partial')), [0, 1])
        with open(self.out + '.partial', 'a') as f:
            f.write('{"index": 3, "err')  # a line cut off by a kill: dropped on resume
        shutil.copy(GROUND, self.corrupt)  # the image mended
        rc, stdout, stderr = self.eval(pairs, '--resume')
        self.assertEqual(rc, 0, stderr)
        self.assertIn('2 resumed from', stdout)
        self.assertFalse(os.path.exists(self.out + '.partial'))
        got = self.pair_lines(self.out)
        for k in want:
            self.assertEqual({x: y for x, y in got[k].items() if x != 'ground'},
                             {x: y for x, y in want[k].items() if x != 'ground'})
        rc, _, stderr = run('eval-report', self.out)
        self.assertEqual(rc, 0, stderr)

    def test_resume_refuses_another_evaluation(self):
        pairs = self.write_pairs([GROUND, self.corrupt])
        self.assertEqual(self.eval(pairs)[0], 1)
        rc, _, stderr = run('eval', '--model', VIGOR, '--pairs', pairs, '--out', self.out, '--fov', '90',
                            '--resume')
        self.assertEqual(rc, 1)
        self.assertIn('partial results of another', stderr)

    def test_keep_going_records_the_error_and_goes_on(self):
        pairs = self.write_pairs([GROUND, self.corrupt, GROUND])
        rc, stdout, stderr = self.eval(pairs, '--keep-going')
        self.assertEqual(rc, 0, stderr)
        self.assertIn('1 failed', stdout)
        self.assertIn('pairs.csv:3: ', stderr)
        lines = read_jsonl(self.out)[1:]
        self.assertEqual([j['index'] for j in lines], [0, 1, 2])
        self.assertIn('corrupt', lines[1]['error'])
        self.assertEqual(lines[1]['line'], 3)
        report = os.path.join(self.d, 'report.json')
        rc, stdout, stderr = run('eval-report', self.out, '--json', report)
        self.assertEqual(rc, 0, stderr)
        with open(report) as f:
            j = json.load(f)
        self.assertEqual((j['pairs'], j['failed'], j['missing']), (2, [1], []))
        rc, stdout, _ = run('eval-report', self.out)
        self.assertIn('failed in eval (--keep-going): 1 pair(s), index 1', stdout)


class FixedReport(unittest.TestCase):
    def test_committed_results_give_the_committed_report(self):
        # tests/data/eval/results.jsonl: 12 hand-written pairs of a 13-row list (row 5 missing);
        # report.expected.txt: the hand-computed report, compared in full.
        rc, stdout, stderr = run('eval-report', 'results.jsonl', cwd=EVAL_DATA)
        self.assertEqual(rc, 0, stderr)
        with open(os.path.join(EVAL_DATA, 'report.expected.txt')) as f:
            expected = f.read()
        self.maxDiff = None
        self.assertEqual(stdout, expected)


if __name__ == '__main__':
    unittest.main(argv=sys.argv[:1])
