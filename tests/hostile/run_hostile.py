#!/usr/bin/env python3
"""The hostile trial as a table (issue 28): each row of CASES is one command a
hostile but realistic user runs, with the exit status and message it must
give and the files it must leave unchanged. Standard library (and gdal-bin
for the VRT rows) only.

    run_hostile.py CCVPE_BINARY MODELS_DIR DATA_DIR CONVERTER

A row: name; args (the ccvpe arguments, or ['CONVERT', ...] for the
converter); status (expected exit status); message (a regular expression the
output must match); unchanged (files whose bytes must not change); signal
(optional: send it once a file matching `after` appears in the sandbox, or
once the process has the file named `mapped` mapped);
absent / present (files that must not / must exist afterwards); max_rss_mb
(the command's peak RSS, not checked under sanitizers: CCVPE_SANITIZED). No row may
leave a temporary (NAME.tmp.PID.N) behind. Names in args are files of the sandbox, made by
make_sandbox; '{MODEL}' is the seeded VIGOR model.
"""
import hashlib
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time

CCVPE, MODELS, DATA, CONVERTER = (os.path.abspath(a) for a in sys.argv[1:5])
GOLDEN = os.path.join(DATA, 'golden', 'vigor-pano')
FIX = '40.7181601030739,-74.016521327879'  # pixel (320, 320) of map.png in UTM 18N (0.2 m)
FIX_LAT, FIX_LON = FIX.split(',')

ESTIMATE = ['estimate', '--model', 'model.ccvpe', '--ground', 'ground.png', '--aerial', 'map.png']
TRACK = ['track', '--model', 'model.ccvpe', '--map', 'map.png', '--world-file', 'map.pgw', '--utm-zone', '18N']
EVAL = ['eval', '--model', 'model.ccvpe']

CASES = [
    # 1. An output that is an input.
    dict(name='estimate --json onto the model', args=ESTIMATE + ['--json', 'model.ccvpe'], status=1,
         message='--json model.ccvpe is the same file as the input model.ccvpe', unchanged=['model.ccvpe']),
    dict(name='estimate --json onto a hard link of the model', args=ESTIMATE + ['--json', 'hard.ccvpe'], status=1,
         message='--json hard.ccvpe is the same file as the input model.ccvpe', unchanged=['model.ccvpe']),
    dict(name='estimate --viz onto a symbolic link to the ground image', args=ESTIMATE + ['--viz', 'link.png'],
         status=1, message='--viz link.png is the same file as the input ground.png', unchanged=['ground.png']),
    dict(name='estimate --heatmap onto the aerial image', args=ESTIMATE + ['--heatmap', 'map.png'], status=1,
         message='same file as the input map.png', unchanged=['map.png']),
    dict(name='estimate --dump into the folder of an input', args=ESTIMATE + ['--dump', 'dumps'], status=1,
         message='--dump dumps/heatmap.npy is the same file as the input', unchanged=['ground.png']),
    dict(name='eval --out onto the pair list', args=EVAL + ['--pairs', 'pairs.csv', '--out', 'pairs.csv'], status=1,
         message='--out pairs.csv is the same file as the input pairs.csv', unchanged=['pairs.csv']),
    dict(name='track --out onto the frame list', args=TRACK + ['--frames', 'frames.csv', '--out', 'frames.csv'],
         status=1, message='--out frames.csv is the same file as the input frames.csv', unchanged=['frames.csv']),
    dict(name='track --out onto a ground image of the list',
         args=TRACK + ['--frames', 'frames.csv', '--out', 'ground.png'], status=1,
         message='--out ground.png is the same file as the input', unchanged=['ground.png']),
    dict(name='eval-report --json onto its input', args=['eval-report', 'results.jsonl', '--json', 'results.jsonl'],
         status=1, message='--json results.jsonl is the same file as the input', unchanged=['results.jsonl']),
    dict(name='converter onto its input', args=['CONVERT', 'model.ccvpe', 'hard.ccvpe'], status=2,
         message='is the same file as the input', unchanged=['model.ccvpe']),
    # 2. Checks before the first estimate.
    dict(name='eval: a missing image in the last row', args=EVAL + ['--pairs', 'pairs-missing.csv', '--out', 'r.jsonl'],
         status=1, message=r'pairs-missing.csv:4: .*missing.png', absent=['r.jsonl', 'r.jsonl.partial']),
    dict(name='eval: a truth outside the image in the last row',
         args=EVAL + ['--pairs', 'pairs-outside.csv', '--out', 'r.jsonl'], status=1,
         message=r'pairs-outside.csv:4: position \(700, 10\) is outside the 640 x 640 pixel image',
         absent=['r.jsonl.partial']),
    dict(name='eval: a text file as the last image', args=EVAL + ['--pairs', 'pairs-text.csv', '--out', 'r.jsonl'],
         status=1, message=r'pairs-text.csv:4: .*notes.png', absent=['r.jsonl.partial']),
    dict(name='eval: metres_per_pixel 1e308', args=EVAL + ['--pairs', 'pairs-mpp.csv', '--out', 'r.jsonl'], status=1,
         message=r"pairs-mpp.csv:2: column 'metres_per_pixel': 1e308 is not in \(0, 1000\]"),
    dict(name='track: a text file as the last ground image', args=TRACK + ['--frames', 'frames-text.csv', '--out',
         'o.jsonl'], status=1, message=r"frames-text.csv:4: column 'ground': .*notes.png: cannot read image",
         absent=['o.jsonl']),
    # 3. A VRT gap is nodata.
    dict(name='estimate on a VRT gap without nodata', args=['estimate', '--model', 'model.ccvpe', '--ground',
         'ground.png', '--map', 'gap.vrt', '--gnss', FIX, '--json', 'gap.json'], status=0,
         message=r'warning: map crop is 33\.1% nodata'),
    dict(name='track on a VRT gap without nodata', args=['track', '--model', 'model.ccvpe', '--map', 'gap.vrt',
         '--frames', 'frames.csv', '--out', 'gap.jsonl'], status=0, message=r'warning: .*% nodata'),
    dict(name='estimate on an MBTiles map with corrupt tiles', args=['estimate', '--model', 'model.ccvpe', '--ground',
         'ground.png', '--map', 'corrupt.mbtiles', '--gnss', FIX], status=1,
         message=r'corrupt.mbtiles: .*% nodata .*\(GDAL, reading it: .*; corrupt tiles\?\)'),
    # 4. Signals leave no temporary.
    dict(name='SIGTERM during track', args=TRACK + ['--frames', 'frames-long.csv', '--out', 'long.jsonl'],
         signal=signal.SIGTERM, after=r'long\.jsonl\.tmp\.', status=143, message='', absent=['long.jsonl']),
    dict(name='SIGINT during eval keeps the partial results', args=EVAL + ['--pairs', 'pairs-long.csv', '--out',
         'long-r.jsonl'], signal=signal.SIGINT, after=r'long-r\.jsonl\.partial', status=130, message='',
         absent=['long-r.jsonl'], present=['long-r.jsonl.partial']),
    # Without the weight cache, and sent while the model file is mapped (it is being repacked, 0.6 s): a
    # fixed delay raced the call's end (1.0-1.3 s in all) on a fast spell.
    dict(name='SIGTERM during estimate --json', args=ESTIMATE + ['--json', 'pose.json', '--threads', '1',
                                                                  '--weight-cache', 'off'],
         signal=signal.SIGTERM, after=None, mapped='model.ccvpe', status=143, message='', absent=['pose.json']),
    # 5. Long lists are checked in one pass in memory bounded by a row (a bad last row of 1.5 million).
    dict(name='eval: a 50 MB pair list with a bad last row', args=EVAL + ['--pairs', 'pairs-big.csv', '--out',
         'big.jsonl'], status=1, message=r'pairs-big.csv:1500002: .*missing.png', max_rss_mb=150,
         absent=['big.jsonl.partial']),
    dict(name='track: a 60 MB frame list with a bad last row', args=TRACK + ['--frames', 'frames-big.csv', '--out',
         'big.jsonl'], status=1, message=r"frames-big.csv:1000002: column 'lat': 'x' is not a finite number",
         max_rss_mb=150, absent=['big.jsonl']),
    # 6. Extreme but finite motion.
    dict(name='track: odometry of 1e300 m', args=TRACK + ['--frames', 'frames-odometry.csv', '--out', 'o.jsonl',
         '--odometry'], status=1, message=r"frames-odometry.csv:3: column 'odom_forward_m': 1e300 is not within 1000 m",
         absent=['o.jsonl']),
    dict(name='track: a timestamp jump to 1e300', args=TRACK + ['--frames', 'frames-jump.csv', '--out', 'o.jsonl'],
         status=1, message=r"frames-jump.csv:3: column 'timestamp': 1e300 is more than a day after",
         absent=['o.jsonl']),
    # 9. A corrupt PNG: one line, the library's, and no stray "libpng error:" before it.
    dict(name='a PNG with a bad CRC, without a libpng line', args=['estimate', '--model', 'model.ccvpe', '--ground',
         'bad-crc.png', '--aerial', 'map.png'], status=1,
         message=r'^ccvpe: error: bad-crc\.png: cannot read image: corrupt PNG \(chunk IHDR at byte 8: CRC mismatch\)\n$'),
    # 9. Options, strictly.
    dict(name='estimate --json empty', args=ESTIMATE + ['--json', ''], status=2,
         message='--json: an output path must not be empty'),
    dict(name='estimate --nms-radius-m NaN', args=ESTIMATE + ['--nms-radius-m', 'NaN'], status=2,
         message="--nms-radius-m: 'NaN' is not a finite number"),
    dict(name='estimate --confidence-radius-m nan', args=ESTIMATE + ['--confidence-radius-m', 'nan'], status=2,
         message="--confidence-radius-m: 'nan' is not a finite number"),
    dict(name='track --recrop-m inf', args=TRACK + ['--frames', 'frames.csv', '--out', 'o.jsonl', '--recrop-m', 'inf'],
         status=2, message="--recrop-m: 'inf' is not a finite number"),
    dict(name='--map-crs with trailing garbage', args=['estimate', '--model', 'model.ccvpe', '--ground', 'ground.png',
         '--map', 'map.png', '--map-crs', 'EPSG:28992abc', '--gnss', FIX], status=1,
         message='--map-crs EPSG:28992abc: expected AUTHORITY:CODE'),
]


def write(path, text):
    with open(path, 'w') as f:
        f.write(text)


def make_sandbox(d):
    shutil.copy(os.path.join(MODELS, 'vigor-s1.ccvpe'), os.path.join(d, 'model.ccvpe'))  # a copy: rows may break it
    os.link(os.path.join(d, 'model.ccvpe'), os.path.join(d, 'hard.ccvpe'))
    shutil.copy(os.path.join(GOLDEN, 'ground.png'), os.path.join(d, 'ground.png'))
    shutil.copy(os.path.join(GOLDEN, 'aerial.png'), os.path.join(d, 'map.png'))
    os.symlink('ground.png', os.path.join(d, 'link.png'))
    os.mkdir(os.path.join(d, 'dumps'))
    os.link(os.path.join(d, 'ground.png'), os.path.join(d, 'dumps', 'heatmap.npy'))
    write(os.path.join(d, 'notes.png'), 'not an image at all\n')
    with open(os.path.join(d, 'bad-crc.png'), 'wb') as f:  # IHDR of 16 x 16 RGB with a wrong CRC
        f.write(b'\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x10\0\0\0\x10\x08\x02\0\0\0garbage-garbage')
    write(os.path.join(d, 'map.pgw'), '0.2\n0\n0\n-0.2\n583000.1\n4507999.9\n')
    header = 'ground,aerial,gt_u,gt_v,gt_heading_deg,metres_per_pixel\n'
    good = 'ground.png,map.png,300,150,10,0.1\n'
    write(os.path.join(d, 'pairs.csv'), header + good)
    write(os.path.join(d, 'pairs-missing.csv'), header + good * 2 + 'missing.png,map.png,300,150,10,0.1\n')
    write(os.path.join(d, 'pairs-outside.csv'), header + good * 2 + 'ground.png,map.png,700,10,10,0.1\n')
    write(os.path.join(d, 'pairs-text.csv'), header + good * 2 + 'notes.png,map.png,300,150,10,0.1\n')
    write(os.path.join(d, 'pairs-mpp.csv'), header + 'ground.png,map.png,300,150,10,1e308\n')
    write(os.path.join(d, 'pairs-long.csv'), header + good * 200)
    frames = 'ground,timestamp,lat,lon,odom_forward_m,odom_right_m,odom_yaw_deg\n'
    row = 'ground.png,%s,' + FIX + ',%s,0,0\n'
    write(os.path.join(d, 'frames.csv'), frames + row % (0, 1) + row % (0.5, 1))
    write(os.path.join(d, 'frames-long.csv'), frames + ''.join(row % (0.5 * k, 1) for k in range(400)))
    # Written in blocks: the runner's own peak RSS must stay small (a child's peak counts its parent's at the fork).
    with open(os.path.join(d, 'pairs-big.csv'), 'w') as f:
        f.write(header)
        for _ in range(150):
            f.write(good * 10000)
        f.write('missing.png,map.png,300,150,10,0.1\n')
    with open(os.path.join(d, 'frames-big.csv'), 'w') as f:
        f.write(frames)
        for block in range(100):
            f.write(''.join(row % ('%d.5' % (10000 * block + k), 1) for k in range(10000)))
        f.write('ground.png,1e6,x,1,1,0,0\n')
    write(os.path.join(d, 'frames-text.csv'), frames + row % (0, 1) + row % (0.5, 1) +
          ('notes.png,1,' + FIX + ',1,0,0\n'))
    write(os.path.join(d, 'frames-odometry.csv'), frames + row % (0, 1) + row % (0.5, '1e300'))
    write(os.path.join(d, 'frames-jump.csv'), frames + row % (0, 1) + row % ('1e300', 1))
    subprocess.run([CCVPE, 'eval', '--model', 'model.ccvpe', '--pairs', 'pairs.csv', '--out', 'results.jsonl'],
                   cwd=d, check=True, capture_output=True)
    tif = os.path.join(d, 'map.tif')
    subprocess.run(['gdal_translate', '-q', '-a_srs', 'EPSG:32618', '-a_ullr', '583000', '4508000', '583128',
                    '4507872', 'map.png', tif], cwd=d, check=True)
    subprocess.run(['gdal_translate', '-q', '-srcwin', '0', '0', '300', '640', tif, 'left.tif'], cwd=d, check=True)
    subprocess.run(['gdal_translate', '-q', '-srcwin', '420', '0', '220', '640', tif, 'right.tif'], cwd=d, check=True)
    subprocess.run(['gdalbuildvrt', '-q', 'gap.vrt', 'left.tif', 'right.tif'], cwd=d, check=True)
    subprocess.run(['gdalwarp', '-q', '-t_srs', 'EPSG:3857', tif, 'm3857.tif'], cwd=d, check=True)
    subprocess.run(['gdal_translate', '-q', '-of', 'MBTiles', 'm3857.tif', 'corrupt.mbtiles'], cwd=d, check=True)
    with sqlite3.connect(os.path.join(d, 'corrupt.mbtiles')) as db:  # every tile a PNG signature and garbage
        db.execute('update tiles set tile_data = ?', (b'\x89PNG\r\n\x1a\n' + b'garbage' * 10,))


def digest(path):
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def mapped(pid, name):
    """Whether process pid has a file called `name` mapped."""
    try:
        with open('/proc/%d/maps' % pid) as f:
            return any(line.rstrip('\n').endswith('/' + name) for line in f)
    except OSError:
        return False


def run_case(case, d):
    args = case['args']
    cmd = [sys.executable, CONVERTER] + args[1:] if args[0] == 'CONVERT' else [CCVPE] + args
    before = {f: digest(os.path.join(d, f)) for f in case.get('unchanged', [])}
    if 'signal' in case:
        p = subprocess.Popen(cmd, cwd=d, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.time() + 120
        pattern = re.compile(case['after']) if case['after'] else None
        def working():
            if 'mapped' in case:
                return mapped(p.pid, case['mapped'])
            return pattern is None or any(pattern.search(n) for n in os.listdir(d))
        while time.time() < deadline and p.poll() is None:
            if working():
                if 'mapped' not in case:
                    time.sleep(0.3 if pattern else 0.8)
                break
            time.sleep(0.01)
        p.send_signal(case['signal'])
        output, _ = p.communicate(timeout=60)
        status = p.returncode
    else:
        with tempfile.TemporaryFile('w+') as log:
            p = subprocess.Popen(cmd, cwd=d, stdout=log, stderr=subprocess.STDOUT, text=True)
            _, wait_status, usage = os.wait4(p.pid, 0)
            p.returncode = os.waitstatus_to_exitcode(wait_status)
            log.seek(0)
            status, output = p.returncode, log.read()
        case = dict(case, rss_mb=usage.ru_maxrss / 1024)
        if 'max_rss_mb' in case and not os.environ.get('CCVPE_SANITIZED'):  # shadow memory counts in RSS
            if usage.ru_maxrss / 1024 > case['max_rss_mb']:
                problems_rss = 'peak RSS %.0f MB, more than %d MB' % (usage.ru_maxrss / 1024, case['max_rss_mb'])
                output += '\n' + problems_rss
                case = dict(case, rss_problem=problems_rss)
    problems = [case['rss_problem']] if 'rss_problem' in case else []
    if status != case['status']:
        problems.append('exit status %d, expected %d' % (status, case['status']))
    if case['message'] and not re.search(case['message'], output):
        problems.append('output does not match %r' % case['message'])
    for f, h in before.items():
        if digest(os.path.join(d, f)) != h:
            problems.append('%s changed' % f)
    for f in case.get('present', []):
        if not os.path.exists(os.path.join(d, f)):
            problems.append('%s is missing' % f)
    for f in case.get('absent', []):
        if os.path.exists(os.path.join(d, f)):
            problems.append('%s exists' % f)
    left = [n for n in os.listdir(d) if '.tmp.' in n]
    if left:
        problems.append('temporaries left: %s' % ', '.join(left))
    return problems, output + ('\n(peak RSS %.0f MB)' % case['rss_mb'] if 'max_rss_mb' in case else '')


def main():
    passed = failed = 0
    with tempfile.TemporaryDirectory() as d:
        make_sandbox(d)
        for case in CASES:
            problems, output = run_case(case, d)
            if problems:
                failed += 1
                print('FAIL %s: %s\n  output: %s' % (case['name'], '; '.join(problems), output.strip()[-600:]))
            else:
                passed += 1
                print('ok   %s%s' % (case['name'], ' ' + output.splitlines()[-1] if 'max_rss_mb' in case else ''))
    print('%d passed, %d failed' % (passed, failed))
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
