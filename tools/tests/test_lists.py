#!/usr/bin/env python3
"""Tests of tools/ccvpe-lists (standard library only).

    python3 tools/tests/test_lists.py [-v]

Each test builds a small fake dataset tree in a temporary folder (images are
bare PNG/JPEG headers: the tool only reads their size), runs the tool as a
subprocess and checks the CSVs against values worked out by hand in the test
(the arithmetic is in the comments), or against GeographicLib 2.x
(UTMUPS::Reverse) for the UTM inverse.  With the ccvpe module on PYTHONPATH
(ctest sets it when the module is built) the tool's UTM goes through it, and
UtmSeriesTest checks the tool's fallback series against it.
"""
import csv
import importlib.machinery
import importlib.util
import math
import os
import struct
import subprocess
import sys
import tempfile
import unittest
import zlib
from fractions import Fraction

HERE = os.path.dirname(os.path.abspath(__file__))
TOOL = os.path.join(os.path.dirname(HERE), 'ccvpe-lists')


def write(path, data=b''):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'wb' if isinstance(data, bytes) else 'w') as f:
        f.write(data)


def png(w, h):
    ihdr = struct.pack('>IIBBBBB', w, h, 8, 2, 0, 0, 0)
    return (b'\x89PNG\r\n\x1a\n' + struct.pack('>I', 13) + b'IHDR' + ihdr
            + struct.pack('>I', zlib.crc32(b'IHDR' + ihdr)))


def jpeg(w, h):
    app0 = b'\xff\xe0' + struct.pack('>H', 16) + b'JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00'
    sof0 = b'\xff\xc0' + struct.pack('>HBHHB', 17, 8, h, w, 3) + b'\x01\x22\x00\x02\x11\x01\x03\x11\x01'
    return b'\xff\xd8' + app0 + sof0 + b'\xff\xd9'


def npy_f8(values):
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (%d,), }" % len(values)
    header += ' ' * (63 - (10 + len(header)) % 64) + '\n'
    return (b'\x93NUMPY\x01\x00' + struct.pack('<H', len(header)) + header.encode('latin-1')
            + struct.pack('<%dd' % len(values), *values))


def run(*args):
    return subprocess.run([sys.executable, TOOL] + [str(a) for a in args],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, universal_newlines=True)


def read_csv(path):
    with open(path, newline='') as f:
        lines = [l for l in f if not l.startswith('#')]
    return list(csv.DictReader(lines))


class ListsTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.dir = self.tmp.name

    def tearDown(self):
        self.tmp.cleanup()

    def ok(self, *args):
        r = run(*args)
        self.assertEqual(r.returncode, 0, r.stderr)
        return r

    def fails(self, *args, status=1):
        r = run(*args)
        self.assertEqual(r.returncode, status, r.stdout + r.stderr)
        self.assertEqual(r.stderr.count('\n'), 1, r.stderr)
        self.assertTrue(r.stderr.startswith('ccvpe-lists: error: '), r.stderr)
        return r.stderr

    def close(self, row, key, expected, tol=1e-6):
        self.assertAlmostEqual(float(row[key]), expected, delta=tol, msg='%s: %r' % (key, row))

    def assertResolves(self, csv_path, rel):
        self.assertFalse(os.path.isabs(rel))
        self.assertTrue(os.path.isfile(os.path.join(os.path.dirname(csv_path), rel)), rel)

    def assertNoTemps(self, folder):
        self.assertEqual([f for f in os.listdir(folder) if f.endswith('.tmp')], [])


# ---------------------------------------------------------------------------

SAT = 'satellite_%s.jpg'


class VigorTest(ListsTest):
    def tree(self, labels='splits__corrected', suffix='__corrected'):
        root = os.path.join(self.dir, 'VIGOR')
        # pano, then (aerial, DLAT, DLON) x 4; aerial sizes per city
        lines = {
            'Seattle': [('p_s1.jpg', [('a', 10, -20), ('b', 300, 100), ('c', -330, 0), ('d', 0, 319.5)])],
            'NewYork': [('p_n1.jpg', [('e', -40, 64), ('f', 0, 0), ('g', 0, 0), ('h', 0, 0)])],
            'SanFrancisco': [('p_f1.jpg', [('i', 0, 0), ('j', 0, 0), ('k', 0, 0), ('l', 0, 0)])],
            'Chicago': [('p_c1.jpg', [('m', 1.5, 2.5), ('n', 0, 0), ('o', 0, 0), ('p', 0, 0)])],
        }
        size = {'Seattle': 640, 'NewYork': 320, 'SanFrancisco': 640, 'Chicago': 640}
        for city, entries in lines.items():
            text = ''
            for pano, sats in entries:
                write(os.path.join(root, city, 'panorama', pano), jpeg(2048, 1024))
                fields = [pano]
                for name, dlat, dlon in sats:
                    write(os.path.join(root, city, 'satellite', SAT % name), jpeg(size[city], size[city]))
                    fields += [SAT % name, str(dlat), str(dlon)]
                text += ' '.join(fields) + '\n'
            for base in ('same_area_balanced_test', 'same_area_balanced_train', 'pano_label_balanced'):
                write(os.path.join(root, labels, city, base + suffix + '.txt'), text)
        return root

    def test_samearea_test_positions_scale_and_heading(self):
        root = self.tree()
        out = os.path.join(self.dir, 'lists', 'pairs.csv')
        os.makedirs(os.path.dirname(out))
        self.ok('vigor', root, '--out', out)
        rows = {r['id']: r for r in read_csv(out)}
        self.assertEqual(sorted(rows), ['Chicago/p_c1.jpg', 'NewYork/p_n1.jpg',
                                        'SanFrancisco/p_f1.jpg', 'Seattle/p_s1.jpg'])
        s = rows['Seattle/p_s1.jpg']
        # Seattle, 640 px, DLAT +10, DLON -20: u = 320 - (-20) = 340, v = 320 + 10 = 330
        self.close(s, 'gt_u', 340.0)
        self.close(s, 'gt_v', 330.0)
        self.close(s, 'metres_per_pixel', 0.100817, 1e-12)
        self.close(s, 'gt_heading_deg', 0.0)            # north-aligned panorama, north-up tile
        self.assertEqual(s['ground'], os.path.join('..', 'VIGOR', 'Seattle', 'panorama', 'p_s1.jpg'))
        self.assertEqual(s['aerial'], os.path.join('..', 'VIGOR', 'Seattle', 'satellite', SAT % 'a'))
        self.assertResolves(out, s['ground'])
        self.assertResolves(out, s['aerial'])
        n = rows['NewYork/p_n1.jpg']
        # NewYork, file resized to 320 px: DLAT -40, DLON +64 (640 px units) ->
        # u = 160 - 64 * 320/640 = 128, v = 160 + (-40) * 0.5 = 140; m/px = 0.113248 * 640/320
        self.close(n, 'gt_u', 128.0)
        self.close(n, 'gt_v', 140.0)
        self.close(n, 'metres_per_pixel', 0.226496, 1e-12)
        c = rows['Chicago/p_c1.jpg']
        # Chicago: u = 320 - 2.5 = 317.5, v = 320 + 1.5 = 321.5, m/px 0.111262
        self.close(c, 'gt_u', 317.5)
        self.close(c, 'gt_v', 321.5)
        self.close(c, 'metres_per_pixel', 0.111262, 1e-12)
        self.close(rows['SanFrancisco/p_f1.jpg'], 'metres_per_pixel', 0.118141, 1e-12)
        self.assertNotIn('aerial_x', s)
        with open(out) as f:
            self.assertTrue(f.readline().startswith('# ccvpe-lists vigor '))

    def test_crossarea_ccvpe_names_and_semi_positives(self):
        root = self.tree(labels='splits_new', suffix='')
        out = os.path.join(self.dir, 'cross.csv')
        self.ok('vigor', root, '--area', 'crossarea', '--subset', 'train', '--semi-positives', '--out', out)
        ids = [r['id'] for r in read_csv(out)]
        # train cities NewYork, Seattle; Seattle's semi-positives: b (300, 100) kept,
        # c (DLAT -330) dropped, d (DLON 319.5 < 320) kept; NewYork keeps all four
        self.assertEqual(sorted(ids), sorted(['NewYork/p_n1.jpg', 'NewYork/p_n1.jpg#1', 'NewYork/p_n1.jpg#2',
                                              'NewYork/p_n1.jpg#3', 'Seattle/p_s1.jpg',
                                              'Seattle/p_s1.jpg#1', 'Seattle/p_s1.jpg#3']))
        b = [r for r in read_csv(out) if r['id'] == 'Seattle/p_s1.jpg#1'][0]
        self.close(b, 'gt_u', 220.0)                    # 320 - 100
        self.close(b, 'gt_v', 620.0)                    # 320 + 300
        self.assertTrue(b['aerial'].endswith(SAT % 'b'))
        out2 = os.path.join(self.dir, 'cross_test.csv')
        self.ok('vigor', root, '--area', 'crossarea', '--out', out2)
        self.assertEqual(sorted(r['id'] for r in read_csv(out2)), ['Chicago/p_c1.jpg', 'SanFrancisco/p_f1.jpg'])

    def test_orientation_test_rolls_and_reference_columns(self):
        root = self.tree(labels='splits_new', suffix='')
        npy = os.path.join(self.dir, 'crossarea_orientation_test.npy')
        write(npy, npy_f8([50.90625, 300.0]))
        out = os.path.join(self.dir, 'rolled.csv')
        self.ok('vigor', root, '--area', 'crossarea', '--orientation-test', npy, '--out', out)
        f1, c1 = read_csv(out)    # the loader's order: SanFrancisco, then Chicago
        self.assertEqual((f1['id'], c1['id']), ('SanFrancisco/p_f1.jpg', 'Chicago/p_c1.jpg'))
        self.assertEqual(f1['ground_roll_deg'], '50.90625')
        self.close(f1, 'gt_heading_deg', 360 - 50.90625)    # the rolled centre looks 50.9 deg counter-clockwise
        self.close(c1, 'gt_heading_deg', 60.0)
        self.close(c1, 'ref_angle_deg', 300.0, 1e-9)
        # Chicago's DLAT 1.5, DLON 2.5 on its 640 px image: round(1.2) = 1, round(2.0) = 2
        self.assertEqual((float(c1['ref_label_x0']), float(c1['ref_label_y0'])), (-254.0, -257.0))
        self.close(c1, 'ref_metres_per_pixel', 0.111262, 1e-12)
        write(npy, npy_f8([1.0]))
        self.assertIn('1 rotations', self.fails('vigor', root, '--area', 'crossarea', '--orientation-test', npy,
                                                '--out', out))
        write(npy, npy_f8([1.0, 2.0, 3.0]))
        self.assertIn('3 rotations for the 2 rows', self.fails('vigor', root, '--area', 'crossarea',
                                                               '--orientation-test', npy, '--out', out))
        self.assertIn('--subset test', self.fails('vigor', root, '--subset', 'train', '--orientation-test', npy,
                                                  '--out', out))

    def test_prior_is_seeded_and_contains_the_truth(self):
        root = self.tree()
        a, b, c = (os.path.join(self.dir, n) for n in ('a.csv', 'b.csv', 'c.csv'))
        self.ok('vigor', root, '--prior-halfwidth', 36, '--seed', 5, '--out', a)
        self.ok('vigor', root, '--prior-halfwidth', 36, '--seed', 5, '--out', b)
        self.ok('vigor', root, '--prior-halfwidth', 36, '--seed', 6, '--out', c)
        ra, rb, rc = read_csv(a), read_csv(b), read_csv(c)
        self.assertEqual(ra, rb)
        self.assertNotEqual([r['heading_prior_deg'] for r in ra], [r['heading_prior_deg'] for r in rc])
        for r in ra + rc:
            self.close(r, 'prior_halfwidth_deg', 36.0)
            p = float(r['heading_prior_deg'])
            self.assertTrue(0 <= p < 360)
            self.assertLessEqual(min(p, 360 - p), 36.0)  # truth 0 within +-36

    def test_errors(self):
        root = self.tree()
        out = os.path.join(self.dir, 'pairs.csv')
        write(out, 'old\n')
        seattle = os.path.join(root, 'splits__corrected', 'Seattle', 'same_area_balanced_test__corrected.txt')
        with open(seattle) as f:
            good = f.read()
        write(seattle, good + 'p_s2.jpg x 1 2\n')
        self.assertIn('%s:2: 4 fields, 13 expected' % seattle, self.fails('vigor', root, '--out', out))
        write(seattle, good.replace(' 10 ', ' ten ', 1))
        self.assertIn('%s:1: DLAT1 \'ten\' is not a number' % seattle, self.fails('vigor', root, '--out', out))
        write(seattle, good.replace(' 10 ', ' 500 ', 1))
        self.assertIn('%s:1: the camera' % seattle, self.fails('vigor', root, '--out', out))
        write(seattle, good)
        pano = os.path.join(root, 'Seattle', 'panorama', 'p_s1.jpg')
        os.remove(pano)
        self.assertIn('%s: panorama (%s:1) not found' % (pano, seattle), self.fails('vigor', root, '--out', out))
        write(pano, b'not an image')
        self.assertEqual(run('vigor', root, '--out', out).returncode, 0)   # panoramas are only checked to exist
        write(out, 'old\n')
        sat = os.path.join(root, 'Seattle', 'satellite', SAT % 'a')
        write(sat, b'GIF89a')
        self.assertIn('%s: cannot read the image size' % sat, self.fails('vigor', root, '--out', out))
        write(sat, jpeg(640, 600))
        self.assertIn('is 640 x 600', self.fails('vigor', root, '--out', out))
        os.rename(os.path.join(root, 'splits__corrected'), os.path.join(root, 'splits'))
        self.assertIn('splits__corrected', self.fails('vigor', root, '--out', out))
        self.assertIn('--out', run('vigor', root).stderr)
        self.assertEqual(run('vigor', root).returncode, 2)
        self.assertEqual(run('vigor', root, '--out', out, '--prior-halfwidth', 181).returncode, 2)
        # every failure above left the old list and no temporary file
        with open(out) as f:
            self.assertEqual(f.read(), 'old\n')
        self.assertNoTemps(self.dir)


# ---------------------------------------------------------------------------

KITTI_MPP = 0.19582850865299833   # 156543.03392 * cos(49.015 deg) / 2**18 / 2
DRIVE = '2011_09_26/2011_09_26_drive_0001_sync'


class KittiTest(ListsTest):
    def tree(self, satmap_px=1280):
        root = os.path.join(self.dir, 'KITTI')
        yaws = {'0000000001': '0.0', '0000000002': '1.5707963267948966', '0000000003': '3.141592653589793'}
        for frame, yaw in yaws.items():
            write(os.path.join(root, 'raw_data', DRIVE, 'image_02', 'data', frame + '.png'), png(1242, 375))
            write(os.path.join(root, 'raw_data', DRIVE, 'oxts', 'data', frame + '.txt'),
                  '49.011 8.42 112.9 0.02 -0.01 %s' % yaw + ' 0.1' * 24 + '\n')
            write(os.path.join(root, 'satmap', DRIVE, frame + '.png'), png(satmap_px, satmap_px))
        split = os.path.join(self.dir, 'test1_files.txt')
        write(split, '%s/0000000001.png 0.5 -0.25 0.3\n%s/0000000002.png 0 0 -1\n' % (DRIVE, DRIVE))
        return root, split

    def test_test_split_windows_positions_headings(self):
        root, split = self.tree()
        out = os.path.join(self.dir, 'kitti.csv')
        self.ok('kitti', root, '--split-file', split, '--prior-halfwidth', 10, '--north-up-window', '--out', out)
        r1, r2 = read_csv(out)
        # frame 1: yaw 0 (east). satmap 1280 px, centre (640, 640) = OXTS fix; camera
        # 1.08 m forward (+u), 0.26 m right (+v): 1.08/mpp = 5.515029, 0.26/mpp = 1.327692
        # -> camera (645.515029, 641.327692).  SHIFT_X 0.5, SHIFT_Y -0.25, R 20 m: camera
        # is 10 m ahead of and -5 m left of the window centre -> centre = camera -
        # (10, 5)/mpp = camera - (51.065088, 25.532544) = (594.449942, 615.795148);
        # corner = round(centre - 256) = (338, 360); gt = camera - corner.
        self.assertEqual(r1['id'], DRIVE + '/0000000001.png')
        self.assertEqual((r1['aerial_x'], r1['aerial_y'], r1['aerial_size']), ('338', '360', '512'))
        self.close(r1, 'gt_u', 307.515029)
        self.close(r1, 'gt_v', 281.327692)
        self.close(r1, 'gt_heading_deg', 90.0)          # 90 - yaw: east
        self.close(r1, 'metres_per_pixel', KITTI_MPP, 1e-9)
        self.close(r1, 'heading_prior_deg', 93.0)       # 90 + THETA 0.3 * 10
        self.close(r1, 'prior_halfwidth_deg', 10.0)
        self.assertEqual(r1['ground'], os.path.join('KITTI', 'raw_data', DRIVE, 'image_02', 'data', '0000000001.png'))
        self.assertEqual(r1['aerial'], os.path.join('KITTI', 'satmap', DRIVE, '0000000001.png'))
        # frame 2: yaw pi/2 (north): forward (0, -1), right (1, 0) -> camera
        # (640 + 1.327692, 640 - 5.515029) = (641.327692, 634.484971); no shift, so
        # corner = round(camera - 256) = (385, 378); gt = (256.327692, 256.484971)
        self.assertEqual((r2['aerial_x'], r2['aerial_y']), ('385', '378'))
        self.close(r2, 'gt_u', 256.327692)
        self.close(r2, 'gt_v', 256.484971)
        self.close(r2, 'gt_heading_deg', 0.0)
        self.close(r2, 'heading_prior_deg', 350.0)      # 0 + (-1) * 10, wrapped

    def test_reference_test_aerial_columns(self):
        root, split = self.tree(satmap_px=512)
        out = os.path.join(self.dir, 'ref.csv')
        self.ok('kitti', root, '--split-file', split, '--rotation-range', 10, '--prior-halfwidth', 10, '--out', out)
        r1, r2 = read_csv(out)
        # frame 1: yaw 0, SHIFT_X 0.5, SHIFT_Y -0.25, THETA 0.3: the loader's
        # gt_shift = (-0.5, 0.25), 20 m = 102.130176 px; random_ori = 3 deg
        px = 20 / KITTI_MPP
        self.close(r1, 'kitti_heading_rotation_deg', 0.0, 1e-12)
        self.close(r1, 'kitti_align_dx', 1.08 / KITTI_MPP, 1e-9)
        self.close(r1, 'kitti_align_dy', 0.26 / KITTI_MPP, 1e-9)
        self.close(r1, 'kitti_shift_dx', -0.5 * px, 1e-9)
        self.close(r1, 'kitti_shift_dy', -0.25 * px, 1e-9)
        self.close(r1, 'kitti_test_rotation_deg', 3.0, 1e-12)
        self.assertEqual(r1['kitti_crop_size'], '512')
        self.close(r1, 'gt_heading_deg', 87.0)
        self.close(r1, 'ref_angle_deg', 87.0, 1e-12)
        self.close(r1, 'heading_prior_deg', 90.0)
        # the camera moves by -(shift) = (0.5, 0.25) * px, then turns 3 deg counter-clockwise
        ox, oy = 0.5 * px, 0.25 * px
        c, s_ = math.cos(math.radians(3)), math.sin(math.radians(3))
        self.close(r1, 'gt_u', 256 + ox * c + oy * s_)
        self.close(r1, 'gt_v', 256 - ox * s_ + oy * c)
        # the loader's label offsets, truncated: x = int(-0.5 px cos - 0.25 px sin), y = int(-0.25 px cos + 0.5 px sin)
        self.assertEqual(float(r1['ref_label_x0']), -256 + int(-0.5 * px * c - 0.25 * px * s_))
        self.assertEqual(float(r1['ref_label_y0']), -256 + int(-0.25 * px * c + 0.5 * px * s_))
        self.close(r2, 'kitti_heading_rotation_deg', -90.0, 1e-9)    # yaw pi/2: -yaw / pi * 180
        self.close(r2, 'gt_heading_deg', 100.0)                     # 90 - (-1) * 10
        self.assertNotIn('aerial_x', r1)

    def test_no_shift_and_train_lines(self):
        root, split = self.tree()
        out = os.path.join(self.dir, 'k.csv')
        self.ok('kitti', root, '--split-file', split, '--no-shift', '--out', out)
        r1, r2 = read_csv(out)
        self.assertNotIn('aerial_x', r1)
        self.close(r1, 'gt_u', 645.515029)
        self.close(r1, 'gt_v', 641.327692)
        train = os.path.join(self.dir, 'train_files.txt')
        write(train, DRIVE + '/0000000003.png\n')
        self.ok('kitti', root, '--split-file', train, '--seed', 3, '--north-up-window', '--out', out)
        (r3,) = read_csv(out)
        # yaw pi (west): heading 270; camera (640 - 5.515029, 640 - 1.327692).  The
        # random shift keeps the camera within 20 m (102.13 px) per axis of the window
        # centre, +0.5 px of rounding
        self.close(r3, 'gt_heading_deg', 270.0)
        cam_u = float(r3['aerial_x']) + float(r3['gt_u'])
        cam_v = float(r3['aerial_y']) + float(r3['gt_v'])
        self.assertAlmostEqual(cam_u, 640 - 5.515029, delta=1e-5)
        self.assertAlmostEqual(cam_v, 640 - 1.327692, delta=1e-5)
        for k in ('gt_u', 'gt_v'):
            self.assertLessEqual(abs(float(r3[k]) - 256), 20 / KITTI_MPP + 0.5)
        self.ok('kitti', root, '--split-file', train, '--seed', 3, '--north-up-window', '--out', out + '2')
        self.assertEqual(read_csv(out), read_csv(out + '2'))

    def test_errors(self):
        root, split = self.tree(satmap_px=512)
        out = os.path.join(self.dir, 'k.csv')
        err = self.fails('kitti', root, '--split-file', split, '--north-up-window', '--out', out)
        self.assertIn('%s:1: the 512 px window at (' % split, err)
        # 512 px satmap: corner u = round(256 + 5.515029 - 51.065088 - 256) = -46
        self.assertIn('window at (-46, ', err)
        self.assertIn('--no-shift', err)
        self.ok('kitti', root, '--split-file', split, '--no-shift', '--out', out)
        os.remove(out)
        write(split, DRIVE + '/0000000001.png 0.5 -0.25\n')
        self.assertIn('%s:1: 3 fields' % split, self.fails('kitti', root, '--split-file', split, '--out', out))
        write(split, 'drive_0001/0000000001.png\n')
        self.assertIn('%s:1: ' % split, self.fails('kitti', root, '--split-file', split, '--out', out))
        write(split, DRIVE + '/0000000009.png\n')
        self.assertIn('0000000009.png: ground image (%s:1) not found' % split,
                      self.fails('kitti', root, '--split-file', split, '--out', out))
        write(split, DRIVE + '/0000000001.png\n')
        oxts = os.path.join(root, 'raw_data', DRIVE, 'oxts', 'data', '0000000001.txt')
        write(oxts, '49.0 8.4 110\n')
        self.assertIn('%s:1: 3 values' % oxts, self.fails('kitti', root, '--split-file', split, '--out', out))
        os.remove(oxts)
        self.assertIn('%s: OXTS file' % oxts, self.fails('kitti', root, '--split-file', split, '--out', out))
        self.assertIn('no-such.txt: split file not found',
                      self.fails('kitti', root, '--split-file', os.path.join(self.dir, 'no-such.txt'), '--out', out))
        self.assertEqual(run('kitti', root, '--split-file', split, '--out', out, '--shift-range-m', -1).returncode, 2)
        self.assertFalse(os.path.exists(out))
        self.assertNoTemps(self.dir)


# ---------------------------------------------------------------------------

CONTROL = [((619400, 5736195), (900, 900)), ((619400, 5734600), (492, 18168)),
           ((620795, 5736195), (15966, 1260)), ((620795, 5734600), (15553, 18528)),
           ((620100, 5735400), (8255, 9688))]


def exact_affine():
    """Least squares [E N 1] A = [u v] in exact rationals (normal equations, Gauss-Jordan)."""
    X = [[Fraction(e), Fraction(n), Fraction(1)] for (e, n), _ in CONTROL]
    cols = []
    for k in range(2):
        y = [Fraction(p[1][k]) for p in CONTROL]
        m = [[sum(X[r][i] * X[r][j] for r in range(5)) for j in range(3)]
             + [sum(X[r][i] * y[r] for r in range(5))] for i in range(3)]
        for i in range(3):
            m[i] = [x / m[i][i] for x in m[i]]
            for j in range(3):
                if j != i:
                    m[j] = [a - m[j][i] * b for a, b in zip(m[j], m[i])]
        cols.append([m[i][3] for i in range(3)])
    return cols      # u = cols[0] . (E, N, 1), v = cols[1] . (E, N, 1)


def to_map(e, n):
    cols = exact_affine()
    return tuple(float(c[0] * Fraction(e) + c[1] * Fraction(n) + c[2]) for c in cols)


def grid_bearing(heading_map_deg):
    """Grid bearing of a direction at heading_map (clockwise from map up), via the inverse affine."""
    (a, b, _), (c, d, _) = [[float(x) for x in col] for col in exact_affine()]
    du, dv = math.sin(math.radians(heading_map_deg)), -math.cos(math.radians(heading_map_deg))
    det = a * d - b * c
    de, dn = (d * du - b * dv) / det, (-c * du + a * dv) / det
    return math.degrees(math.atan2(de, dn))


def grid_corner(z):
    s = int(z // 400)
    if round(z - 400 * s) < 200:
        s -= 1
    return 400 * s


# UTM 30N points and GeographicLib UTMUPS::Reverse(30, true, E, N): lat, lon, gamma, k
P1 = (620094.5626129007, 5735954.817194786, 51.7615904282, -1.2598058760, 1.3669840729, 0.9997770667)
P2 = (620094.5626129007, 5735964.817194786, 51.7616803000, -1.2598024200, 1.3669884774, 0.9997770667)
P3 = (619400.0, 5734600.0, 51.7495628973, -1.2703306290, 1.3584898608, 0.9997750249)
P4 = (620100.0, 5735400.0)
DATE = '2015-08-14-14-54-57'


def gname(p):
    return '%s/ground/%r_%r.png' % (DATE, p[0], p[1])


class OxfordTest(ListsTest):
    def tree(self, map_size=(17000, 19000)):
        root = os.path.join(self.dir, 'Oxford')
        write(os.path.join(root, 'satellite_map_new.png'), png(*map_size))
        for p in (P1, P2, P3, P4):
            write(os.path.join(root, gname(p)), png(1200, 800))

        def line(p):
            return '%s %s %r %r\n' % (gname(p), gname(p).replace('ground', 'satellite'), p[0], p[1])
        write(os.path.join(root, 'test1_j.txt'), line(P1) + line(P2))
        write(os.path.join(root, 'test2_j.txt'), line(P3))
        write(os.path.join(root, 'test3_j.txt'), line(P4))
        # yaw: 0 = west, clockwise: pi -> 90 (east), pi/2 -> 0, 0 -> 270, 3 pi/2 -> 180
        write(os.path.join(root, 'test_yaw.npy'), npy_f8([math.pi, math.pi / 2, 0.0, 1.5 * math.pi]))
        write(os.path.join(root, 'validation.txt'), line(P3))
        write(os.path.join(root, 'val_yaw.npy'), npy_f8([0.0]))
        lookup = os.path.join(self.dir, 'lookup.txt')
        write(lookup, '%s/stereo/centre/1439564001500000.png %s\n%s/stereo/centre/1439564000250000.png %s\n'
              % (DATE, gname(P1), DATE, gname(P2)))
        return root, lookup

    def test_test_pairs_windows(self):
        root, _ = self.tree()
        out = os.path.join(self.dir, 'ox.csv')
        self.ok('oxford', root, '--split', 'test', '--out', out)
        rows = read_csv(out)
        self.assertEqual([r['id'] for r in rows], [gname(p) for p in (P1, P2, P3, P4)])
        for p, r, h in zip((P1, P2, P3, P4), rows, (90.0, 0.0, 270.0, 180.0)):
            u, v = to_map(p[0], p[1])
            x0, y0 = grid_corner(u), grid_corner(v)
            self.assertEqual((r['aerial_x'], r['aerial_y'], r['aerial_size']), (str(x0), str(y0), '800'))
            self.close(r, 'gt_u', u - x0, 1e-5)
            self.close(r, 'gt_v', v - y0, 1e-5)
            self.assertTrue(200 <= float(r['gt_u']) <= 600 and 200 <= float(r['gt_v']) <= 600)
            self.close(r, 'gt_heading_deg', h)
            self.close(r, 'metres_per_pixel', 0.09240351462361521, 1e-15)
            self.assertEqual(r['aerial'], os.path.join('Oxford', 'satellite_map_new.png'))
        # P3 is the bottom-left control point (492, 18168) up to the fit's residual:
        # u // 400 = 1, 492 - 400 = 92 < 200 -> corner 0; v // 400 = 45, 18168 - 18000 = 168
        # < 200 -> corner 17600
        self.assertEqual((rows[2]['aerial_x'], rows[2]['aerial_y']), ('0', '17600'))
        self.ok('oxford', root, '--split', 'test', '--traversal', 2, '--out', out)
        self.assertEqual([r['id'] for r in read_csv(out)], [gname(P3)])
        self.ok('oxford', root, '--split', 'val', '--out', out)
        (r,) = read_csv(out)
        self.close(r, 'gt_heading_deg', 270.0)

    def test_frames_with_lookup_and_odometry(self):
        root, lookup = self.tree()
        out, frames = os.path.join(self.dir, 'ox.csv'), os.path.join(self.dir, 'frames.csv')
        self.ok('oxford', root, '--traversal', 1, '--out', out, '--frames', frames, '--gnss-noise-m', 0,
                '--lookup', lookup, '--odometry')
        f2, f1 = read_csv(frames)                        # sorted by time: P2 (t = ...000.25 s) first
        self.assertEqual(f2['ground'], os.path.join('Oxford', gname(P2)))
        self.close(f2, 'timestamp', 1439564000.25)
        self.close(f1, 'timestamp', 1439564001.5)
        for f, p in ((f1, P1), (f2, P2)):
            self.close(f, 'gt_lat', p[2], 2e-9)
            self.close(f, 'gt_lon', p[3], 2e-9)
            self.close(f, 'lat', p[2], 2e-9)             # no noise
            self.close(f, 'lon', p[3], 2e-9)
        # true heading = grid bearing of the map heading + convergence
        b2 = grid_bearing(0.0)                           # P2: map heading 0 (about -1.37 deg)
        b1 = grid_bearing(90.0)                          # P1: map heading 90
        self.close(f2, 'gt_heading_deg', (b2 + P2[4]) % 360, 1e-6)
        self.close(f1, 'gt_heading_deg', (b1 + P1[4]) % 360, 1e-6)
        self.assertEqual((f2['odom_forward_m'], f2['odom_right_m'], f2['odom_yaw_deg']), ('', '', ''))
        # P2 -> P1 is 10 grid metres south = 10 / k ground metres; in P2's frame
        # (grid bearing b2): forward = -10/k cos b2, right = 10/k sin b2
        d = 10 / P2[5]
        self.close(f1, 'odom_forward_m', -d * math.cos(math.radians(b2)), 1e-6)
        self.close(f1, 'odom_right_m', d * math.sin(math.radians(b2)), 1e-6)
        self.close(f1, 'odom_yaw_deg', b1 - b2, 1e-6)
        self.assertNotIn('heading_prior_deg', f1)

    def test_frames_noise_prior_index_timestamps(self):
        root, _ = self.tree()
        out, frames = os.path.join(self.dir, 'ox.csv'), os.path.join(self.dir, 'frames.csv')
        args = ['oxford', root, '--traversal', 1, '--out', out, '--frames', frames, '--gnss-noise-m', 5,
                '--index-timestamps', '--prior-halfwidth', 20, '--seed', 4]
        self.ok(*args)
        rows, pairs = read_csv(frames), read_csv(out)
        self.assertEqual([r['timestamp'] for r in rows], ['0.000000', '1.000000'])   # file order
        moved = 0
        for r in rows:
            lat, lon, glat, glon = (math.radians(float(r[k])) for k in ('lat', 'lon', 'gt_lat', 'gt_lon'))
            # haversine on a 6371 km sphere; the fix is within 5 m (+ 1 % for the sphere)
            h = math.sin((lat - glat) / 2) ** 2 + math.cos(lat) * math.cos(glat) * math.sin((lon - glon) / 2) ** 2
            dist = 2 * 6371000 * math.asin(math.sqrt(h))
            self.assertLessEqual(dist, 5.05)
            moved += dist > 0.01
        self.assertGreater(moved, 0)
        for f, p in zip(rows, pairs):
            # the same prior error in both lists, relative to each list's own heading
            ef = (float(f['heading_prior_deg']) - float(f['gt_heading_deg']) + 180) % 360 - 180
            ep = (float(p['heading_prior_deg']) - float(p['gt_heading_deg']) + 180) % 360 - 180
            self.assertAlmostEqual(ef, ep, delta=1e-5)
            self.assertLessEqual(abs(ef), 20.0)
        self.ok(*args[:-1] + [4])
        self.assertEqual(read_csv(frames), rows)

    def test_errors(self):
        root, lookup = self.tree()
        out, frames = os.path.join(self.dir, 'ox.csv'), os.path.join(self.dir, 'frames.csv')
        self.assertEqual(run('oxford', root, '--out', out, '--frames', frames, '--gnss-noise-m', 1,
                             '--lookup', lookup).returncode, 2)          # test needs --traversal
        self.assertEqual(run('oxford', root, '--traversal', 1, '--out', out, '--frames', frames,
                             '--lookup', lookup).returncode, 2)          # no --gnss-noise-m
        self.assertEqual(run('oxford', root, '--traversal', 1, '--out', out, '--frames', frames,
                             '--gnss-noise-m', 1).returncode, 2)         # no timestamps
        self.assertEqual(run('oxford', root, '--out', out, '--odometry').returncode, 2)
        self.assertEqual(run('oxford', root, '--split', 'val', '--traversal', 1, '--out', out).returncode, 2)
        write(os.path.join(root, 'test_yaw.npy'), npy_f8([0.0, 1.0, 2.0]))
        self.assertIn('test_yaw.npy: 3 yaw values for 4 split lines', self.fails('oxford', root, '--out', out))
        write(os.path.join(root, 'test_yaw.npy'), b'\x93NUMPY\x01\x00' + struct.pack('<H', 2) + b'{}')
        self.assertIn('test_yaw.npy: bad .npy header', self.fails('oxford', root, '--out', out))
        write(os.path.join(root, 'test_yaw.npy'), npy_f8([0.0] * 4))
        t2 = os.path.join(root, 'test2_j.txt')
        write(t2, gname(P3) + ' x 619400.0\n')
        self.assertIn('%s:1: 3 fields, 4 expected' % t2, self.fails('oxford', root, '--out', out))
        write(t2, gname(P3) + ' x 619400.0 north\n')
        self.assertIn('%s:1: NORTHING \'north\' is not a number' % t2, self.fails('oxford', root, '--out', out))
        write(t2, gname(P3) + ' x 619400.0 5734600.0\n')
        write(lookup, '%s/stereo/centre/1439564001500000.png %s\n' % (DATE, gname(P1)))
        err = self.fails('oxford', root, '--traversal', 1, '--out', out, '--frames', frames,
                         '--gnss-noise-m', 1, '--lookup', lookup)
        self.assertIn('test1_j.txt:2: %s has no line in the lookup file' % gname(P2), err)
        self.assertFalse(os.path.exists(out))            # neither list was written
        self.assertFalse(os.path.exists(frames))
        write(lookup, 'centre/frame12.png %s\n' % gname(P1))
        self.assertIn('lookup.txt:1: ', self.fails('oxford', root, '--traversal', 1, '--out', out, '--frames',
                                                   frames, '--gnss-noise-m', 1, '--lookup', lookup))
        write(os.path.join(root, 'satellite_map_new.png'), png(9000, 9000))
        self.assertIn('test2_j.txt:1: the 800 px window at (0, 17600)', self.fails('oxford', root, '--out', out))
        os.remove(os.path.join(root, 'satellite_map_new.png'))
        self.assertIn('satellite_map_new.png: image not found', self.fails('oxford', root, '--out', out))
        self.assertNoTemps(self.dir)


def load_tool():
    loader = importlib.machinery.SourceFileLoader('ccvpe_lists', TOOL)
    mod = importlib.util.module_from_spec(importlib.util.spec_from_loader('ccvpe_lists', loader))
    loader.exec_module(mod)
    return mod


class UtmSeriesTest(unittest.TestCase):
    """The fallback series (no module) against GeographicLib through the module."""

    def test_series_agrees_with_the_library(self):
        tool = load_tool()
        if tool._geodesy is None:
            self.skipTest('the ccvpe module is not importable')
        worst = 0.0
        for zone in (1, 17, 30, 31, 54, 60):
            for northern in (True, False):
                # northings from the equator to 84 N / 80 S; eastings over the zone's width and beyond
                for northing in ((0, 1e6, 3e6, 5.5e6, 7.5e6, 9.3e6) if northern else
                                 (1.1e6, 2.5e6, 5e6, 7e6, 9e6, 1e7)):
                    for easting in (166000, 300000, 450000, 500000, 612345.678, 834000, 900000):
                        lat, lon, gamma, k = tool.utm_to_geo_series(zone, northern, easting, northing)
                        p = tool._geodesy.utm_reverse(tool._geodesy.UtmZone(zone, northern), easting, northing)
                        dlon = math.remainder(lon - p.lon, 360.0)
                        metres = math.hypot(math.radians(lat - p.lat) * 6.4e6,
                                            math.radians(dlon) * 6.4e6 * math.cos(math.radians(lat)))
                        worst = max(worst, metres)
                        where = 'zone %d%s E %r N %r' % (zone, 'N' if northern else 'S', easting, northing)
                        self.assertLess(metres, 1e-4, where)
                        self.assertAlmostEqual(gamma, p.convergence_deg, delta=1e-9, msg=where)
                        self.assertAlmostEqual(k, p.scale, delta=1e-10, msg=where)
        self.assertGreater(worst, 0.0)   # two implementations, not one


if __name__ == '__main__':
    unittest.main()
