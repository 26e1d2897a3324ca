#!/usr/bin/env python3
"""End-to-end tests of `ccvpe track` (standard library only).

    cli_track_test.py CCVPE_BINARY MODELS_DIR DATA_DIR

The map is the VIGOR golden aerial image (640 x 640 px) made a UTM 18N
orthophoto of 0.2 m pixels by a world file written here; every frame uses the
golden ground panorama, so the seeded model's poses are meaningless but the
crops, the reuse of the aerial encoding, the JSON and the errors are checked.
"""
import json
import math
import os
import pty
import shutil
import subprocess
import sys
import tempfile
import unittest

from cli_common import AERIAL as MAP, CCVPE, GROUND, VIGOR, run

# Warped maps' filtered tracks agree with the UTM map's to this (metres; TrackOnWarpedMaps):
# on the first frame, the filter's initial draw from the two maps' heatmaps (measured 0.42 m,
# 0.35 m and 1.06 m with seeds 1, 7, 3), and on the later frames (0.15 m, 0.13 m, 0.36 m).
FIRST_TOLERANCE_M, TOLERANCE_M, SPREAD_TOLERANCE_M = 1.5, 0.5, 1.5

# World file: centre of the top-left pixel at (583000.1, 4507999.9), 0.2 m pixels.
E0, N0, PX = 583000.0, 4508000.0, 0.2

# UTM 18N -> lat / lon (central meridian -75), Krueger series to n^3 (Karney 2011),
# written here independently of GeographicLib.
A_WGS, F_WGS, K0 = 6378137.0, 1 / 298.257223563, 0.9996


def utm_to_latlon(e, n, lon0=-75.0):
    nn = F_WGS / (2 - F_WGS)
    a_ = A_WGS / (1 + nn) * (1 + nn ** 2 / 4 + nn ** 4 / 64)
    beta = [nn / 2 - 2 * nn ** 2 / 3 + 37 * nn ** 3 / 96, nn ** 2 / 48 + nn ** 3 / 15, 17 * nn ** 3 / 480]
    delta = [2 * nn - 2 * nn ** 2 / 3 - 2 * nn ** 3, 7 * nn ** 2 / 3 - 8 * nn ** 3 / 5, 56 * nn ** 3 / 15]
    xi, eta = n / (K0 * a_), (e - 500000) / (K0 * a_)
    xi_, eta_ = xi, eta
    for j, b in enumerate(beta, 1):
        xi_ -= b * math.sin(2 * j * xi) * math.cosh(2 * j * eta)
        eta_ -= b * math.cos(2 * j * xi) * math.sinh(2 * j * eta)
    chi = math.asin(math.sin(xi_) / math.cosh(eta_))
    lat = chi + sum(d * math.sin(2 * j * chi) for j, d in enumerate(delta, 1))
    lon = lon0 + math.degrees(math.atan2(math.sinh(eta_), math.cos(xi_)))
    return math.degrees(lat), lon


def latlon_of_pixel(u, v):  # map pixel (corner convention) -> lat, lon
    return utm_to_latlon(E0 + PX * u, N0 - PX * v)


class Track(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.d = self.tmp.name
        self.world = os.path.join(self.d, 'map.pgw')
        with open(self.world, 'w') as f:
            f.write('%r\n0\n0\n%r\n%r\n%r\n' % (PX, -PX, E0 + PX / 2, N0 - PX / 2))
        self.out = os.path.join(self.d, 'out', 'poses.jsonl')
        os.makedirs(os.path.dirname(self.out))
        self.ground_rel = os.path.relpath(GROUND, self.d)  # paths are relative to the CSV's folder

    def tearDown(self):
        self.tmp.cleanup()

    def write_frames(self, rows, header='ground,timestamp,lat,lon,heading_prior_deg,prior_halfwidth_deg,'
                                        'odom_forward_m,odom_right_m,odom_yaw_deg,gt_lat,gt_lon,gt_heading_deg'):
        path = os.path.join(self.d, 'frames.csv')
        with open(path, 'w') as f:
            f.write(header + '\n' + '\n'.join(rows) + '\n')
        return path

    def track(self, frames, *extra, **kw):
        return run('track', '--model', VIGOR, '--map', MAP, '--world-file', self.world, '--utm-zone', '18N',
                   '--frames', frames, '--out', self.out, '--threads', '2', *extra, **kw)

    def fix(self, u, v):
        lat, lon = latlon_of_pixel(u, v)
        return '%.9f,%.9f' % (lat, lon)

    def four_frames(self):
        # Frames 0 and 1 share a fix (same crop: the encoding is reused), frame 2 is 6 m east
        # (a new crop), frame 3 is 0.04 m from frame 2 (the same rounded crop).
        g = self.ground_rel
        f0, f2, f3 = self.fix(300.2, 320.3), self.fix(330.2, 320.3), self.fix(330.4, 320.3)
        return self.write_frames([
            '%s,100.0,%s,,,,,,%s,90' % (g, f0, self.fix(310, 320)),
            '%s,100.5,%s,90,30,0.5,0,0,%s,90' % (g, f0, self.fix(312, 320)),
            '"%s",101.5,%s,,,6,0,0,,,' % (g, f2),
            '%s,102.0,%s,,,0.1,0,0,%s,' % (g, f3, self.fix(330, 320)),
        ])

    def test_jsonl_reuse_and_summary(self):
        frames = self.four_frames()
        rc, stdout, stderr = self.track(frames, '--odometry')
        self.assertEqual(rc, 0, stderr)
        self.assertEqual(stderr, '')  # no progress bar when stderr is a pipe
        self.assertEqual(os.listdir(os.path.dirname(self.out)), ['poses.jsonl'])  # no temporary left
        with open(self.out) as f:
            lines = [json.loads(line) for line in f]
        self.assertEqual([j['frame'] for j in lines], [0, 1, 2, 3])
        self.assertEqual([j['line'] for j in lines], [2, 3, 4, 5])
        self.assertEqual([j['timestamp'] for j in lines], [100.0, 100.5, 101.5, 102.0])
        self.assertEqual([j['aerial_reused'] for j in lines], [False, True, False, True])
        self.assertEqual(lines[0]['ground'], self.ground_rel)
        self.assertIn('tracked 4 frames', stdout)
        self.assertIn('2 aerial encodings, 2 reused', stdout)
        self.assertIn('mean error single', stdout)
        # VIGOR's 72.479 m at 0.2 m / k (k ~ 0.99968 at 83 km from the central meridian) = 362 px,
        # centred on the rounded fix: x = floor(300.2 - 181 + 0.5) = 119, y = floor(320.3 - 181 + 0.5) = 139.
        c0 = lines[0]['crop']
        self.assertEqual((c0['x'], c0['y'], c0['width'], c0['height'], c0['shifted']), (119, 139, 362, 362, False))
        self.assertEqual((lines[2]['crop']['x'], lines[2]['crop']['y']), (149, 139))
        self.assertEqual(lines[3]['crop'], lines[2]['crop'])
        for j in lines:
            s, f = j['single'], j['filtered']
            for k in ('lat', 'lon', 'map_u', 'map_v', 'heading_true_deg', 'heading_image_deg', 'probability',
                      'confidence'):
                self.assertTrue(math.isfinite(s[k]), k)
            for k in ('lat', 'lon', 'map_u', 'map_v', 'heading_true_deg', 'std_m', 'heading_std_deg', 'mass'):
                self.assertTrue(math.isfinite(f[k]), k)
            self.assertIn(f['status'], ('tracking', 'uncertain', 'lost'))
            c = j['crop']
            self.assertTrue(c['x'] <= s['map_u'] <= c['x'] + c['width'])
            self.assertTrue(c['y'] <= s['map_v'] <= c['y'] + c['height'])
            # the single-frame map position is that crop pixel's: lat/lon from our own UTM inverse
            lat, lon = latlon_of_pixel(s['map_u'], s['map_v'])
            self.assertAlmostEqual(s['lat'], lat, delta=1e-8)
            self.assertAlmostEqual(s['lon'], lon, delta=1e-8)
            self.assertGreaterEqual(f['std_m'], 0)
        self.assertTrue(lines[0]['filtered']['reinitialized'])
        # ground truth: frame 0's error is the distance in metres of the single pose to pixel (310, 320)
        e0 = lines[0]['error']
        s0 = lines[0]['single']
        want = math.hypot(s0['map_u'] - 310, s0['map_v'] - 320) * PX / 0.99968
        self.assertAlmostEqual(e0['single_m'], want, delta=want * 1e-3 + 1e-3)
        self.assertIn('single_heading_deg', e0)
        self.assertNotIn('error', lines[2])
        self.assertNotIn('single_heading_deg', lines[3]['error'])
        self.assertLessEqual(e0['filtered_heading_deg'], 180)

    def test_single_matches_estimate_and_recrop(self):
        # The track's single-frame estimate of frame 0 is what `ccvpe estimate --map` gives;
        # with --recrop-m 10 frames 1-3 (at most 6.1 m from frame 0's fix) keep frame 0's crop.
        frames = self.four_frames()
        rc, stdout, stderr = self.track(frames, '--recrop-m', '10')
        self.assertEqual(rc, 0, stderr)
        self.assertIn('1 aerial encodings, 3 reused', stdout)
        with open(self.out) as f:
            lines = [json.loads(line) for line in f]
        self.assertEqual([j['aerial_reused'] for j in lines], [False, True, True, True])
        self.assertEqual({(j['crop']['x'], j['crop']['y']) for j in lines}, {(119, 139)})
        first = lines[0]
        lat, lon = latlon_of_pixel(300.2, 320.3)
        rc, stdout, stderr = run('estimate', '--model', VIGOR, '--ground', GROUND, '--map', MAP, '--gnss',
                                 '%.9f,%.9f' % (lat, lon), '--world-file', self.world, '--utm-zone', '18N',
                                 '--threads', '2', '--json', '-')
        self.assertEqual(rc, 0, stderr)
        e = json.loads(stdout)
        self.assertAlmostEqual(first['single']['map_u'], e['map_pixel']['u'], places=6)
        self.assertAlmostEqual(first['single']['map_v'], e['map_pixel']['v'], places=6)
        self.assertAlmostEqual(first['single']['heading_true_deg'], e['geo']['heading_true_deg'], places=6)
        self.assertAlmostEqual(first['single']['confidence'], e['confidence'], places=9)

    def test_progress_bar_on_a_terminal(self):
        frames = self.write_frames(['%s,%d,%s' % (self.ground_rel, t, self.fix(300, 320)) for t in (0, 1)],
                                   header='ground,timestamp,lat,lon')
        master, slave = pty.openpty()
        p = subprocess.Popen([CCVPE, 'track', '--model', VIGOR, '--map', MAP, '--world-file', self.world,
                              '--utm-zone', '18N', '--frames', frames, '--out', self.out, '--threads', '2'],
                             stdout=subprocess.DEVNULL, stderr=slave)
        os.close(slave)
        chunks = []
        while True:
            try:
                b = os.read(master, 4096)
            except OSError:  # EIO once the child has closed the terminal
                break
            if not b:
                break
            chunks.append(b)
        p.wait()
        os.close(master)
        tty = b''.join(chunks).decode()
        self.assertEqual(p.returncode, 0, tty)
        self.assertIn('2/2', tty)
        self.assertIn('frames/s', tty)
        self.assertIn('ETA', tty)

    def test_skip_bad_frames_leaves_the_good_ones_as_without_them(self):
        # Bad rows inserted into a drive: with --skip-bad-frames each is logged naming its line and every good
        # frame's object is bit for bit the drive's without them; without it the first bad row stops the run
        # before any estimate and leaves no output.
        g = self.ground_rel
        good = ['%s,%s,%s,,,1,0,0.5' % (g, t, self.fix(300.2 + 3 * k, 320.3)) for k, t in enumerate((0, 0.5, 1, 1.5))]
        bad = ['missing.png,0.7,%s,,,1,0,0' % self.fix(303, 320),           # a missing image
               '%s,0.2,%s,,,1,0,0' % (g, self.fix(303, 320)),              # a timestamp that goes backwards
               '%s,0.8,95.0,-74.0,,,1,0,0' % g,                            # a latitude out of range
               '%s,0.9,%s,,,1,0,0' % (g, self.fix(5000, 320)),             # a fix off the map
               '%s,0.95,%s,,,1e300,0,0' % (g, self.fix(303, 320)),         # odometry of 1e300 m
               '%s,abc,%s,,,1,0,0' % (g, self.fix(303, 320))]              # a timestamp that is no number
        header = 'ground,timestamp,lat,lon,heading_prior_deg,prior_halfwidth_deg,odom_forward_m,odom_right_m,odom_yaw_deg'
        rc, _, stderr = self.track(self.write_frames(good, header=header), '--odometry', '--particles', '512')
        self.assertEqual(rc, 0, stderr)
        with open(self.out) as f:
            want = [json.loads(line) for line in f]
        frames = self.write_frames(good[:2] + bad + good[2:], header=header)
        rc, stdout, stderr = self.track(frames, '--odometry', '--particles', '512', '--skip-bad-frames')
        self.assertEqual(rc, 0, stderr)
        with open(self.out) as f:
            got = [json.loads(line) for line in f]
        self.assertEqual([j['line'] for j in got], [2, 3, 10, 11])
        strip = lambda j: {k: v for k, v in j.items() if k not in ('frame', 'line')}
        self.assertEqual([strip(j) for j in got], [strip(j) for j in want])
        for line in range(4, 10):
            self.assertIn('skipped: %s:%d:' % (frames, line), stderr)
        self.assertIn('tracked 4 frames', stdout)
        self.assertIn('6 skipped', stdout)
        os.remove(self.out)
        rc, _, stderr = self.track(frames, '--odometry')
        self.assertEqual(rc, 1)
        self.assertIn('frames.csv:4', stderr)
        self.assertIn('missing.png', stderr)
        self.assertFalse(os.path.exists(self.out))

    def test_bad_csv_names_the_line(self):
        g = self.ground_rel
        frames = self.write_frames(['%s,0,%s' % (g, self.fix(300, 320)), '%s,1,abc,-74' % g],
                                   header='ground,timestamp,lat,lon')
        rc, _, stderr = self.track(frames)
        self.assertEqual(rc, 1)
        self.assertIn('frames.csv:3', stderr)
        self.assertIn("column 'lat'", stderr)
        self.assertFalse(os.path.exists(self.out))

        frames = self.write_frames(['%s,5,%s' % (g, self.fix(300, 320)), '%s,4,%s' % (g, self.fix(300, 320))],
                                   header='ground,timestamp,lat,lon')
        rc, _, stderr = self.track(frames)
        self.assertEqual(rc, 1)
        self.assertIn('frames.csv:3', stderr)
        self.assertIn('time order', stderr)

        frames = self.write_frames(['%s,0,%s' % (g, self.fix(300, 320))], header='ground,timestamp,lat,lon')
        rc, _, stderr = self.track(frames, '--odometry')
        self.assertEqual(rc, 1)
        self.assertIn("no column 'odom_forward_m'", stderr)

        frames = self.write_frames(['missing.png,0,%s' % self.fix(300, 320)], header='ground,timestamp,lat,lon')
        rc, _, stderr = self.track(frames)
        self.assertEqual(rc, 1)
        self.assertIn('frames.csv:2', stderr)
        self.assertIn('missing.png', stderr)

    def test_fix_measurement(self):
        # Fixes weighed with 0.05 m sigma (fix_sigma_m) hold the filtered track within a few metres
        # of them, whatever the seeded model's maps say, from the second fix on (the first that falls
        # outside the prediction is taken for an outlier: tracking.hpp, GNSS fix);
        # --no-fix-measurement does not weigh them.
        g = self.ground_rel
        rows = ['%s,%d,%s,0.05' % (g, t, self.fix(300 + 2 * t, 320)) for t in range(4)]
        frames = self.write_frames(rows, header='ground,timestamp,lat,lon,fix_sigma_m')
        rc, _, stderr = self.track(frames)
        self.assertEqual(rc, 0, stderr)
        with open(self.out) as f:
            lines = [json.loads(line) for line in f]
        for t, j in enumerate(lines[2:], 2):
            d = math.hypot(j['filtered']['map_u'] - (300 + 2 * t), j['filtered']['map_v'] - 320) * PX
            self.assertLess(d, 3.0, 'frame %d' % t)
        rc, _, stderr = self.track(frames, '--no-fix-measurement')
        self.assertEqual(rc, 0, stderr)
        # an empty cell takes --fix-sigma-m, 0 is "unknown" (not weighed)
        frames = self.write_frames(['%s,0,%s,' % (g, self.fix(300, 320)), '%s,1,%s,0' % (g, self.fix(301, 320))],
                                   header='ground,timestamp,lat,lon,fix_sigma_m')
        rc, _, stderr = self.track(frames, '--fix-sigma-m', '8')
        self.assertEqual(rc, 0, stderr)
        rc, _, stderr = self.track(frames, '--fix-sigma-m', '-1')
        self.assertEqual(rc, 2)

    def test_bad_fix_names_the_row(self):
        g = self.ground_rel
        for cell, want in (('nan', "column 'fix_sigma_m': 'nan' is not a finite number"),
                           ('-2', "column 'fix_sigma_m': -2 is negative")):
            frames = self.write_frames(['%s,0,%s,3' % (g, self.fix(300, 320)), '%s,1,%s,%s' % (g, self.fix(301, 320), cell)],
                                       header='ground,timestamp,lat,lon,fix_sigma_m')
            rc, _, stderr = self.track(frames)
            self.assertEqual(rc, 1, cell)
            self.assertIn('frames.csv:3', stderr)
            self.assertIn(want, stderr)
            self.assertFalse(os.path.exists(self.out))
        frames = self.write_frames(['%s,0,%s' % (g, self.fix(300, 320)), '%s,0,%s' % (g, self.fix(301, 320))],
                                   header='ground,timestamp,lat,lon')
        rc, _, stderr = self.track(frames)
        self.assertEqual(rc, 1)
        self.assertIn('frames.csv:3', stderr)
        self.assertIn("column 'timestamp': 0 repeats the previous frame's", stderr)
        rc, _, stderr = self.track(frames, '--no-fix-measurement')  # the crops alone: repeats allowed
        self.assertEqual(rc, 0, stderr)

    def test_failure_mid_sequence_leaves_no_output(self):
        # Frame 2 is off the map: frames 0 and 1 are estimated first, then the run fails.
        g = self.ground_rel
        lat, lon = utm_to_latlon(E0 - 50, N0)
        frames = self.write_frames(['%s,0,%s' % (g, self.fix(300, 320)), '%s,1,%s' % (g, self.fix(301, 320)),
                                    '%s,2,%.9f,%.9f' % (g, lat, lon)], header='ground,timestamp,lat,lon')
        with open(self.out, 'w') as f:
            f.write('old\n')
        rc, _, stderr = self.track(frames)
        self.assertEqual(rc, 1, stderr)
        self.assertIn('frames.csv:4', stderr)
        self.assertIn('off the map', stderr)
        with open(self.out) as f:
            self.assertEqual(f.read(), 'old\n')  # the existing file is untouched
        self.assertEqual(os.listdir(os.path.dirname(self.out)), ['poses.jsonl'])

    def test_usage_errors(self):
        frames = self.four_frames()
        rc, _, stderr = run('track', '--model', VIGOR, '--map', MAP, '--frames', frames, '--out', self.out)
        self.assertEqual(rc, 2)
        self.assertIn('--world-file', stderr)
        rc, _, _ = self.track(frames, '--motion', 'teleport')
        self.assertEqual(rc, 2)

    def test_tracker_options_by_name(self):
        # --tracker-option NAME=VALUE reaches the filter as the dedicated flag does (motion), changes its draws
        # (seed), and a bad name or value is refused before any estimate, naming it.
        frames = self.four_frames()

        def filtered(*extra):
            rc, _, stderr = self.track(frames, *extra)
            self.assertEqual(rc, 0, stderr)
            with open(self.out) as f:
                return [json.loads(line)['filtered'] for line in f]
        planar = filtered('--motion', 'planar')
        self.assertEqual(filtered('--tracker-option', 'motion=planar'), planar)
        self.assertNotEqual(filtered('--motion', 'planar', '--tracker-option', 'seed=2'), planar)
        for opt, want in (('nope=1', "unknown tracker option 'nope' (known: floor,"),
                          ('manoeuvre_rate=fast', "tracker option manoeuvre_rate: expected a finite number, got 'fast'"),
                          ('manoeuvre_rate=-1', 'manoeuvre_accel and manoeuvre_rate must be finite and >= 0'),
                          ('particles', "--tracker-option 'particles': expected NAME=VALUE")):
            if os.path.exists(self.out):
                os.remove(self.out)
            rc, _, stderr = self.track(frames, '--tracker-option', opt)
            self.assertEqual(rc, 1, opt)
            self.assertIn(want, stderr)
            self.assertFalse(os.path.exists(self.out))


def gdal(*args):
    p = subprocess.run(list(args), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return p


class TrackOnWarpedMaps(unittest.TestCase):
    """One drive on the map as a UTM 18N GeoTIFF (read directly: the filter in map pixels) and
    warped to EPSG:4326, whole and as a 2 x 2 VRT mosaic of 4326 tiles (crops warped to UTM 18N:
    the filter in that zone's metres). The warped crops show the same ground, resampled twice, but
    the seeded model's maps are nearly flat and differ, so the drive holds the filter on its fixes
    (fix_sigma_m 0.2, --motion random-walk: no velocity to carry it off): the tracks must then
    agree (FIRST_TOLERANCE_M, TOLERANCE_M), which they do not if a crop or a fix is misplaced in
    the frame; each warped run is also checked on its own."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        d = cls.d = cls.tmp.name
        cls.utm = os.path.join(d, 'utm.tif')
        gdal('gdal_translate', '-q', '-a_srs', 'EPSG:32618', '-a_ullr', str(E0), str(N0), str(E0 + 640 * PX),
             str(N0 - 640 * PX), MAP, cls.utm)
        cls.ll = os.path.join(d, 'll.tif')
        gdal('gdalwarp', '-q', '-t_srs', 'EPSG:4326', '-r', 'bilinear', cls.utm, cls.ll)
        info = json.loads(gdal('gdalinfo', '-json', cls.ll).stdout)
        cls.gt, (cls.w, cls.h) = info['geoTransform'], info['size']
        tiles = []
        for ty in range(2):
            for tx in range(2):
                t = os.path.join(d, 'll%d%d.tif' % (tx, ty))
                gdal('gdal_translate', '-q', '-srcwin', str(cls.w // 2 * tx), str(cls.h // 2 * ty),
                     str(cls.w - cls.w // 2 if tx else cls.w // 2), str(cls.h - cls.h // 2 if ty else cls.h // 2),
                     cls.ll, t)
                tiles.append(t)
        cls.vrt = os.path.join(d, 'mosaic.vrt')
        gdal('gdalbuildvrt', '-q', cls.vrt, *tiles)
        # Four frames driving east along row 320 across the mosaic's seams (1 m apart); frames 0 and 1
        # share a fix (the same crop, reused).
        cls.fixes = [latlon_of_pixel(u, 320.3) for u in (300.2, 300.2, 305.2, 310.2)]
        cls.gts = [latlon_of_pixel(u, 320) for u in (302, 303, 306, 309)]
        cls.frames = os.path.join(d, 'frames.csv')
        with open(cls.frames, 'w') as f:
            f.write('ground,timestamp,lat,lon,gt_lat,gt_lon,gt_heading_deg,fix_sigma_m\n')
            for k, (fix, gt) in enumerate(zip(cls.fixes, cls.gts)):
                f.write('%s,%d,%.10f,%.10f,%.10f,%.10f,90,0.2\n' % (os.path.abspath(GROUND), k, fix[0], fix[1], gt[0], gt[1]))
        cls.runs = {name: cls.track(path) for name, path in (('utm', cls.utm), ('ll', cls.ll), ('vrt', cls.vrt))}

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    @classmethod
    def track(cls, path):
        out = os.path.join(cls.d, os.path.basename(path) + '.jsonl')
        rc, stdout, stderr = run('track', '--model', VIGOR, '--map', path, '--frames', cls.frames, '--out', out,
                                 '--threads', '2', '--motion', 'random-walk')
        with open(out) if rc == 0 else open(os.devnull) as f:
            return rc, stderr, [json.loads(line) for line in f]

    @staticmethod
    def metres(lat1, lon1, lat2, lon2):
        """Ground distance on the WGS 84 ellipsoid's local radii of curvature: good to 1e-5 over 100 m."""
        e2 = F_WGS * (2 - F_WGS)
        lat = math.radians((lat1 + lat2) / 2)
        w = 1 - e2 * math.sin(lat) ** 2
        dn = math.radians(lat1 - lat2) * A_WGS * (1 - e2) / w ** 1.5
        de = math.radians(lon1 - lon2) * A_WGS / math.sqrt(w) * math.cos(lat)
        return math.hypot(dn, de)

    def test_runs_on_4326_and_its_mosaic(self):
        for name in ('utm', 'll', 'vrt'):
            rc, stderr, lines = self.runs[name]
            self.assertEqual(rc, 0, name + ': ' + stderr)
            self.assertEqual(len(lines), 4, name)
            self.assertEqual([j['aerial_reused'] for j in lines], [False, True, False, False], name)

    def test_each_warped_frame_is_sane(self):
        # UTM 18N's convergence at the map (lon -74.0, lat 40.7): gamma = atan(tan(lon - lon0) sin(lat)).
        for name in ('ll', 'vrt'):
            rc, stderr, lines = self.runs[name]
            self.assertEqual(rc, 0, stderr)
            for k, j in enumerate(lines):
                where = '%s frame %d' % (name, k)
                s, f = j['single'], j['filtered']
                self.assertIn(f['status'], ('tracking', 'uncertain', 'lost'), where)
                for key in ('lat', 'lon', 'map_u', 'map_v', 'heading_true_deg', 'heading_image_deg', 'std_m'):
                    self.assertTrue(math.isfinite(f[key]), where + ' ' + key)
                # within the crop's 72.5 m of the fix (the single estimate's area) and near the fix
                fix = self.fixes[k]
                self.assertLess(self.metres(s['lat'], s['lon'], *fix), 52, where)
                self.assertLess(self.metres(f['lat'], f['lon'], *fix), 3, where)
                # map_u / map_v are the 4326 map's pixels of lat / lon (its geotransform, north-up)
                for p in (s, f):
                    self.assertAlmostEqual(p['map_u'], (p['lon'] - self.gt[0]) / self.gt[1], delta=1e-3, msg=where)
                    self.assertAlmostEqual(p['map_v'], (p['lat'] - self.gt[3]) / self.gt[5], delta=1e-3, msg=where)
                # image headings (the crops' and the filter's) are from UTM 18N's grid north: true = image + gamma
                for p in (s, f):
                    gamma = math.degrees(math.atan(math.tan(math.radians(p['lon'] + 75)) *
                                                   math.sin(math.radians(p['lat']))))
                    d = (p['heading_true_deg'] - p['heading_image_deg'] - gamma + 180) % 360 - 180
                    self.assertLess(abs(d), 0.01, where)
                # errors against the ground truth are ground distances
                gt = self.gts[k]
                self.assertAlmostEqual(j['error']['filtered_m'], self.metres(f['lat'], f['lon'], *gt),
                                       delta=0.01, msg=where)
                self.assertAlmostEqual(j['error']['single_m'], self.metres(s['lat'], s['lon'], *gt),
                                       delta=0.01, msg=where)
                self.assertEqual(f['enu']['frame'], 'utm:18N', where)

    def test_warped_tracks_agree_with_the_utm_map(self):
        _, _, utm = self.runs['utm']
        for name in ('ll', 'vrt'):
            rc, stderr, lines = self.runs[name]
            self.assertEqual(rc, 0, stderr)
            for k, (a, b) in enumerate(zip(lines, utm)):
                where = '%s frame %d' % (name, k)
                tolerance = TOLERANCE_M if k else FIRST_TOLERANCE_M
                fa, fb = a['filtered'], b['filtered']
                self.assertEqual(fa['status'], fb['status'], where)
                self.assertLess(self.metres(fa['lat'], fa['lon'], fb['lat'], fb['lon']), tolerance, where)
                self.assertLess(abs(fa['enu']['x_m'] - fb['enu']['x_m']), tolerance, where)
                self.assertLess(abs(fa['enu']['y_m'] - fb['enu']['y_m']), tolerance, where)
                self.assertLess(abs(a['error']['filtered_m'] - b['error']['filtered_m']), tolerance, where)
                # The spreads agree more loosely: particles re-drawn from each frame's map (the
                # maps differ and are nearly flat for the seeded model) widen one cloud more than
                # the other (measured: 0.9 against 0.3 m by frame 3).
                self.assertLess(abs(fa['std_m'] - fb['std_m']), SPREAD_TOLERANCE_M, where)

    def test_rotated_geotransform_agrees_with_its_utm_warp(self):
        # The golden image as a PNG whose world file turns it 10 deg about its centre (UTM 18N, read
        # by GDAL with --map-crs: crops warped), against that map warped once to a north-up UTM
        # GeoTIFF (read directly): the same ground, so the tracks agree as above.
        th, ec, nc = math.radians(10), E0 + 64, N0 - 64
        a, b = PX * math.cos(th), PX * math.sin(th)
        png = os.path.join(self.d, 'rotated.png')
        shutil.copyfile(MAP, png)
        with open(os.path.join(self.d, 'rotated.pgw'), 'w') as f:  # x = A u + B v + C, y = D u + E v + F
            # u along (a, -b), v along (-b, -a): orthogonal, PX long; pixel (319.5, 319.5) at the centre
            f.write('%r\n%r\n%r\n%r\n%r\n%r\n' % (a, -b, -b, -a, ec - 319.5 * (a - b), nc + 319.5 * (a + b)))
        warped = os.path.join(self.d, 'rotated_utm.tif')
        gdal('gdalwarp', '-q', '-s_srs', 'EPSG:32618', '-t_srs', 'EPSG:32618', '-tr', str(PX), str(PX), '-r', 'bilinear',
             png, warped)
        frames = os.path.join(self.d, 'rotated.csv')
        with open(frames, 'w') as f:
            f.write('ground,timestamp,lat,lon,fix_sigma_m\n')
            # a parked vehicle: fixes that moved 1 m a frame against the random walk's 0.3 m / sqrt(s) fell
            # on the edge of the prediction's 99 % ellipse, where the fix gate (tracking.hpp, GNSS fix)
            # took one run's for an outlier and not the other's
            for k in range(3):
                f.write('%s,%d,%.10f,%.10f,0.2\n' % ((os.path.abspath(GROUND), k) + utm_to_latlon(ec - 1, nc)))
        runs = []
        for args in (['--map', png, '--map-crs', 'EPSG:32618'], ['--map', warped]):
            out = os.path.join(self.d, 'rotated%d.jsonl' % len(runs))
            rc, _, stderr = run('track', '--model', VIGOR, '--frames', frames, '--out', out, '--threads', '2',
                                '--motion', 'random-walk', *args)
            self.assertEqual(rc, 0, stderr)
            with open(out) as f:
                runs.append([json.loads(line) for line in f])
        for k, (a, b) in enumerate(zip(*runs)):
            where = 'rotated frame %d' % k
            fa, fb = a['filtered'], b['filtered']
            # (not the status: it reads the clouds' spreads, which differ as above)
            self.assertLess(self.metres(fa['lat'], fa['lon'], fb['lat'], fb['lon']),
                            TOLERANCE_M if k else FIRST_TOLERANCE_M, where)
            # image headings are from UTM 18N's grid north in both (the warped crops' up, the UTM map's up)
            d = (fa['heading_true_deg'] - fa['heading_image_deg']) - (fb['heading_true_deg'] - fb['heading_image_deg'])
            self.assertLess(abs((d + 180) % 360 - 180), 0.01, where)

    def test_a_drive_across_a_utm_zone_boundary_is_refused(self):
        # The golden image as an EPSG:4326 map (~170 m) across lon -72, the 18N / 19N boundary: the
        # second fix's crop is warped to 19N, which the filter's frame (18N) cannot place.
        ll = os.path.join(self.d, 'boundary.tif')
        gdal('gdal_translate', '-q', '-a_srs', 'EPSG:4326', '-a_ullr', '-72.001', '40.7008', '-71.999', '40.6992',
             MAP, ll)
        frames = os.path.join(self.d, 'boundary.csv')
        with open(frames, 'w') as f:
            f.write('ground,timestamp,lat,lon\n%s,0,40.7,-72.0003\n%s,1,40.7,-71.9997\n'
                    % (os.path.abspath(GROUND), os.path.abspath(GROUND)))
        out = os.path.join(self.d, 'boundary.jsonl')
        rc, _, stderr = run('track', '--model', VIGOR, '--map', ll, '--frames', frames, '--out', out)
        self.assertEqual(rc, 1, stderr)
        self.assertIn('boundary.csv:3', stderr)
        self.assertIn('utm:19N', stderr)
        self.assertIn("not north-up with square pixels in the filter's frame (utm:18N", stderr)
        self.assertIn('UTM zone boundary', stderr)
        self.assertFalse(os.path.exists(out))


if __name__ == '__main__':
    unittest.main(argv=sys.argv[:1], verbosity=2)
