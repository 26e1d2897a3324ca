#!/usr/bin/env python3
"""End-to-end tests of the ccvpe command line (standard library only).

    cli_test.py CCVPE_BINARY MODELS_DIR DATA_DIR
"""
import json
import math
import os
import struct
import sys
import tempfile
import unittest

from cli_common import AERIAL, GROUND, KITTI, VIGOR, run


def npy_shape(path):
    with open(path, 'rb') as f:
        assert f.read(6) == b'\x93NUMPY'
        major = f.read(2)[0]
        n = struct.unpack('<H' if major == 1 else '<I', f.read(2 if major == 1 else 4))[0]
        header = f.read(n).decode('latin1')
    assert "'descr': '<f4'" in header and "'fortran_order': False" in header, header
    shape = header[header.index('(') + 1:header.index(')')]
    return tuple(int(v) for v in shape.split(',') if v.strip())


class Estimate(unittest.TestCase):
    def test_json_and_summary(self):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, 'pose.json')
            rc, stdout, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL,
                                     '--threads', '2', '--json', out)
            self.assertEqual(rc, 0, stderr)
            self.assertIn('heading', stdout)
            with open(out) as f:
                j = json.load(f)
            # the golden case's arg-max cell and angle (case.json reference_decode)
            self.assertEqual((j['map_cell']['row'], j['map_cell']['col']), (119, 258))
            self.assertAlmostEqual(j['native_angle_deg'], 108.7736, delta=0.05)
            self.assertAlmostEqual(j['heading_deg'], 360 - 108.7736, delta=0.05)
            self.assertAlmostEqual(j['pixel']['u'], (258 + 0.5) * 640 / 512, places=6)
            self.assertAlmostEqual(j['pixel']['v'], (119 + 0.5) * 640 / 512, places=6)
            self.assertAlmostEqual(j['probability'], 9.541e-6, delta=1e-8)
            self.assertEqual(os.listdir(d), ['pose.json'])  # no temporary left

    def test_dump(self):
        with tempfile.TemporaryDirectory() as d:
            rc, _, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL,
                                '--threads', '2', '--dump', d)
            self.assertEqual(rc, 0, stderr)
            want = {'logits.npy': (1, 1, 512, 512), 'heatmap.npy': (1, 1, 512, 512),
                    'orientation.npy': (1, 2, 512, 512)}
            for k, n in enumerate([8, 16, 32, 64, 128, 256], 1):
                want['scores%d.npy' % k] = (1, 20, n, n)
            self.assertEqual(sorted(os.listdir(d)), sorted(want))
            for name, shape in want.items():
                self.assertEqual(npy_shape(os.path.join(d, name)), shape, name)

    def test_stdout_json(self):
        rc, stdout, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL,
                                 '--threads', '2', '--json', '-', '--heading-prior', '250', '--prior-halfwidth', '40')
        self.assertEqual(rc, 0, stderr)
        j = json.loads(stdout)
        self.assertEqual(j['heading_prior'], {'heading_deg': 250, 'halfwidth_deg': 40})


class GeoAndHypotheses(unittest.TestCase):
    def test_geo_tile_modes_and_pictures(self):
        with tempfile.TemporaryDirectory() as d:
            out, viz, heat = (os.path.join(d, n) for n in ('pose.json', 'viz.png', 'heat.png'))
            rc, _, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL, '--threads', '2',
                                '--geo-tile', '40.75,-73.99,20', '--top-k', '4', '--refine', '--json', out,
                                '--viz', viz, '--heatmap', heat)
            self.assertEqual(rc, 0, stderr)
            with open(out) as f:
                j = json.load(f)
            # 156543.03392 cos(40.75 deg) / 2^20 m per image pixel, 640/512 image pixels per cell
            mpp = 156543.03392 * math.cos(math.radians(40.75)) / 2 ** 20
            self.assertAlmostEqual(j['geo']['metres_per_pixel'], mpp, delta=mpp * 1e-4)
            self.assertAlmostEqual(j['metres_per_cell'], mpp * 640 / 512, delta=mpp * 1e-4)
            # the estimate (v 149.4) lies above the tile's centre row (320), so north of it
            self.assertGreater(j['geo']['lat'], 40.75)
            self.assertAlmostEqual(j['geo']['heading_true_deg'], j['heading_deg'], places=6)  # tiles are north-up
            self.assertEqual(j['modes'][0]['map_cell'], j['map_cell'])
            self.assertLessEqual(len(j['modes']), 4)
            self.assertTrue(0 < j['confidence'] <= 1)
            self.assertTrue(j['accepted'])
            self.assertGreater(j['uncertainty']['radius95_m'], 0)
            self.assertIn('pixel_refined', j)
            for png in (viz, heat):
                with open(png, 'rb') as f:
                    self.assertEqual(f.read(8), b'\x89PNG\r\n\x1a\n')

    def test_map_crop_around_gnss(self):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, 'pose.json')
            # aerial.png (640 px) as a zoom-19 tile: VIGOR's 72.5 m are 320 px of it
            rc, _, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--map', AERIAL, '--threads', '2',
                                '--geo-tile', '40.75,-73.99,19', '--gnss', '40.75,-73.99', '--json', out)
            self.assertEqual(rc, 0, stderr)
            with open(out) as f:
                j = json.load(f)
            c = j['crop']
            self.assertEqual((c['width'], c['height']), (320, 320))
            self.assertEqual((c['x'], c['y']), (160, 160))
            self.assertFalse(c['shifted'])
            self.assertAlmostEqual(j['map_pixel']['u'], c['x'] + j['pixel']['u'], places=6)
            self.assertAlmostEqual(j['map_pixel']['v'], c['y'] + j['pixel']['v'], places=6)

    def test_gnss_off_the_map(self):
        rc, _, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--map', AERIAL,
                            '--geo-tile', '40.75,-73.99,19', '--gnss', '41.75,-73.99')
        self.assertEqual(rc, 1, stderr)
        self.assertIn('41.75', stderr)

    def test_min_confidence_rejects(self):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, 'pose.json')
            rc, _, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL, '--threads', '2',
                                '--min-confidence', '0.99', '--json', out)
            self.assertEqual(rc, 3, stderr)
            self.assertIn('rejected', stderr)
            with open(out) as f:
                self.assertFalse(json.load(f)['accepted'])


class Errors(unittest.TestCase):
    def assert_fails(self, args, needle, code=1):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, 'pose.json')
            rc, stdout, stderr = run(*args, '--json', out) if args[0] == 'estimate' else run(*args)
            self.assertEqual(rc, code, stderr)
            self.assertIn(needle, stderr)
            if code == 1:
                self.assertEqual(len(stderr.strip().splitlines()), 1, stderr)
                self.assertTrue(stderr.startswith('ccvpe: error: '), stderr)
            self.assertEqual(os.listdir(d), [])  # nothing half-written

    def test_missing_image(self):
        self.assert_fails(['estimate', '--model', VIGOR, '--ground', '/nonexistent.png', '--aerial', AERIAL],
                          '/nonexistent.png')

    def test_not_an_image(self):
        self.assert_fails(['estimate', '--model', VIGOR, '--ground', VIGOR, '--aerial', AERIAL], VIGOR)

    def test_not_a_model(self):
        self.assert_fails(['estimate', '--model', GROUND, '--ground', GROUND, '--aerial', AERIAL], GROUND)

    def test_fov_on_kitti(self):
        self.assert_fails(['estimate', '--model', KITTI, '--ground', GROUND, '--aerial', AERIAL, '--fov', '90'],
                          'VIGOR')

    def test_crop_on_circular_model(self):
        self.assert_fails(['estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL,
                           '--crop-fov', '90'], '--no-circular')

    def test_usage_errors(self):
        self.assert_fails(['estimate', '--model', VIGOR, '--ground', GROUND], '--aerial', code=2)
        self.assert_fails(['estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL, '--fov', '400'],
                          '--fov', code=2)
        self.assert_fails(['estimate', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL,
                           '--prior-halfwidth', '10'], 'heading-prior', code=2)


class Info(unittest.TestCase):
    def test_info(self):
        rc, stdout, stderr = run('info', '--model', KITTI)
        self.assertEqual(rc, 0, stderr)
        j = json.loads(stdout)
        self.assertEqual(j['family'], 'kitti')
        self.assertEqual(j['ground_input'], [256, 1024])
        self.assertEqual(j['orientations'], 16)
        self.assertEqual(j['angle_convention'], 'cw_camera')
        self.assertEqual(j['tensors'], 716)


class Bench(unittest.TestCase):
    def test_json_fields(self):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, 'bench.json')
            rc, stdout, stderr = run('bench', '--model', VIGOR, '--ground', GROUND, '--aerial', AERIAL,
                                     '--threads', '1', '--runs', '1', '--one-shot', '1', '--json', out)
            self.assertEqual(rc, 0, stderr)
            self.assertIn('MiB', stdout)
            with open(out) as f:
                j = json.load(f)
            for key in ('estimate', 'ground_encoder', 'aerial_encoder', 'matching', 'localization_decoder',
                        'orientation_decoder', 'estimate_aerial_reused'):
                self.assertGreater(j['median_s'][key], 0, key)
            for key in ('load_s', 'first_estimate_s', 'one_shot_s'):
                self.assertGreater(j[key], 0, key)
            # RSS: the estimates' peak is the process's at that point, so at most the whole bench's,
            # and above the VIGOR weights' 220 MB; peak_rss_mb is MiB.
            self.assertGreater(j['estimate_peak_rss_bytes'], 220e6)
            self.assertLessEqual(j['estimate_peak_rss_bytes'], j['peak_rss_bytes'])
            self.assertAlmostEqual(j['peak_rss_mb'], j['peak_rss_bytes'] / 2**20, places=3)


if __name__ == '__main__':
    unittest.main(argv=sys.argv[:1], verbosity=2)
