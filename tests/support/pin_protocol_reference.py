#!/usr/bin/env python3
"""Runs the authors' own test scripts (tudelft-iv/CCVPE train_VIGOR.py,
train_KITTI.py and train_OxfordRobotCar.py with --training False, unchanged) on the fake datasets of
make_protocol_fixtures.py with the seeded weights, and writes what they
measured, pair by pair, for tests/check_protocols.py. Run once (needs torch,
torchvision and root, for the authors' hard-coded dataset paths):

    pin_protocol_reference.py --authors DIR --fixtures tests/data/protocol \\
        --vigor-pt vigor-s1.pt --kitti-pt kitti-s1.pt --oxford-pt oxford-s1.pt \\
        --out tests/data/protocol/expected.json [--only vigor|kitti|oxford]

DIR holds the authors' repository (datasets.py, models.py, train_*.py,
efficientnet_pytorch/). The scripts read their datasets from
/home/zxia/datasets/VIGOR and /scratch/zxia/...; those paths are made
symbolic links to the fixtures for the run, and EfficientNet's download of
ImageNet weights (overwritten by the checkpoint) is skipped. Each pair's ground-truth and
predicted cells are recorded by wrapping np.unravel_index (the loops call it
for the truth, then for the prediction); the errors are the scripts' own
lists (distance_in_meters, orientation_error, ...), read from the module's
globals when it finishes. Nothing of the authors' code is copied.
"""
import argparse
import contextlib
import io
import json
import os
import runpy
import shutil
import sys
import tempfile

import numpy as np


def link(target, path):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    if os.path.islink(path) or os.path.exists(path):
        os.remove(path)
    os.symlink(target, path)


def stub_unused_imports():
    """models.py imports IPython.display, matplotlib.pyplot and
    torch.utils.tensorboard, which the test scripts never call; Debian's
    torch comes without them. Empty modules stand in where one is missing."""
    import importlib
    import types
    for name, attrs in (('IPython.display', ['Image']), ('matplotlib.pyplot', []),
                        ('torch.utils.tensorboard', ['SummaryWriter'])):
        try:
            importlib.import_module(name)
        except ImportError:
            parent, child = name.rsplit('.', 1)
            try:
                top = importlib.import_module(parent)
            except ImportError:
                top = sys.modules[parent] = types.ModuleType(parent)
            mod = types.ModuleType(name)
            for x in attrs:
                setattr(mod, x, None)
            setattr(top, child, mod)
            sys.modules[name] = mod


def run_script(authors, script, argv, cwd):
    stub_unused_imports()
    cells = []
    real = np.unravel_index

    def recording(index, shape, *rest, **kw):
        out = real(index, shape, *rest, **kw)
        cells.append([int(out[1]), int(out[2])])
        return out

    old_cwd, old_argv, old_path = os.getcwd(), sys.argv, list(sys.path)
    os.chdir(cwd)
    sys.argv = [script] + argv
    sys.path.insert(0, authors)
    np.unravel_index = recording
    # The ImageNet weights from_pretrained downloads are overwritten by the
    # checkpoint anyway; this machine has no network.
    import efficientnet_pytorch.model as effnet
    effnet.load_pretrained_weights = lambda *args, **kw: None
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            g = runpy.run_path(os.path.join(authors, script), run_name='__main__')
    finally:
        np.unravel_index = real
        os.chdir(old_cwd)
        sys.argv = old_argv
        sys.path[:] = old_path
        for m in [m for m in sys.modules if m in ('datasets', 'models', 'losses') or m.startswith('efficientnet_pytorch')]:
            del sys.modules[m]
    return g, cells, out.getvalue()


def summary(values):
    return {'mean': float(np.mean(values)), 'median': float(np.median(values))}


def vigor(a, tmp):
    link(os.path.abspath(os.path.join(a.fixtures, 'VIGOR')), '/home/zxia/datasets/VIGOR')
    cwd = os.path.join(tmp, 'vigor')
    os.makedirs(os.path.join(cwd, 'models', 'VIGOR', 'samearea'))
    shutil.copy(a.vigor_pt, os.path.join(cwd, 'models', 'VIGOR', 'samearea', 'model.pt'))
    shutil.copy(os.path.join(a.fixtures, 'VIGOR', 'crossarea_orientation_test.npy'), cwd)
    g, cells, text = run_script(a.authors, 'train_VIGOR.py', ['--area', 'crossarea', '--training', 'False'], cwd)
    n = len(g['distance_in_meters'])
    assert len(cells) == 2 * n and len(g['orientation_error']) == n, text
    pairs = [{'gt_cell': cells[2 * k], 'pred_cell': cells[2 * k + 1], 'localization_m': float(g['distance_in_meters'][k]),
              'orientation_deg': float(g['orientation_error'][k])} for k in range(n)]
    return {'pairs': pairs, 'localization_m': summary(g['distance_in_meters']),
            'orientation_deg': summary(g['orientation_error']), 'printed': text.splitlines()[-8:]}


def kitti(a, tmp, rotation_range):
    root = os.path.abspath(os.path.join(a.fixtures, 'KITTI'))
    link(root, '/scratch/zxia/datasets/KITTI')
    loader = '/scratch/zxia/experiments/HighlyAccurate/dataLoader/'
    link(os.path.join(root, 'train_files.txt'), loader + 'train_files.txt')
    link(os.path.join(root, 'test1_files.txt'), loader + 'test1_files.txt')
    link(os.path.join(root, 'test1_files.txt'), loader + 'test2_files.txt')   # the script runs both
    cwd = os.path.join(tmp, 'kitti%d' % rotation_range)
    os.makedirs(os.path.join(cwd, 'models', 'KITTI', 'no_orientation_prior'))
    shutil.copy(a.kitti_pt, os.path.join(cwd, 'models', 'KITTI', 'no_orientation_prior', 'model.pt'))
    g, cells, text = run_script(a.authors, 'train_KITTI.py',
                                ['--training', 'False', '--rotation_range', str(rotation_range)], cwd)
    n = len(g['distance_in_meters'])   # the test2 loop's, on the same file
    assert len(cells) == 4 * n, text
    pairs = [{'gt_cell': cells[2 * k], 'pred_cell': cells[2 * k + 1], 'localization_m': float(g['distance_in_meters'][k]),
              'orientation_deg': float(g['orientation_error'][k]),
              'lateral_m': float(g['lateral_error_in_meters'][k]),
              'longitudinal_m': float(g['longitudinal_error_in_meters'][k])} for k in range(n)]
    assert [p['gt_cell'] for p in pairs] == [c for c in cells[2 * n::2]]
    return {'pairs': pairs, 'localization_m': summary(g['distance_in_meters']),
            'orientation_deg': summary(g['orientation_error']),
            'lateral_m': summary(g['lateral_error_in_meters']),
            'longitudinal_m': summary(g['longitudinal_error_in_meters']), 'printed': text.splitlines()[-12:]}


def oxford(a, tmp):
    root = os.path.abspath(os.path.join(a.fixtures, 'Oxford'))
    link(root, '/scratch/zxia/datasets/Oxford_5m_sampling')
    link(os.path.abspath(a.oxford_pt),
         '/scratch/zxia/checkpoints/TPAMI/main/TPAMI_Oxford_lr_0.0001_weight_ori_10.0/39/model.pt')
    cwd = os.path.join(tmp, 'oxford')
    os.makedirs(cwd)
    g, cells, text = run_script(a.authors, 'train_OxfordRobotCar.py', ['--training', 'False'], cwd)
    n = len(g['distance_error'])   # the test3 loop's, on the same frames as test1
    assert len(cells) == 6 * n, text
    mpp = g['meters_per_pixel']
    metres = lambda x: float(x * mpp / 512 * 800)   # as the script prints them
    pairs = [{'gt_cell': cells[2 * k], 'pred_cell': cells[2 * k + 1], 'localization_m': metres(g['distance_error'][k]),
              'orientation_deg': float(g['orientation_error'][k]), 'lateral_m': metres(g['lateral_error'][k]),
              'longitudinal_m': metres(g['longitudinal_error'][k])} for k in range(n)]
    return {'pairs': pairs,
            'localization_m': {'mean': float(np.mean(g['distance_error']) * mpp / 512 * 800),
                               'median': float(np.median(g['distance_error']) * mpp / 512 * 800)},
            'orientation_deg': summary(g['orientation_error']),
            'lateral_m': summary(np.array(g['lateral_error']) * mpp / 512 * 800),
            'longitudinal_m': summary(np.array(g['longitudinal_error']) * mpp / 512 * 800),
            'printed': text.splitlines()[-12:]}


def main():
    p = argparse.ArgumentParser()
    p.add_argument('--authors', required=True)
    p.add_argument('--fixtures', required=True)
    p.add_argument('--vigor-pt', required=True)
    p.add_argument('--kitti-pt', required=True)
    p.add_argument('--oxford-pt', required=True)
    p.add_argument('--only', help='one case: vigor, kitti or oxford (the others are kept from --out)')
    p.add_argument('--out', required=True)
    a = p.parse_args()
    import torch
    import PIL
    result = json.load(open(a.out)) if a.only and os.path.exists(a.out) else {}
    result.update({'made_by': 'tests/support/pin_protocol_reference.py: the authors\' train_VIGOR.py, '
                              'train_KITTI.py and train_OxfordRobotCar.py (tudelft-iv/CCVPE), --training False, '
                              'seeded weights seed 1',
                   'torch': torch.__version__, 'pillow': PIL.__version__})
    with tempfile.TemporaryDirectory() as tmp:
        if a.only in (None, 'vigor'):
            result['vigor_crossarea'] = vigor(a, tmp)
        if a.only in (None, 'kitti'):
            result['kitti_rotation_range_180'] = kitti(a, tmp, 180)
            result['kitti_rotation_range_10'] = kitti(a, tmp, 10)
        if a.only in (None, 'oxford'):
            result['oxford_test'] = oxford(a, tmp)
    with open(a.out, 'w') as f:
        json.dump(result, f, indent=1)
        f.write('\n')


if __name__ == '__main__':
    main()
