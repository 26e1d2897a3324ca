#!/usr/bin/env python3
"""The front ends' rule (docs/architecture.md): src/cli/ and python/ only parse,
call the library and format. No GeographicLib, GDAL or PROJ header is included
there, no geodesy or report arithmetic is called there (the library's report,
map and localizer types do it), and their targets link none of those libraries.

    check_front_ends.py SOURCE_DIR

Prints each breach as FILE:LINE and exits 1 when there is one.
"""
import os
import re
import sys

ROOT = sys.argv[1]
FRONT_ENDS = ['src/cli', 'python']
HEADERS = re.compile(r'#\s*include\s*[<"](GeographicLib/|gdal|ogr_|cpl_|proj\.h|proj/)')
# The library's building blocks of a report, a crop or a pose: a front end calls
# make_report, MapSource, MetricFrame or Localizer instead.
CALLS = re.compile(r'\b(find_modes|spread_around|confidence|orientation_variance|enu_pose|refine_peak|'
                   r'map_pose_from_crop|square_window_around|utm_forward|utm_reverse|geodesic_distance_m)\s*\(|'
                   r'\b(GeographicLib|GeoRaster|GeoReference)::|\bGDAL[A-Z]\w*\s*\(|\bproj_\w+\s*\(')
LINKS = re.compile(r'target_link_libraries\s*\(\s*(ccvpe-cli|ccvpe_python)\b([^)]*)\)', re.S)
FORBIDDEN_LINKS = re.compile(r'GeographicLib|GDAL|PROJ|proj\b|ccvpe_maps|ccvpe_geo')

breaches = []
checked = 0
for folder in FRONT_ENDS:
    for name in sorted(os.listdir(os.path.join(ROOT, folder))):
        if not name.endswith(('.cpp', '.hpp')):
            continue
        path = os.path.join(folder, name)
        checked += 1
        with open(os.path.join(ROOT, path)) as f:
            for number, line in enumerate(f, 1):
                code = line.split('//', 1)[0]
                if HEADERS.search(code):
                    breaches.append('%s:%d: includes a geodesy / raster header: %s' % (path, number, line.strip()))
                m = CALLS.search(re.sub(r'"(\\.|[^"\\])*"', '""', code))  # not in string literals
                if m:
                    breaches.append('%s:%d: calls %s (the library does that): %s' % (path, number, m.group(0).strip(),
                                                                                   line.strip()))
links = 0
for cmake in ['src/cli/CMakeLists.txt', 'python/CMakeLists.txt']:
    with open(os.path.join(ROOT, cmake)) as f:
        text = f.read()
    for m in LINKS.finditer(text):
        links += 1
        bad = FORBIDDEN_LINKS.search(m.group(2))
        if bad:
            breaches.append('%s: %s links %s (only ccvpe::ccvpe and its own parsers)' % (cmake, m.group(1), bad.group(0)))
if checked < 5 or links != 2:
    breaches.append('found %d front-end sources and %d link lines: the layout changed, update this check' %
                    (checked, links))
for b in breaches:
    print(b)
print('front ends: %d sources, %d link lines, %d breaches' % (checked, links, len(breaches)))
sys.exit(1 if breaches else 0)
