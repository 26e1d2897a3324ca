"""pytest tests of the Python module ccvpe (python/), run by ctest as

    CCVPE_MODELS=build/models CCVPE_DATA=tests/data CCVPE_CLI=build/ccvpe PYTHONPATH=build/python \
        /usr/bin/python3 -m pytest tests/python_test.py

The golden cases through Python against the golden tensors (tolerances of
test_golden.cpp) and against `ccvpe estimate --dump/--json` bit for bit; the
input layouts (strides, PIL, BGR) against the file path; the exceptions; the
GIL released while estimating. Estimates are the slow part: their results
are shared between tests through module-scoped fixtures.
"""
import ast
import gc
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import pytest
from PIL import Image

import ccvpe

MODELS = os.environ['CCVPE_MODELS']
DATA = os.environ['CCVPE_DATA']
CLI = os.environ.get('CCVPE_CLI')  # unset when the CLI is not built
GOLDEN = os.path.join(DATA, 'golden')
CASES = {'vigor-pano': 'vigor', 'kitti': 'kitti', 'oxford': 'oxford'}
GROUND = os.path.join(GOLDEN, 'vigor-pano', 'ground.png')
AERIAL = os.path.join(GOLDEN, 'vigor-pano', 'aerial.png')
# Options of the golden runs (maps unaffected; the CLI comparison covers them).
GOLDEN_OPTIONS = {'vigor-pano': dict(geo_tile='40.75,-73.99,20', top_k=4, refine=True), 'kitti': {}, 'oxford': {}}
needs_cli = pytest.mark.skipif(not CLI, reason='the ccvpe CLI is not built (CCVPE_BUILD_CLI=OFF)')


def first_difference(got, want):
    """'' when equal, else the first index that differs and both values."""
    if got.shape != want.shape or got.dtype != want.dtype:
        return 'shape/dtype %s %s != %s %s' % (got.shape, got.dtype, want.shape, want.dtype)
    bad = np.argwhere(got != want)
    if len(bad) == 0:
        return ''
    i = tuple(bad[0])
    return '%d elements differ, first at %s: %r != %r' % (len(bad), i, got[i], want[i])


def assert_same_maps(got, want):
    for name in ('logits', 'heatmap', 'orientation'):
        d = first_difference(getattr(got, name), getattr(want, name))
        assert not d, name + ': ' + d
    assert (got.row, got.col, got.heading_deg, got.probability) == (want.row, want.col, want.heading_deg,
                                                                     want.probability)


@pytest.fixture(scope='module')
def models():
    return {name: ccvpe.Model(os.path.join(MODELS, name + '-s1.ccvpe')) for name in ('vigor', 'kitti', 'oxford')}


@pytest.fixture(scope='module')
def golden(models):
    """case -> Estimate from the case's PNG paths, threads=2, with the matching volumes."""
    out = {}
    for case, model in CASES.items():
        folder = os.path.join(GOLDEN, case)
        out[case] = models[model].estimate(os.path.join(folder, 'ground.png'), os.path.join(folder, 'aerial.png'),
                                           threads=2, scores=True, **GOLDEN_OPTIONS[case])
    return out


def golden_tensor(case, name):
    return np.load(os.path.join(GOLDEN, case, name + '.npy'))


def run_cli(*args, dump=None):
    """ccvpe estimate ARGS --json -> (parsed JSON, {dump name: array})."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [CLI, 'estimate', *args, '--json', os.path.join(d, 'pose.json')]
        if dump:
            cmd += ['--dump', os.path.join(d, 'dump')]
        p = subprocess.run(cmd, capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        with open(os.path.join(d, 'pose.json')) as f:
            j = json.load(f)
        arrays = {}
        if dump:
            for name in os.listdir(os.path.join(d, 'dump')):
                arrays[name[:-4]] = np.load(os.path.join(d, 'dump', name))
        return j, arrays


def assert_matches_cli_json(e, j):
    """Every number of the CLI's JSON equals the Python estimate's (JSON doubles round-trip exactly)."""
    assert (e.row, e.col) == (j['map_cell']['row'], j['map_cell']['col'])
    assert (e.u, e.v) == (j['pixel']['u'], j['pixel']['v'])
    assert (e.aerial_width, e.aerial_height) == (j['aerial_size']['width'], j['aerial_size']['height'])
    for name in ('heading_deg', 'native_angle_deg', 'probability', 'metres_per_cell', 'confidence',
                 'confidence_radius_m'):
        assert getattr(e, name) == j[name], name
    assert e.warnings == j['warnings']
    if j['uncertainty'] is None:
        assert e.uncertainty is None
    else:
        assert [list(r) for r in e.uncertainty.cov_xy_m2] == j['uncertainty']['cov_xy_m2']
        assert e.uncertainty.radius95_m == j['uncertainty']['radius95_m']
    if 'pixel_refined' in j:
        assert (e.u_refined, e.v_refined) == (j['pixel_refined']['u'], j['pixel_refined']['v'])
    else:
        assert e.u_refined is None and e.v_refined is None
    assert len(e.modes) == len(j['modes'])
    for m, jm in zip(e.modes, j['modes']):
        assert (m.rank, m.row, m.col) == (jm['rank'], jm['map_cell']['row'], jm['map_cell']['col'])
        assert (m.u, m.v, m.probability, m.mass, m.heading_deg) == (
            jm['pixel']['u'], jm['pixel']['v'], jm['probability'], jm['mass'], jm['heading_deg'])
        if 'pixel_refined' in jm:
            assert (m.u_refined, m.v_refined) == (jm['pixel_refined']['u'], jm['pixel_refined']['v'])
        assert_same_geo(m.geo, jm.get('geo'))
    assert_same_geo(e.geo, j.get('geo'))
    if 'geo' in j:
        assert e.geo_reference == j['geo']['reference']
    if 'crop' in j:
        c = j['crop']
        assert (e.crop.x, e.crop.y, e.crop.width, e.crop.height, e.crop.shifted) == (
            c['x'], c['y'], c['width'], c['height'], c['shifted'])
        assert (e.map_u, e.map_v) == (j['map_pixel']['u'], j['map_pixel']['v'])
    else:
        assert e.crop is None and e.map_u is None


def assert_same_geo(g, jg):
    if jg is None:
        assert g is None
        return
    assert (g.lat, g.lon, g.heading_true_deg, g.metres_per_pixel) == (
        jg['lat'], jg['lon'], jg['heading_true_deg'], jg['metres_per_pixel'])
    u = jg['utm']
    assert (g.utm_zone, g.northern, g.easting, g.northing) == (u['zone'], u['northern'], u['easting'], u['northing'])


def assert_same_dumps(e, dumps):
    """Python's maps equal the CLI's --dump ([1, C, H, W]) bit for bit."""
    assert not first_difference(e.logits, dumps['logits'][0, 0]), 'logits'
    assert not first_difference(e.heatmap, dumps['heatmap'][0, 0]), 'heatmap'
    assert not first_difference(e.orientation, dumps['orientation'][0].transpose(1, 2, 0)), 'orientation'
    if e.scores:
        for k, s in enumerate(e.scores, 1):
            d = first_difference(s, dumps['scores%d' % k][0].transpose(1, 2, 0))
            assert not d, 'scores%d: %s' % (k, d)


# ---- golden cases ----------------------------------------------------------

@pytest.mark.parametrize('case', list(CASES))
def test_golden_case_matches_the_reference(golden, case):
    e = golden[case]
    want_logits = golden_tensor(case, 'logits')[0, 0]
    assert e.logits.shape == (512, 512) and e.logits.dtype == np.float32
    diff = np.abs(e.logits.astype(np.float64) - want_logits)
    assert diff.max() <= 1e-3, 'logits: max |diff| %g at %s' % (diff.max(), np.unravel_index(diff.argmax(), diff.shape))
    # The orientation criterion of test_golden.cpp: 1e-3 except at most 1 pixel in 10^4 (none over 0.25),
    # 1e-4 at the reference's arg-max cell.
    want_ori = golden_tensor(case, 'orientation')[0].transpose(1, 2, 0)
    odiff = np.abs(e.orientation.astype(np.float64) - want_ori).max(axis=2)
    assert (odiff > 1e-3).sum() * 10000 <= odiff.size, '%d pixels over 1e-3' % (odiff > 1e-3).sum()
    assert odiff.max() <= 0.25
    with open(os.path.join(GOLDEN, case, 'case.json')) as f:
        ref = json.load(f)['reference_decode']
    assert odiff[ref['row'], ref['col']] <= 1e-4
    # The arg-max cell, or a near-tie (reference logit within 1e-4 of the reference maximum).
    if (e.row, e.col) != (ref['row'], ref['col']):
        assert want_logits[ref['row'], ref['col']] - want_logits[e.row, e.col] <= 1e-4, (e.row, e.col)
    assert e.probability == pytest.approx(ref['prob'], rel=1e-3)
    assert e.native_angle_deg == pytest.approx(ref['angle_deg'], abs=0.05)
    heading = (360 - ref['angle_deg']) % 360 if case == 'vigor-pano' else ref['angle_deg']
    assert e.heading_deg == pytest.approx(heading, abs=0.05)
    assert e.u == (e.col + 0.5) * e.aerial_width / 512 and e.v == (e.row + 0.5) * e.aerial_height / 512
    assert e.heatmap.sum(dtype=np.float64) == pytest.approx(1, abs=1e-4)
    assert e.modes[0].row == e.row and e.modes[0].col == e.col
    for k in (1, 6):
        sdiff = np.abs(e.scores[k - 1].transpose(2, 0, 1) - golden_tensor(case, 'scores%d' % k)[0]).max()
        assert sdiff <= 1e-4, 'scores%d: max |diff| %g' % (k, sdiff)


@needs_cli
@pytest.mark.parametrize('case', list(CASES))
def test_golden_case_equals_the_cli_dump(golden, case):
    folder = os.path.join(GOLDEN, case)
    args = ['--model', os.path.join(MODELS, CASES[case] + '-s1.ccvpe'), '--ground', os.path.join(folder, 'ground.png'),
            '--aerial', os.path.join(folder, 'aerial.png'), '--threads', '2']
    if case == 'vigor-pano':
        args += ['--geo-tile', '40.75,-73.99,20', '--top-k', '4', '--refine']
    j, dumps = run_cli(*args, dump=True)
    assert_same_dumps(golden[case], dumps)
    assert_matches_cli_json(golden[case], j)


@needs_cli
def test_heading_prior_and_world_file_equal_the_cli(models):
    with tempfile.TemporaryDirectory() as d:
        pgw = pathlib.Path(d) / 'aerial.pgw'
        pgw.write_text('0.2\n0\n0\n-0.2\n500000.1\n5500000.1\n')
        e = models['vigor'].estimate(GROUND, AERIAL, threads=2, heading_prior=250, prior_halfwidth=40,
                                     world_file=pgw, utm_zone='32N', nms_radius_m=2.5, confidence_radius_m=1.5)
        j, dumps = run_cli('--model', os.path.join(MODELS, 'vigor-s1.ccvpe'), '--ground', GROUND, '--aerial', AERIAL,
                           '--threads', '2', '--heading-prior', '250', '--prior-halfwidth', '40', '--world-file', str(pgw),
                           '--utm-zone', '32N', '--nms-radius-m', '2.5', '--confidence-radius-m', '1.5', dump=True)
    assert_same_dumps(e, dumps)
    assert_matches_cli_json(e, j)
    assert e.to_dict() == without_names(j)
    assert e.geo.utm_zone == 32 and e.geo.northern


@needs_cli
def test_aerial_heading_equals_the_cli(models):
    folder = os.path.join(GOLDEN, 'kitti')
    g, a = os.path.join(folder, 'ground.png'), os.path.join(folder, 'aerial.png')
    e = models['kitti'].estimate(g, a, threads=2, aerial_heading=30)
    j, dumps = run_cli('--model', os.path.join(MODELS, 'kitti-s1.ccvpe'), '--ground', g, '--aerial', a,
                       '--threads', '2', '--aerial-heading', '30', dump=True)
    assert e.to_dict() == without_names(j)
    assert j['aerial_turn_deg'] == -60 and j['aerial_heading_deg'] == 30
    with pytest.raises(ccvpe.Error, match='north-up'):
        models['vigor'].estimate(GROUND, AERIAL, aerial_heading=30)
    with pytest.raises(ValueError, match='aerial_heading'):
        models['kitti'].estimate(g, a, aerial_heading=float('nan'))


@needs_cli
def test_map_crop_around_gnss_equals_the_cli(models):
    # aerial.png as a zoom-19 tile: VIGOR's 72.5 m are 320 px of it (cli_test.py)
    e = models['vigor'].estimate(GROUND, map=AERIAL, geo_tile=(40.75, -73.99, 19), gnss=(40.75, -73.99), threads=2)
    j, dumps = run_cli('--model', os.path.join(MODELS, 'vigor-s1.ccvpe'), '--ground', GROUND, '--map', AERIAL,
                       '--geo-tile', '40.75,-73.99,19', '--gnss', '40.75,-73.99', '--threads', '2', dump=True)
    assert_same_dumps(e, dumps)
    assert_matches_cli_json(e, j)
    assert e.to_dict() == without_names(j)
    assert (e.crop.width, e.aerial_width) == (320, 320)


def without_names(j):
    """The --json object without the input file names (what Estimate.to_dict() leaves out)."""
    return {k: v for k, v in j.items() if k not in ('model', 'ground', 'aerial')}


# ---- GDAL maps and the Localizer ---------------------------------------------

needs_gdal = pytest.mark.skipif(not shutil.which('gdal_translate'), reason='gdal-bin is not installed')
E0, N0, PX = 583000.0, 4508000.0, 0.2  # the golden aerial image as a 0.2 m UTM 18N map (top-left corner)


def latlon(pixels):
    """Map pixels (u, v) -> [(lat, lon)] in UTM 18N, by gdaltransform (independent of the library)."""
    text = ''.join('%r %r\n' % (E0 + PX * u, N0 - PX * v) for u, v in pixels)
    out = subprocess.run(['gdaltransform', '-s_srs', 'EPSG:32618', '-t_srs', 'EPSG:4326', '-output_xy'], input=text,
                         capture_output=True, text=True, check=True).stdout.split()
    return [(float(out[2 * i + 1]), float(out[2 * i])) for i in range(len(pixels))]


@pytest.fixture(scope='module')
def utm_maps(tmp_path_factory):
    """png (+ pgw), tif (GeoTIFF) and vrt (two GeoTIFF tiles split at column 400) of the golden aerial image."""
    d = tmp_path_factory.mktemp('maps')
    m = {'png': str(d / 'map.png'), 'pgw': str(d / 'map.pgw'), 'tif': str(d / 'map.tif'), 'vrt': str(d / 'map.vrt')}
    shutil.copy(AERIAL, m['png'])
    with open(m['pgw'], 'w') as f:
        f.write('%r\n0\n0\n%r\n%r\n%r\n' % (PX, -PX, E0 + PX / 2, N0 - PX / 2))
    ullr = ['-a_ullr', str(E0), str(N0), str(E0 + 640 * PX), str(N0 - 640 * PX)]
    subprocess.run(['gdal_translate', '-q', '-a_srs', 'EPSG:32618', *ullr, AERIAL, m['tif']], check=True)
    tiles = [str(d / 'left.tif'), str(d / 'right.tif')]
    subprocess.run(['gdal_translate', '-q', '-srcwin', '0', '0', '400', '640', m['tif'], tiles[0]], check=True)
    subprocess.run(['gdal_translate', '-q', '-srcwin', '400', '0', '240', '640', m['tif'], tiles[1]], check=True)
    subprocess.run(['gdalbuildvrt', '-q', m['vrt'], *tiles], check=True)
    return m


def drive_rows(pixels):
    """(timestamp, lat, lon, odometry, truth) of a short drive through these map pixels."""
    fixes = latlon(pixels)
    truths = latlon([(u + 3, v - 2) for u, v in pixels])
    return [(0.5 * k, lat, lon, None if k == 0 else (1.2, 0.05, 2.0), truths[k] + (45.0,))
            for k, (lat, lon) in enumerate(fixes)]


def run_track(tmp_path, map_args, rows, *options):
    frames = tmp_path / 'frames.csv'
    with open(frames, 'w') as f:
        f.write('ground,timestamp,lat,lon,odom_forward_m,odom_right_m,odom_yaw_deg,gt_lat,gt_lon,gt_heading_deg\n')
        for t, lat, lon, odo, truth in rows:
            f.write(','.join([GROUND, repr(t), repr(lat), repr(lon)] + [repr(x) for x in odo or ('', '', '')]
                             + [repr(x) for x in truth]).replace("''", '') + '\n')
    out = tmp_path / 'poses.jsonl'
    p = subprocess.run([CLI, 'track', '--model', os.path.join(MODELS, 'vigor-s1.ccvpe'), *map_args, '--frames',
                        str(frames), '--out', str(out), '--odometry', *options], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return [json.loads(line) for line in open(out)]


@needs_cli
@needs_gdal
@pytest.mark.parametrize('which', ['png', 'tif', 'vrt'])
def test_localizer_equals_ccvpe_track(models, utm_maps, tmp_path, which):
    rows = drive_rows([(185, 320), (190, 318), (196, 313), (203, 309)])
    if which == 'png':  # every default, as ccvpe track's
        map_args = ['--map', utm_maps['png'], '--world-file', utm_maps['pgw'], '--utm-zone', '18N']
        loc = ccvpe.Localizer(models['vigor'], utm_maps['png'], world_file=utm_maps['pgw'], utm_zone='18N')
        cli = run_track(tmp_path, map_args, rows)
    else:  # a GeoTIFF, and a VRT of two GeoTIFF tiles
        loc = ccvpe.Localizer(models['vigor'], utm_maps[which], threads=2, recrop_m=2.0, particles=1024, seed=3)
        cli = run_track(tmp_path, ['--map', utm_maps[which]], rows, '--threads', '2', '--recrop-m', '2',
                        '--particles', '1024', '--seed', '3')
    assert len(cli) == len(rows)
    for (t, lat, lon, odo, truth), want in zip(rows, cli):
        got = loc.step(GROUND, t, lat, lon, odometry=odo, truth=truth).to_dict()
        assert got == {k: v for k, v in want.items() if k not in ('frame', 'line', 'ground')}, want['frame']
    assert loc.frames == len(rows)
    if which != 'png':
        assert loc.reused > 0


@needs_cli
@needs_gdal
@pytest.mark.parametrize('which', ['tif', 'vrt'])
def test_map_estimate_on_gdal_rasters_equals_the_cli(models, utm_maps, which):
    (lat, lon), = latlon([(203.5, 309.25)])
    e = models['vigor'].estimate(GROUND, map=pathlib.Path(utm_maps[which]), gnss=(lat, lon), threads=2,
                                 enu_origin=(40.718, -74.0165))
    j, _ = run_cli('--model', os.path.join(MODELS, 'vigor-s1.ccvpe'), '--ground', GROUND, '--map', utm_maps[which],
                   '--gnss', '%r,%r' % (lat, lon), '--threads', '2', '--enu-origin', '40.718,-74.0165')
    assert e.to_dict() == without_names(j)
    assert_matches_cli_json(e, j)
    assert j['map_crs']['crs'] == 'EPSG:32618' and j['enu']['frame'].startswith('local:')


@needs_gdal
def test_localizer_bad_frames_change_nothing(models, utm_maps, tmp_path):
    rows = drive_rows([(185, 320), (190, 318), (196, 313)])
    def make():
        return ccvpe.Localizer(models['vigor'], utm_maps['tif'], threads=2, particles=256, recrop_m=5.0)
    def step(loc, row, ground=GROUND, **kw):
        t, lat, lon, odo, truth = row
        args = dict(timestamp=t, lat=lat, lon=lon, odometry=odo, truth=truth)
        args.update(kw)
        return loc.step(ground, **args).to_dict()
    good = make()
    want = [step(good, r) for r in rows]
    loc = make()
    assert step(loc, rows[0]) == want[0]
    with pytest.raises(ccvpe.Error, match='missing.png'):
        step(loc, rows[1], ground=str(tmp_path / 'missing.png'))
    with pytest.raises(ccvpe.Error, match='latitude'):
        step(loc, rows[1], lat=float('nan'))
    with pytest.raises(ccvpe.Error, match='before the previous'):
        step(loc, rows[1], timestamp=-1.0)
    with pytest.raises(ccvpe.Error, match='odometry'):
        step(loc, rows[1], odometry=(1e300, 0.0, 0.0))
    with pytest.raises(ValueError, match='truth'):
        step(loc, rows[1], truth=(1.0,))
    with pytest.raises(ValueError, match='empty image'):
        step(loc, rows[1], ground=np.zeros((0, 4, 3), np.uint8))
    assert loc.frames == 1
    assert [step(loc, r) for r in rows[1:]] == want[1:]
    with pytest.raises(ValueError, match='world_file, utm_zone'):
        ccvpe.Localizer(models['vigor'], utm_maps['png'], world_file=utm_maps['pgw'])
    with pytest.raises(ValueError, match='Tracker: .*particles'):
        ccvpe.Localizer(models['vigor'], utm_maps['tif'], particles=0)


# ---- input layouts -----------------------------------------------------------

def rgb(path):
    with Image.open(path) as im:
        return np.asarray(im.convert('RGB'))


def test_read_image_is_rgb_and_equals_pil():
    a = ccvpe.read_image(GROUND)
    assert a.dtype == np.uint8 and a.shape == (1024, 2048, 3)
    assert not first_difference(a, rgb(GROUND))
    assert not first_difference(ccvpe.read_image(os.fsencode(AERIAL)), rgb(AERIAL))


def layouts():
    """name -> (ground, aerial, order): the golden vigor-pano images in other layouts."""
    g, a = rgb(GROUND), rgb(AERIAL)
    # rows padded: a view into a wider buffer (viewed in place)
    wide = np.zeros((a.shape[0], a.shape[1] + 7, 3), np.uint8)
    wide[:, 3:3 + a.shape[1]] = a
    # pixels 4 bytes apart (RGB of an RGBX buffer), Fortran order (packed by the binding)
    rgbx = np.full(g.shape[:2] + (4,), 255, np.uint8)
    rgbx[..., :3] = g
    # 4 channels, BGRA with a random alpha, and a negative channel stride
    bgra = np.concatenate([g[..., ::-1], np.random.default_rng(1).integers(0, 256, g.shape[:2] + (1,), np.uint8)],
                          axis=2)
    return {
        'pil-images-and-padded-rows': (Image.open(GROUND), wide[:, 3:3 + a.shape[1]], 'rgb'),
        'pixel-stride-and-fortran': (rgbx[..., :3], np.asfortranarray(a), 'rgb'),
        'bgra-and-bgr-view': (bgra, a[..., ::-1], 'bgr'),
    }


@pytest.mark.parametrize('name', ['pil-images-and-padded-rows', 'pixel-stride-and-fortran', 'bgra-and-bgr-view'])
def test_array_layouts_equal_the_file_path(models, golden, name):
    ground, aerial, order = layouts()[name]
    e = models['vigor'].estimate(ground, aerial, order=order, threads=2, **GOLDEN_OPTIONS['vigor-pano'])
    assert_same_maps(e, golden['vigor-pano'])


def test_pil_arrays_equal_the_file_path(models, golden):
    e = models['vigor'].estimate(rgb(GROUND), rgb(AERIAL), threads=2)
    assert_same_maps(e, golden['vigor-pano'])


def test_aerial_encoding_reuse(models, golden):
    enc = models['vigor'].encode_aerial(rgb(AERIAL), threads=2)
    assert (enc.width, enc.height) == (640, 640)
    e = models['vigor'].estimate(GROUND, enc, threads=2, **GOLDEN_OPTIONS['vigor-pano'])
    assert_same_maps(e, golden['vigor-pano'])
    assert e.geo.lat == golden['vigor-pano'].geo.lat  # the geo-reference of the encoded image's size
    with pytest.raises(ValueError, match='another Model'):
        models['kitti'].estimate(GROUND, enc)


# ---- outputs -------------------------------------------------------------------

def test_maps_own_the_library_tensors(golden):
    e = golden['vigor-pano']
    for name, shape in (('logits', (512, 512)), ('heatmap', (512, 512)), ('orientation', (512, 512, 2))):
        a = getattr(e, name)
        assert a.shape == shape and a.dtype == np.float32 and a.flags.c_contiguous, name
        assert type(a.base).__name__ == 'PyCapsule', name  # the Tensor handed over, not a copy
    assert [s.shape for s in e.scores] == [(n, n, 20) for n in (8, 16, 32, 64, 128, 256)]
    # the arrays outlive the Estimate
    logits = e.logits
    copy = logits.copy()
    del e
    gc.collect()
    assert not first_difference(logits, copy)


def test_docstrings_and_stub():
    doc = ccvpe.Model.estimate.__doc__
    for word in ('clockwise from aerial up', 'heading_prior', 'geo_tile', 'order', 'u right, v down'):
        assert word in doc, word
    assert 'RGB' in ccvpe.read_image.__doc__
    # The stub next to the module names what the module has, class by class, member by member.
    stub = os.path.join(os.path.dirname(ccvpe.__file__), 'ccvpe.pyi')
    with open(stub) as f:
        tree = ast.parse(f.read())
    declared = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            declared[node.name] = {n.name for n in node.body if isinstance(n, ast.FunctionDef)} - {'__init__'}
        elif isinstance(node, ast.FunctionDef):
            declared[node.name] = None
        elif isinstance(node, ast.AnnAssign):
            declared[node.target.id] = None
    public = {n for n in dir(ccvpe) if not n.startswith('_')}
    assert set(declared) - {'Path', 'ImageLike', '__version__'} == public
    for name, members in declared.items():
        if members is not None and name != 'Error':
            have = {n for n in dir(getattr(ccvpe, name)) if not n.startswith('_')}
            assert members == have, name
    assert any(isinstance(b, ast.Name) and b.id == 'RuntimeError' for b in
               next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == 'Error').bases)


# ---- errors --------------------------------------------------------------------

def test_bad_dtype_is_a_type_error(models):
    m = models['vigor']
    for bad in (np.zeros((64, 64, 3), np.float32), np.zeros((64, 64, 3), np.uint16), np.zeros((64, 64), np.int8),
                None, 3):
        with pytest.raises(TypeError, match='uint8'):
            m.estimate(bad, AERIAL)
    with pytest.raises(TypeError, match='uint8'):
        m.encode_aerial(np.zeros((64, 64, 3), np.float64))
    with pytest.raises(TypeError):
        m.estimate(GROUND, AERIAL, threads='2')
    with pytest.raises(TypeError):
        ccvpe.read_image(5)
    with pytest.raises(TypeError):
        ccvpe.Model(5)


def test_bad_shape_is_a_value_error(models):
    m = models['vigor']
    for shape in ((64, 64, 2), (64, 64, 5), (64,), (2, 64, 64, 3), (0, 64, 3), (64, 0)):
        with pytest.raises(ValueError, match=r'ground: .*\(' + str(shape[0])):
            m.estimate(np.zeros(shape, np.uint8), AERIAL)
    with pytest.raises(ValueError, match='aerial'):
        m.estimate(GROUND, np.zeros((64, 64, 2), np.uint8))
    with pytest.raises(ValueError, match='side over 65536'):
        m.estimate(np.zeros((1, 70000, 3), np.uint8), AERIAL)
    huge = np.broadcast_to(np.zeros((1, 1, 3), np.uint8), (20000, 20000, 3))  # strides 0: refused before packing
    with pytest.raises(ValueError, match='more than 268435456 pixels'):
        m.estimate(huge, AERIAL)


def test_bad_options_are_value_errors(models):
    m = models['vigor']
    cases = [dict(order='rgba'), dict(threads=0), dict(fov=90, crop_fov=90), dict(fov=0.5), dict(top_k=0),
             dict(prior_halfwidth=10), dict(heading_prior=10, prior_halfwidth=200), dict(nms_radius_m=0),
             dict(world_file='x.pgw'), dict(world_file='x.pgw', utm_zone='32N', geo_tile='1,2,3'),
             dict(gnss=(40.75, -73.99))]
    for kw in cases:
        with pytest.raises(ValueError):
            m.estimate(GROUND, AERIAL, **kw)
    with pytest.raises(ValueError, match='gnss'):
        m.estimate(GROUND, map=AERIAL, geo_tile='40.75,-73.99,19')
    with pytest.raises(ValueError, match='one of them'):
        m.estimate(GROUND)


def test_library_refusals_are_ccvpe_errors(models):
    assert issubclass(ccvpe.Error, RuntimeError)
    m = models['vigor']
    with pytest.raises(ccvpe.Error, match='VIGOR family only'):
        models['kitti'].estimate(GROUND, AERIAL, fov=90)
    with pytest.raises(ccvpe.Error, match='41.75'):  # the fix is off the map
        m.estimate(GROUND, map=AERIAL, geo_tile='40.75,-73.99,19', gnss='41.75,-73.99')
    with pytest.raises(ccvpe.Error, match='geo-tile|LAT'):
        m.estimate(GROUND, AERIAL, geo_tile='north')


def test_missing_files_are_ccvpe_errors(models, tmp_path):
    missing = str(tmp_path / 'missing.png')
    with pytest.raises(ccvpe.Error, match='missing.png'):
        models['vigor'].estimate(missing, AERIAL)
    with pytest.raises(ccvpe.Error, match='missing.png'):
        models['vigor'].estimate(GROUND, tmp_path / 'missing.png')  # os.PathLike
    with pytest.raises(ccvpe.Error, match='missing.png'):
        ccvpe.read_image(missing)
    not_an_image = tmp_path / 'text.png'
    not_an_image.write_text('hello')
    with pytest.raises(ccvpe.Error, match='text.png'):
        ccvpe.read_image(not_an_image)
    with pytest.raises(ccvpe.Error, match='missing.ccvpe'):
        ccvpe.Model(tmp_path / 'missing.ccvpe')


def test_a_model_from_the_weight_cache_estimates_the_same(models, tmp_path):
    path = os.path.join(MODELS, 'oxford-s1.ccvpe')
    first = ccvpe.Model(path, cache_dir=tmp_path)  # writes the cache
    files = list(tmp_path.glob('*.packed'))
    assert len(files) == 1
    second = ccvpe.Model(path, cache_dir=tmp_path)  # maps it
    want = models['oxford'].estimate(GROUND, AERIAL)
    for m in (first, second):
        got = m.estimate(GROUND, AERIAL)
        assert (got.row, got.col, got.heading_deg) == (want.row, want.col, want.heading_deg)
    assert isinstance(ccvpe.default_weight_cache_dir(), str)


def test_broken_model_files_are_ccvpe_errors(tmp_path):
    with open(os.path.join(MODELS, 'vigor-s1.ccvpe'), 'rb') as f:
        head = f.read(1 << 16)
    for name, content in (('truncated.ccvpe', head), ('empty.ccvpe', b''), ('text.ccvpe', b'not a model\n' * 100)):
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(ccvpe.Error, match=name):
            ccvpe.Model(str(path))


def test_closed_and_released_arrays_are_value_errors(models):
    im = Image.open(GROUND)
    im.close()
    with pytest.raises(ValueError, match='closed'):
        models['vigor'].estimate(im, AERIAL)
    view = memoryview(bytearray(64 * 64 * 3))
    view.release()
    with pytest.raises(ValueError, match='released'):
        models['vigor'].estimate(view, AERIAL)


def test_an_array_deleted_while_estimating_stays_alive(models, golden):
    # The estimate holds its own reference: deleting the caller's, and
    # churning memory meanwhile, changes nothing.
    box = {'ground': rgb(GROUND), 'aerial': rgb(AERIAL)}
    result = {}
    started = threading.Event()

    def work(ground, aerial):
        started.set()
        result['e'] = models['vigor'].estimate(ground, aerial, threads=2, **GOLDEN_OPTIONS['vigor-pano'])

    t = threading.Thread(target=work, args=(box.pop('ground'), box.pop('aerial')))
    t.start()
    started.wait()
    del box
    gc.collect()
    junk = [np.full((1024, 2048, 3), 7, np.uint8) for _ in range(4)]
    t.join()
    del junk
    assert_same_maps(result['e'], golden['vigor-pano'])


# ---- the GIL -------------------------------------------------------------------

def test_two_threads_estimate_at_once_and_python_runs_meanwhile(models):
    # Shown by counting, not by the clock: a pure-Python ticker counts while the GIL is free. Through a
    # call that holds the GIL (sorting a list of ints, sized to last at least as long as an estimate)
    # it can count only at the call's ends; through an estimate it must count many times more. Two
    # estimates on one model overlap in the ticker's count, far beyond such ends.
    m = models['vigor']
    ground, aerial = rgb(GROUND), rgb(AERIAL)
    count = [0]
    done = threading.Event()

    def ticker():
        while not done.is_set():
            count[0] += 1

    def counted(call):
        c0 = count[0]
        t0 = time.perf_counter()
        out = call()
        return count[0] - c0, time.perf_counter() - t0, out

    # A short switch interval keeps the counts at a held call's ends small against the estimate's, however
    # fast the machine (ends ~ 3 intervals of counting, an estimate ~ its length).
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    tick = threading.Thread(target=ticker)
    tick.start()
    try:
        during_estimate, seconds, _ = counted(lambda: m.estimate(ground, aerial, threads=1))
        n = 1 << 16
        while True:  # the control's length only sizes it; the assertion compares counts
            data = [(i * 2654435761) % n for i in range(n)]  # a permutation of 0 .. n-1 (n a power of 2)
            during_held, held_seconds, _ = counted(lambda: sorted(data))
            if held_seconds >= seconds or n >= 1 << 26:
                break
            n *= 2
        spans, results = {}, {}
        barrier = threading.Barrier(2)

        def work(k):
            barrier.wait()
            c0 = count[0]
            results[k] = m.estimate(ground, aerial, threads=1)
            spans[k] = (c0, count[0])

        workers = [threading.Thread(target=work, args=(k,)) for k in range(2)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
    finally:
        done.set()
        tick.join()
        sys.setswitchinterval(interval)
    ends = during_held + 100
    assert during_estimate > 10 * ends, (during_estimate, during_held)
    (a0, a1), (b0, b1) = spans[0], spans[1]
    assert min(a1, b1) - max(a0, b0) > 10 * ends, (spans, during_held)
    assert not first_difference(results[0].logits, results[1].logits)


# ---- Tracker (ccvpe::PoseTracker) ----------------------------------------

def blob_maps(x, y, heading_deg, n=128, cell=0.5, convention=(1.0, 0.0)):
    """A 1 m Gaussian blob at (x, y) metres on an n x n grid of `cell` m from (0, 0), and a field whose
    heading (sign * native + offset) is heading_deg everywhere."""
    yy, xx = np.mgrid[0:n, 0:n]
    d2 = ((xx + 0.5) * cell - x) ** 2 + ((yy + 0.5) * cell - y) ** 2
    heatmap = np.exp(-d2 / 2.0)
    native = np.deg2rad((heading_deg - convention[1]) / convention[0])
    orientation = np.stack([np.full((n, n), np.cos(native)), np.full((n, n), np.sin(native))], axis=-1)
    return (heatmap / heatmap.sum()).astype(np.float32), orientation.astype(np.float32)


def test_tracker_follows_a_drive_and_holds_through_a_wrong_map():
    # East at 3 m/s along y = 32 m, heading 90 (clockwise from up); frame 8's map is wrong (a blob 15 m
    # off, heading 200): the floor keeps it from dragging the track.
    t = ccvpe.Tracker(particles=2048, seed=5)
    assert not t.initialized and t.state().status == 'lost'
    errors = []
    for k in range(14):
        x = 10.0 + 3.0 * k
        if k:
            t.predict(1.0)
        maps = blob_maps(x + 15, 20.0, 200) if k == 8 else blob_maps(x, 32.0, 90)
        t.update(*maps, x0=0.0, y0=0.0, cell_m=0.5, convention=(1.0, 0.0))
        s = t.state()
        errors.append(np.hypot(s.x - x, s.y - 32.0))
    assert t.initialized
    assert max(errors[3:]) < 3.0, errors
    assert errors[-1] < 0.5, errors
    assert abs(s.heading_deg - 90) < 3, s
    assert s.status == 'tracking' and np.hypot(s.vx - 3, s.vy) < 0.5, s
    # one hypothesis, the estimate's own; the covariance is (3, 3), symmetric, positive definite
    assert len(s.hypotheses) == 1 and s.hypothesis == 0, s.hypotheses
    h = s.hypotheses[0]
    assert h.weight > 0.9 and np.hypot(h.x - s.x, h.y - s.y) < 0.5, h
    c = s.covariance
    assert c.shape == (3, 3) and c.dtype == np.float64 and np.allclose(c, c.T)
    assert np.all(np.linalg.eigvalsh(c) > 0) and np.allclose(h.covariance, h.covariance.T)
    assert 0.001 < c[0, 0] < 4 and c[2, 2] < np.radians(20) ** 2, c


def test_tracker_options_by_name_and_the_particles():
    a = ccvpe.Tracker(particles=300, seed=2, motion='planar', recovery=False, floor=0.2)
    b = ccvpe.Tracker(particles=300, seed=2, motion='planar', recovery=False, floor=0.2)
    c = ccvpe.Tracker(particles=300, seed=3, motion='planar', recovery=False, floor=0.2)
    maps = blob_maps(20, 30, 45)
    for t in (a, b, c):
        t.update(*maps, x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    p = a.particles
    assert p.shape == (300, 8) and p.dtype == np.float64
    assert abs(p[:, 7].sum() - 1) < 1e-9
    # placed in the blob (x, y within 4 sigma), headings from the field +- heading_sigma_deg (10)
    assert np.all(np.hypot(p[:, 0] - 20, p[:, 1] - 30) < 4.5)
    assert abs(np.degrees(np.angle(np.exp(1j * np.radians(p[:, 4])).mean())) - 45) < 3
    assert np.array_equal(p, b.particles)      # the seed makes a run reproducible
    assert not np.array_equal(p, c.particles)
    assert set(ccvpe.tracker_option_names()) >= {'particles', 'seed', 'motion', 'floor', 'fix_dof'}
    for bad, named in ((dict(bogus=1), 'bogus'), (dict(particles=1.5), 'particles'), (dict(particles=0), 'particles'),
                       (dict(motion='sideways'), 'motion'), (dict(floor=float('nan')), 'floor')):
        with pytest.raises(ValueError, match=named):
            ccvpe.Tracker(**bad)
    with pytest.raises(TypeError, match='floor'):
        ccvpe.Tracker(floor=[0.1])


def test_tracker_odometry_moves_particles_along_their_heading():
    t = ccvpe.Tracker(particles=2000, seed=4, odom_noise_m=0.0, odom_noise_fraction=0.0, odom_yaw_noise_deg=0.0,
                      odom_yaw_noise_fraction=0.0)
    t.update(*blob_maps(30, 30, 90), x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    before = t.particles
    t.predict(1.0, odometry=(10.0, 2.0, 30.0))  # 10 m forward, 2 m right, 30 deg clockwise
    after = t.particles
    h = np.radians(before[:, 4])
    # forward = (sin h, -cos h), right = (cos h, sin h) in x right, y down
    assert np.allclose(after[:, 0], before[:, 0] + 10 * np.sin(h) + 2 * np.cos(h), atol=1e-9)
    assert np.allclose(after[:, 1], before[:, 1] - 10 * np.cos(h) + 2 * np.sin(h), atol=1e-9)
    assert np.allclose(np.mod(after[:, 4] - before[:, 4], 360), 30, atol=1e-9)


def test_tracker_reads_an_estimate_as_ccvpe_track_does(models, golden):
    # The golden VIGOR estimate's maps in metres (cell = metres_per_cell), as `ccvpe track` feeds them: the
    # first update samples the particles from the heatmap (their mean is the map's mean) with the heading
    # of the field at each one's cell through the model's convention (+- heading_sigma_deg, 10), which
    # must give the Estimate's own heading at its arg-max.
    est, model = golden['vigor-pano'], models['vigor']
    sign, offset = model.heading_convention()
    assert sign == -1
    def field_heading(row, col):
        c, s = est.orientation[row, col, 0], est.orientation[row, col, 1]
        return sign * np.degrees(np.arctan2(s, c)) + offset
    assert abs((field_heading(est.row, est.col) - est.heading_deg + 180) % 360 - 180) < 1e-3
    t = ccvpe.Tracker(seed=1)
    m = est.metres_per_cell
    t.update(est.heatmap, est.orientation, x0=0.0, y0=0.0, cell_m=m, convention=(sign, offset))
    p = t.particles
    rows, cols = np.mgrid[0:512, 0:512]
    w = est.heatmap.astype(np.float64) / est.heatmap.sum()
    assert abs(p[:, 0].mean() - ((cols + 0.5) * w).sum() * m) < 0.01 * 512 * m
    assert abs(p[:, 1].mean() - ((rows + 0.5) * w).sum() * m) < 0.01 * 512 * m
    r, c = (p[:, 1] // m).astype(int), (p[:, 0] // m).astype(int)
    d = np.radians((p[:, 4] - field_heading(r, c) + 180) % 360 - 180)
    assert abs(np.degrees(np.angle(np.exp(1j * d).mean()))) < 1.0
    assert 8 < np.degrees(np.sqrt((d ** 2).mean())) < 12


def test_tracker_bad_input_is_refused_by_name():
    t = ccvpe.Tracker(particles=64)
    h, o = blob_maps(20, 20, 0)
    with pytest.raises(ValueError, match=r'orientation: shape \(128, 128, 2\) does not match the heatmap.s \(10, 128\)'):
        t.update(h[:10], o, x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    with pytest.raises(ValueError, match=r'heatmap: expected shape'):
        t.update(h[None], o, x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    with pytest.raises(ValueError, match=r'orientation: expected shape \(N, M, 2\)'):
        t.update(h, o[..., :1], x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    bad = o.copy()
    bad[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match=r'row 3, col 4\) is not finite'):
        t.update(h, bad, x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    with pytest.raises(TypeError, match='heatmap: expected a float array'):
        t.update(h.astype(object), o, x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    with pytest.raises(ccvpe.Error, match='cell'):
        t.update(h, o, x0=0, y0=0, cell_m=0.0, convention=(1, 0))
    assert not t.initialized  # nothing was applied
    with pytest.raises(ccvpe.Error, match='sigma'):
        t.update_fix(1.0, 2.0, -1.0)
    with pytest.raises(ccvpe.Error, match='time step'):
        t.predict(float('nan'))


# ---- hostile inputs (issue 28) -------------------------------------------------

def test_pil_images_of_any_mode_are_their_rgb_conversion(models):
    # The reference's loader reads Image.open(p).convert('RGB'): a CMYK JPEG, a palette PNG, 16-bit grey...
    # are estimated bit for bit as Pillow's RGB conversion of them (before: read as raw channels).
    m = models['vigor']
    enc = m.encode_aerial(AERIAL, threads=2)
    with Image.open(GROUND) as im:
        rgb = im.convert('RGB')
    for mode in ('CMYK', 'YCbCr', 'LAB', 'HSV', 'P', 'I;16', 'F', 'LA'):
        pil = rgb.convert('L').convert(mode) if mode in ('I;16', 'F', 'LA') else rgb.convert(mode)
        got = m.estimate(pil, enc, threads=2)
        want = m.estimate(np.asarray(pil.convert('RGB')), enc, threads=2)
        assert_same_maps(got, want)


def test_paths_with_nul_and_file_objects_are_refused(models, tmp_path):
    m = models['vigor']
    for call in (lambda: m.estimate(GROUND + '\0.jpg', AERIAL), lambda: ccvpe.read_image(GROUND + '\0x'),
                 lambda: ccvpe.Model(os.path.join(MODELS, 'vigor-s1.ccvpe') + '\0x'),
                 lambda: m.estimate(GROUND, AERIAL, world_file=str(tmp_path / 'a.pgw') + '\0', utm_zone='32N')):
        with pytest.raises(ValueError, match='NUL'):
            call()
    with open(GROUND, 'rb') as f:
        with pytest.raises(TypeError, match='file object .*PIL.Image.open'):
            m.estimate(f, AERIAL)
    with pytest.raises(TypeError, match='expected a numpy uint8 array, a PIL image or a path'):
        m.estimate(object(), AERIAL)


def test_tracker_refuses_motion_that_would_leave_the_doubles():
    t = ccvpe.Tracker(particles=64)
    h, o = blob_maps(20, 20, 0)
    t.update(h, o, x0=0, y0=0, cell_m=0.5, convention=(1, 0))
    before = t.particles
    for dt, odo in ((1e300, None), (86401.0, None), (0.5, (1e300, 0.0, 0.0)), (0.5, (0.0, 0.0, 400.0))):
        with pytest.raises(ccvpe.Error, match='time step|odometry'):
            t.predict(dt, odo)
    assert np.array_equal(t.particles, before)  # nothing moved
    assert np.isfinite([t.state().x, t.state().y]).all()
    with pytest.raises(ValueError, match='particles: 1000000000000 is out of range'):
        ccvpe.Tracker(particles=10 ** 12)
