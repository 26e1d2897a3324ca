#!/usr/bin/env python3
"""The layer rule (docs/architecture.md "Layers"): no file includes a header of
a layer it may not use, nor a library its layer does not name, and no layer's
target links a layer it may not use.

    check_layers.py SOURCE_DIR

The table of docs/architecture.md gives each layer its folder, its public
headers (include/ccvpe/NAME.hpp), the layers it uses (it may also use what
those use) and the libraries its own files include. Every folder of src/ and
every public header must be in the table. Prints each breach as FILE:LINE (or
FILE) and exits 1 when there is one.
"""
import os
import re
import sys

ROOT = sys.argv[1]
DOC = 'docs/architecture.md'
# A library's include prefixes (system headers are not checked).
LIBRARIES = {
    'zlib': ('zlib.h',), 'OpenMP': ('omp.h',), 'OpenCV': ('opencv2/',), 'nlohmann-json': ('nlohmann/',),
    'GeographicLib': ('GeographicLib/',), 'GDAL': ('gdal', 'ogr_', 'cpl_'), 'PROJ': ('proj.h', 'proj/'),
    'Eigen': ('Eigen/',), 'CLI11': ('CLI/',), 'pybind11': ('pybind11/',),
}
INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]')
LINKS = re.compile(r'target_link_libraries\s*\(\s*(\S+)([^)]*)\)', re.S)

breaches = []


def names(cell):
    return [n.strip('` ') for n in cell.split(',') if n.strip('` ') not in ('', '-')]


def read_table():
    """{layer: {folder, headers, uses, libraries}} from the first table whose header row starts with 'layer'."""
    layers, in_table = {}, False
    with open(os.path.join(ROOT, DOC)) as f:
        for line in f:
            cells = [c.strip() for c in line.strip().strip('|').split('|')] if line.startswith('|') else None
            if cells and cells[0] == 'layer':
                in_table = True
            elif in_table and cells and not set(cells[0]) <= set('-: '):
                if len(cells) != 5:
                    sys.exit('%s: a layer row needs 5 cells (layer, folder, headers, uses, libraries): %s' % (DOC, line))
                layer, folder, headers, uses, libraries = cells
                layers[layer.strip('`')] = {'folder': folder.strip('`/'), 'headers': names(headers),
                                            'uses': names(uses), 'libraries': names(libraries)}
            elif in_table and not cells:
                break
    if not layers:
        sys.exit('%s: no layer table (a row starting "| layer |")' % DOC)
    return layers


layers = read_table()
for name, layer in layers.items():
    for other in layer['uses']:
        if other not in layers:
            breaches.append('%s: layer %s uses %s, which is not in the table' % (DOC, name, other))
    for lib in layer['libraries']:
        if lib not in LIBRARIES:
            breaches.append('%s: layer %s names the library %s; this check knows %s' %
                            (DOC, name, lib, ', '.join(LIBRARIES)))


def reachable(name):
    """The layers `name` may use: itself, and what its uses may use."""
    seen, todo = set(), [name]
    while todo:
        n = todo.pop()
        if n in layers and n not in seen:
            seen.add(n)
            todo += layers[n]['uses']
    return seen


allowed = {name: reachable(name) for name in layers}
folder_layer = {layer['folder']: name for name, layer in layers.items()}
header_layer = {}
for name, layer in layers.items():
    for h in layer['headers']:
        header_layer['ccvpe/%s.hpp' % h] = name
        if not os.path.isfile(os.path.join(ROOT, 'include', 'ccvpe', h + '.hpp')):
            breaches.append('%s: layer %s lists include/ccvpe/%s.hpp, which does not exist' % (DOC, name, h))

# The files to check, each with its layer.
files = []
for h in sorted(os.listdir(os.path.join(ROOT, 'include', 'ccvpe'))):
    path = 'include/ccvpe/' + h
    if 'ccvpe/' + h not in header_layer:
        breaches.append('%s: in no layer of the table in %s' % (path, DOC))
    else:
        files.append((path, header_layer['ccvpe/' + h]))
for d in sorted(os.listdir(os.path.join(ROOT, 'src'))):
    if os.path.isdir(os.path.join(ROOT, 'src', d)) and 'src/' + d not in folder_layer:
        breaches.append('src/%s/: in no layer of the table in %s' % (d, DOC))
for folder, name in sorted(folder_layer.items()):
    if not os.path.isdir(os.path.join(ROOT, folder)):
        breaches.append('%s: the folder %s of layer %s does not exist' % (DOC, folder, name))
    for dirpath, _, filenames in os.walk(os.path.join(ROOT, folder)):
        for n in sorted(filenames):
            if n.endswith(('.cpp', '.hpp', '.in')):
                files.append((os.path.relpath(os.path.join(dirpath, n), ROOT), name))


def layer_of_local(path, target):
    """The layer of the file that a quoted, non-ccvpe/ include of `path` names."""
    rel = os.path.normpath(os.path.join(os.path.dirname(path), target))
    for folder, name in folder_layer.items():
        if rel.startswith(folder + '/'):
            return name
    return None


for path, layer in files:
    with open(os.path.join(ROOT, path)) as f:
        for number, line in enumerate(f, 1):
            m = INCLUDE.match(line)
            if not m:
                continue
            kind, target = m.groups()
            if target.startswith('ccvpe/'):
                to = header_layer.get(target)
                if to is None:
                    breaches.append('%s:%d: includes %s, in no layer of the table' % (path, number, target))
                    continue
            elif kind == '"':
                to = layer_of_local(path, target)
                if to is None:
                    breaches.append('%s:%d: includes %s, outside every layer\'s folder' % (path, number, target))
                    continue
            else:
                lib = next((lib for lib, prefixes in LIBRARIES.items() if target.startswith(prefixes)), None)
                if lib and lib not in layers[layer]['libraries']:
                    breaches.append('%s:%d: includes <%s>, but layer %s does not use %s' %
                                    (path, number, target, layer, lib))
                continue
            if to not in allowed[layer]:
                breaches.append('%s:%d: includes %s (layer %s), but layer %s may not use it' %
                                (path, number, target, to, layer))

# The targets: ccvpe_NAME / ccvpe::NAME link only layers their own may use.
links = 0
for name, layer in layers.items():
    cmake = os.path.join(layer['folder'], 'CMakeLists.txt')
    if not os.path.isfile(os.path.join(ROOT, cmake)):
        breaches.append('%s: missing (every layer\'s folder defines its target)' % cmake)
        continue
    with open(os.path.join(ROOT, cmake)) as f:
        text = f.read()
    for m in LINKS.finditer(text):
        links += 1
        for item in m.group(2).split():
            t = re.fullmatch(r'ccvpe(?:_|::)(\w+)|(ccvpe)', item)
            if not t:
                continue
            to = t.group(1) or t.group(2)
            if to == 'ccvpe':  # ccvpe::ccvpe, every layer: only a front end (a layer no other uses) links it
                if any(name in layers[n]['uses'] for n in layers):
                    breaches.append('%s: %s links %s, but only a front end may' % (cmake, m.group(1), item))
            elif to not in layers:
                breaches.append('%s: %s links %s, which is not a layer of the table' % (cmake, m.group(1), item))
            elif to not in allowed[name]:
                breaches.append('%s: %s links %s, a layer %s may not use' % (cmake, m.group(1), item, name))

for b in breaches:
    print(b)
print('layers: %d layers, %d files, %d link lines, %d breaches' % (len(layers), len(files), links, len(breaches)))
sys.exit(1 if breaches else 0)
