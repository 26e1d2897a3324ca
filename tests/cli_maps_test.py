#!/usr/bin/env python3
"""End-to-end tests of GDAL maps in `ccvpe estimate` and `ccvpe track` (standard
library and gdal-bin's gdal_translate / gdalbuildvrt only).

    cli_maps_test.py CCVPE_BINARY MODELS_DIR DATA_DIR

The maps are the golden aerial image geo-referenced here: in UTM 16N (the same
pixels as a --world-file map, so both paths must agree), in RD New (a worked
example), as a 2 x 2 VRT mosaic, and as a VRT repeating a 1280 px tile 30 x 30
times (38,400^2 virtual pixels) for the memory bound.
"""
import json
import math
import os
import subprocess
import tempfile
import unittest

from cli_common import AERIAL, CCVPE, GROUND, VIGOR, run

PX = 0.2
E0, N0 = 583000.0, 4508000.0  # UTM 18N, as cli_track_test.py


def gdal(*args):
    p = subprocess.run(list(args), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return p


def estimate(*args):
    rc, out, err = run('estimate', '--model', VIGOR, '--ground', GROUND, '--threads', '2', '--json', '-', *args)
    return rc, (json.loads(out) if rc == 0 else None), err


class Maps(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.d = cls.tmp.name
        # The golden image as a UTM 18N GeoTIFF and as PNG + world file: the same map.
        cls.tif = os.path.join(cls.d, 'utm.tif')
        gdal('gdal_translate', '-q', '-co', 'TILED=YES', '-a_srs', 'EPSG:32618', '-a_ullr', str(E0), str(N0),
             str(E0 + 640 * PX), str(N0 - 640 * PX), AERIAL, cls.tif)
        cls.world = os.path.join(cls.d, 'map.pgw')
        with open(cls.world, 'w') as f:
            f.write('%r\n0\n0\n%r\n%r\n%r\n' % (PX, -PX, E0 + PX / 2, N0 - PX / 2))

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def fix_at(self, u, v):
        """lat, lon of map pixel (u, v), from the world-file path's geo block (an independent reference)."""
        rc, j, err = estimate('--aerial', AERIAL, '--world-file', self.world, '--utm-zone', '18N')
        self.assertEqual(rc, 0, err)
        # geo of the estimate's pixel; shift by the metres between: small, so use the local scale
        du, dv = u - j['pixel']['u'], v - j['pixel']['v']
        lat = j['geo']['lat'] - dv * PX / 111132.0
        lon = j['geo']['lon'] + du * PX / (111320.0 * math.cos(math.radians(lat)))
        return lat, lon

    def test_geotiff_agrees_with_the_world_file_path(self):
        lat, lon = self.fix_at(420, 470)
        rc, g, err = estimate('--map', self.tif, '--gnss', '%.9f,%.9f' % (lat, lon))
        self.assertEqual(rc, 0, err)
        rc, w, err = estimate('--map', AERIAL, '--world-file', self.world, '--utm-zone', '18N',
                              '--gnss', '%.9f,%.9f' % (lat, lon))
        self.assertEqual(rc, 0, err)
        self.assertEqual(g['crop']['x'], w['crop']['x'])
        self.assertEqual(g['crop']['y'], w['crop']['y'])
        self.assertEqual(g['crop']['width'], w['crop']['width'])
        self.assertFalse(g['crop']['warped'])
        # the same network input: the same estimate
        for k in ('pixel', 'heading_deg', 'probability', 'map_cell'):
            self.assertEqual(g[k], w[k], k)
        self.assertAlmostEqual(g['map_pixel']['u'], w['map_pixel']['u'], places=6)
        # positions 1 mm, headings 1e-6 rad
        dlat = (g['geo']['lat'] - w['geo']['lat']) * 111132.0
        dlon = (g['geo']['lon'] - w['geo']['lon']) * 111320.0 * math.cos(math.radians(lat))
        self.assertLess(math.hypot(dlat, dlon), 1e-3)
        self.assertLess(abs(g['geo']['heading_true_deg'] - w['geo']['heading_true_deg']), math.degrees(1e-6))
        self.assertEqual(g['map_crs']['crs'], 'EPSG:32618')
        self.assertAlmostEqual(g['map_crs']['x'], E0 + PX * g['map_pixel']['u'], places=4)
        self.assertAlmostEqual(g['map_crs']['y'], N0 - PX * g['map_pixel']['v'], places=4)
        # enu: UTM of the estimate (zone 18 here), the same in both paths
        for j in (g, w):
            e = j['enu']
            self.assertEqual(e['frame'], 'utm:18N')
            self.assertAlmostEqual(e['x_m'], j['geo']['utm']['easting'], places=6)
            self.assertTrue(-math.pi < e['yaw_rad'] <= math.pi)
            c = e['covariance']
            self.assertEqual(len(c), 9)
            self.assertAlmostEqual(c[1], c[3], places=9)
            self.assertGreater(c[8], 0)
        self.assertAlmostEqual(g['enu']['yaw_rad'], w['enu']['yaw_rad'], places=6)
        for a, b in zip(g['enu']['covariance'], w['enu']['covariance']):
            self.assertAlmostEqual(a, b, delta=1e-6 * max(1, abs(b)))

    def test_rd_new_worked_example_and_local_frame(self):
        rd = os.path.join(self.d, 'rd.tif')
        # 0.12 m pixels, the Amersfoort origin (155000, 463000) at the image centre (docs/maps.md's example)
        gdal('gdal_translate', '-q', '-co', 'TILED=YES', '-a_srs', 'EPSG:28992', '-a_ullr', '154961.6', '463038.4',
             '155038.4', '462961.6', AERIAL, rd)
        rc, j, err = estimate('--map', rd, '--gnss', '52.1551723,5.3872035', '--enu-origin', '52.15,5.38,10')
        self.assertEqual(rc, 0, err)
        self.assertEqual(j['map_crs']['crs'], 'EPSG:28992')
        self.assertEqual(j['enu']['frame'], 'local:52.15,5.38,10')
        # the estimate is within the crop, so within ~60 m of the origin; the plane's origin is ~900 m away
        self.assertLess(abs(j['map_crs']['x'] - 155000), 40)
        self.assertLess(abs(j['map_crs']['y'] - 463000), 40)
        # the geo block's lat / lon in the origin's tangent plane, by ECEF (WGS 84), at the origin's height
        def ecef(lat, lon, h):
            a, f = 6378137.0, 1 / 298.257223563
            e2 = f * (2 - f)
            p, l = math.radians(lat), math.radians(lon)
            n = a / math.sqrt(1 - e2 * math.sin(p) ** 2)
            return ((n + h) * math.cos(p) * math.cos(l), (n + h) * math.cos(p) * math.sin(l),
                    (n * (1 - e2) + h) * math.sin(p))
        o, q = ecef(52.15, 5.38, 10), ecef(j['geo']['lat'], j['geo']['lon'], 10)
        d = [b - a for a, b in zip(o, q)]
        p0, l0 = math.radians(52.15), math.radians(5.38)
        east = -math.sin(l0) * d[0] + math.cos(l0) * d[1]
        north = (-math.sin(p0) * math.cos(l0) * d[0] - math.sin(p0) * math.sin(l0) * d[1] + math.cos(p0) * d[2])
        self.assertLess(abs(j['enu']['x_m'] - east), 1e-3)
        self.assertLess(abs(j['enu']['y_m'] - north), 1e-3)
        self.assertGreater(math.hypot(east, north), 400)

    def test_seams_of_a_vrt_mosaic(self):
        tiles = []
        for ty in range(2):
            for tx in range(2):
                t = os.path.join(self.d, 'tile%d%d.tif' % (tx, ty))
                gdal('gdal_translate', '-q', '-srcwin', str(320 * tx), str(320 * ty), '320', '320', self.tif, t)
                tiles.append(t)
        vrt = os.path.join(self.d, 'mosaic.vrt')
        gdal('gdalbuildvrt', '-q', vrt, *tiles)
        lat, lon = self.fix_at(320, 320)
        rc, m, err = estimate('--map', vrt, '--gnss', '%.9f,%.9f' % (lat, lon), '--dump', os.path.join(self.d, 'dm'))
        self.assertEqual(rc, 0, err)
        rc, w, err = estimate('--map', self.tif, '--gnss', '%.9f,%.9f' % (lat, lon), '--dump', os.path.join(self.d, 'dw'))
        self.assertEqual(rc, 0, err)
        self.assertEqual(m['crop'], w['crop'])
        for name in ('logits', 'heatmap', 'orientation'):
            with open(os.path.join(self.d, 'dm', name + '.npy'), 'rb') as a, \
                    open(os.path.join(self.d, 'dw', name + '.npy'), 'rb') as b:
                self.assertEqual(a.read(), b.read(), name)

    def test_xyz_tile_folder_through_gdal_wms_xml(self):
        # a Web-Mercator GeoTIFF (0.3 m grid, 384 m) cut into an XYZ folder at zoom 19 by gdal2tiles
        R, x0, y0 = 6378137.0, -8236600.0, 4975600.0
        wm = os.path.join(self.d, 'wm.tif')
        gdal('gdal_translate', '-q', '-outsize', '1280', '1280', '-a_srs', 'EPSG:3857', '-a_ullr', str(x0), str(y0),
             str(x0 + 384), str(y0 - 384), AERIAL, wm)
        xyz = os.path.join(self.d, 'xyz')
        gdal('gdal2tiles.py', '--xyz', '-q', '-z', '19', wm, xyz)
        xml = os.path.join(self.d, 'xyz.xml')
        with open(xml, 'w') as f:
            f.write('<GDAL_WMS><Service name="TMS"><ServerUrl>file://%s/${z}/${x}/${y}.png</ServerUrl></Service>'
                    '<DataWindow><UpperLeftX>-20037508.34</UpperLeftX><UpperLeftY>20037508.34</UpperLeftY>'
                    '<LowerRightX>20037508.34</LowerRightX><LowerRightY>-20037508.34</LowerRightY>'
                    '<TileLevel>19</TileLevel><TileCountX>1</TileCountX><TileCountY>1</TileCountY>'
                    '<YOrigin>top</YOrigin></DataWindow><Projection>EPSG:3857</Projection>'
                    '<BlockSizeX>256</BlockSizeX><BlockSizeY>256</BlockSizeY><BandsCount>4</BandsCount>'
                    '<ZeroBlockHttpCodes>204,404</ZeroBlockHttpCodes></GDAL_WMS>\n' % os.path.abspath(xyz))
        x, y = x0 + 192, y0 - 192  # the map's centre, spherical Mercator in closed form
        lat, lon = math.degrees(math.atan(math.sinh(y / R))), math.degrees(x / R)
        rc, j, err = estimate('--map', xml, '--gnss', '%.9f,%.9f' % (lat, lon))
        self.assertEqual(rc, 0, err)
        self.assertFalse(j['crop']['warped'])
        self.assertEqual(j['crop']['nodata_fraction'], 0)
        self.assertEqual(j['map_crs']['crs'], 'EPSG:3857')
        # 72.5 m of ground at 0.2986 m * cos(lat) per pixel
        self.assertAlmostEqual(j['crop']['width'], 72.479 / (156543.03392 / 2 ** 19 * math.cos(math.radians(lat))),
                               delta=1)

    @unittest.skipIf(os.environ.get('CCVPE_SANITIZED'), "a sanitizer's shadow memory counts in peak RSS")
    def test_memory_on_a_30x30_repeated_tile_vrt(self):
        tile = os.path.join(self.d, 'big-tile.tif')
        gdal('gdal_translate', '-q', '-outsize', '1280', '1280', '-co', 'TILED=YES', '-a_srs', 'EPSG:32618',
             '-a_ullr', str(E0), str(N0), str(E0 + 1280 * 0.1), str(N0 - 1280 * 0.1), AERIAL, tile)
        n, side = 30, 1280
        vrt = os.path.join(self.d, 'big.vrt')
        with open(vrt, 'w') as f:
            f.write('<VRTDataset rasterXSize="%d" rasterYSize="%d">\n' % (n * side, n * side))
            f.write('<SRS>EPSG:32618</SRS>\n<GeoTransform>%r, 0.1, 0, %r, 0, -0.1</GeoTransform>\n' % (E0, N0))
            for b in (1, 2, 3):
                f.write('<VRTRasterBand dataType="Byte" band="%d">\n' % b)
                for ty in range(n):
                    for tx in range(n):
                        f.write('<SimpleSource><SourceFilename relativeToVRT="1">big-tile.tif</SourceFilename>'
                                '<SourceBand>%d</SourceBand><SrcRect xOff="0" yOff="0" xSize="%d" ySize="%d"/>'
                                '<DstRect xOff="%d" yOff="%d" xSize="%d" ySize="%d"/></SimpleSource>\n'
                                % (b, side, side, tx * side, ty * side, side, side))
                f.write('</VRTRasterBand>\n')
            f.write('</VRTDataset>\n')
        # A fix on the seams at the mosaic's middle (pixel 19200, 19200): 1920 m east / south of the corner.
        lat, lon = self.fix_at(320, 320)
        lat -= 1920 / 111132.0 - 320 * PX / 111132.0
        lon += (1920 - 320 * PX) / (111320.0 * math.cos(math.radians(lat)))
        p = subprocess.Popen([CCVPE, 'estimate', '--model', VIGOR, '--ground', GROUND, '--threads', '2', '--map', vrt,
                              '--gnss', '%.9f,%.9f' % (lat, lon), '--json', os.path.join(self.d, 'big.json')],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        err = p.stderr.read().decode()
        _, status, usage = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
        p.stderr.close()
        self.assertEqual(os.waitstatus_to_exitcode(status), 0, err)
        with open(os.path.join(self.d, 'big.json')) as f:
            c = json.load(f)['crop']
        self.assertTrue(c['x'] < 19200 < c['x'] + c['width'], c)
        peak_mb = usage.ru_maxrss / 1024  # KiB on Linux
        print('\n  30 x 30 tile VRT (38400^2 px): estimate peak RSS %.0f MB' % peak_mb)
        self.assertLessEqual(peak_mb, 450)

    def assert_fails(self, args, *needles, code=1):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, 'pose.json')
            rc, _, err = run('estimate', '--model', VIGOR, '--ground', GROUND, '--json', out, *args)
            self.assertEqual(rc, code, err)
            self.assertEqual(len(err.strip().splitlines()), 1, err)
            self.assertTrue(err.startswith('ccvpe: error: '), err)
            for n in needles:
                self.assertIn(n, err)
            self.assertEqual(os.listdir(d), [])

    def test_errors(self):
        lat, lon = self.fix_at(320, 320)
        gnss = '%.9f,%.9f' % (lat, lon)
        png = os.path.join(self.d, 'plain.png')
        with open(AERIAL, 'rb') as a, open(png, 'wb') as b:
            b.write(a.read())
        with open(os.path.join(self.d, 'plain.pgw'), 'w') as f:
            f.write('%r\n0\n0\n%r\n%r\n%r\n' % (PX, -PX, E0 + PX / 2, N0 - PX / 2))
        self.assert_fails(['--map', png, '--gnss', gnss], 'plain.png', 'no CRS', '--map-crs', code=2)
        self.assert_fails(['--map', AERIAL, '--gnss', gnss], 'aerial.png', 'no geotransform', '--world-file', code=2)
        rc, j, err = estimate('--map', png, '--map-crs', 'EPSG:32618', '--gnss', gnss)
        self.assertEqual(rc, 0, err)
        self.assert_fails(['--map', png, '--map-crs', 'EPSG:999999', '--gnss', gnss], 'EPSG:999999', 'unknown CRS')
        self.assert_fails(['--map', self.tif, '--gnss', '%.9f,%.9f' % (lat + 0.01, lon)], 'off the map', 'utm.tif')
        cut = os.path.join(self.d, 'cut.tif')
        with open(self.tif, 'rb') as a, open(cut, 'wb') as b:
            b.write(a.read()[:os.path.getsize(self.tif) // 2])
        self.assert_fails(['--map', cut, '--gnss', gnss], 'cut.tif')
        gone = os.path.join(self.d, 'gone.tif')
        gdal('gdal_translate', '-q', self.tif, gone)
        vrt = os.path.join(self.d, 'gone.vrt')
        gdal('gdalbuildvrt', '-q', vrt, gone)
        os.remove(gone)
        self.assert_fails(['--map', vrt, '--gnss', gnss], 'gone.vrt', 'gone.tif')
        coarse = os.path.join(self.d, 'coarse.tif')
        gdal('gdal_translate', '-q', '-a_srs', 'EPSG:32618', '-a_ullr', str(E0), str(N0), str(E0 + 640),
             str(N0 - 640), AERIAL, coarse)
        lat_c, lon_c = self.fix_at(320, 320)
        self.assert_fails(['--map', coarse, '--gnss', '%.9f,%.9f' % (lat_c, lon_c)], 'too coarse', 'upsampled')

    def test_nodata_warning_and_error(self):
        holes = os.path.join(self.d, 'holes.tif')
        # a VRT of nodata 0 that shows only the left 400 columns of a 640-wide canvas
        left = os.path.join(self.d, 'left.tif')
        gdal('gdal_translate', '-q', '-srcwin', '0', '0', '400', '640', self.tif, left)
        gdal('gdalbuildvrt', '-q', '-te', str(E0), str(N0 - 640 * PX), str(E0 + 640 * PX), str(N0), '-vrtnodata', '0',
             '-srcnodata', 'None', holes.replace('.tif', '.vrt'), left)
        vrt = holes.replace('.tif', '.vrt')
        lat, lon = self.fix_at(560, 320)  # the 362 px crop: columns 278..639, 240 beyond the tile's 400
        self.assert_fails(['--map', vrt, '--gnss', '%.9f,%.9f' % (lat, lon)], 'nodata', '50%')
        lat, lon = self.fix_at(330, 320)  # columns 149..510: 111 of 362 (31%) nodata
        rc, j, err = estimate('--map', vrt, '--gnss', '%.9f,%.9f' % (lat, lon))
        self.assertEqual(rc, 0, err)
        self.assertGreater(j['crop']['nodata_fraction'], 0)
        self.assertIn('nodata', ' '.join(j['warnings']))
        self.assertIn('ccvpe: warning: map crop is', err)


class TrackOnMosaic(unittest.TestCase):
    def test_track_across_seams(self):
        with tempfile.TemporaryDirectory() as d:
            src = os.path.join(d, 'utm.tif')
            gdal('gdal_translate', '-q', '-co', 'TILED=YES', '-a_srs', 'EPSG:32618', '-a_ullr', str(E0), str(N0),
                 str(E0 + 640 * PX), str(N0 - 640 * PX), AERIAL, src)
            tiles = []
            for ty in range(2):
                for tx in range(2):
                    t = os.path.join(d, 't%d%d.tif' % (tx, ty))
                    gdal('gdal_translate', '-q', '-srcwin', str(320 * tx), str(320 * ty), '320', '320', src, t)
                    tiles.append(t)
            vrt = os.path.join(d, 'mosaic.vrt')
            gdal('gdalbuildvrt', '-q', vrt, *tiles)
            world = os.path.join(d, 'map.pgw')
            with open(world, 'w') as f:
                f.write('%r\n0\n0\n%r\n%r\n%r\n' % (PX, -PX, E0 + PX / 2, N0 - PX / 2))
            # three fixes near the centre, across the seams, from the map's own geo via estimate
            rc, j, err = estimate('--aerial', AERIAL, '--world-file', world, '--utm-zone', '18N')
            self.assertEqual(rc, 0, err)
            lat0 = j['geo']['lat'] - (320 - j['pixel']['v']) * PX / 111132.0
            lon0 = j['geo']['lon'] + (320 - j['pixel']['u']) * PX / (111320.0 * math.cos(math.radians(lat0)))
            frames = os.path.join(d, 'frames.csv')
            with open(frames, 'w') as f:
                f.write('ground,timestamp,lat,lon\n')
                for k in range(3):
                    f.write('%s,%d,%.9f,%.9f\n' % (GROUND, k, lat0 + (k - 1) * 2e-5, lon0 + (k - 1) * 2e-5))
            outs = []
            for args in (['--map', vrt], ['--map', src], ['--map', AERIAL, '--world-file', world, '--utm-zone', '18N']):
                out = os.path.join(d, 'poses%d.jsonl' % len(outs))
                rc, _, err = run('track', '--model', VIGOR, '--frames', frames, '--out', out, '--threads', '2', *args)
                self.assertEqual(rc, 0, err)
                with open(out) as f:
                    outs.append([json.loads(line) for line in f])
            for a, b, c in zip(*outs):
                self.assertEqual(a['crop'], b['crop'])
                self.assertEqual(a['crop'], c['crop'])
                self.assertEqual(a['single']['probability'], c['single']['probability'])
                self.assertEqual(a['single']['enu']['frame'], 'utm:18N')
                self.assertAlmostEqual(a['single']['enu']['x_m'], c['single']['enu']['x_m'], places=3)
                self.assertAlmostEqual(a['filtered']['enu']['yaw_rad'], c['filtered']['enu']['yaw_rad'], places=6)
                self.assertEqual(len(a['filtered']['enu']['covariance']), 9)


if __name__ == '__main__':
    import sys
    unittest.main(argv=sys.argv[:1], verbosity=2)
