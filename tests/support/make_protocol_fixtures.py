#!/usr/bin/env python3
"""Small fake datasets in the authors' layouts, for tests/check_protocols.py
(run once; the committed tree under tests/data/protocol was written by it):

    make_protocol_fixtures.py DIR

DIR/VIGOR: the crossarea test cities (SanFrancisco, Chicago), two panoramas
each (256 x 128), 640 x 640 aerial images (the size the labels assume), CCVPE's label layout
(splits_new/<City>/satellite_list.txt, pano_label_balanced.txt) and
crossarea_orientation_test.npy with one rotation per test row (ROTATIONS:
one of them rolls by exactly 90.5 columns, so torch.round's halves to even
matter).
DIR/KITTI: one drive of three frames in HighlyAccurate's layout (raw_data
image_02 and oxts, satmap 512 x 512) with test1_files.txt (shifts and
thetas) and train_files.txt.
DIR/Oxford: a 1800 x 1800 px stand-in for satellite_map_new.png and three
ground images at map pixels OXFORD_FRAMES (their UTM positions through the
loader's control-point fit), listed in test1_j.txt, test2_j.txt and
test3_j.txt alike, with test_yaw.npy.
Images are drawn from a seeded random, in PNG.
"""
import os
import random
import struct
import sys

from PIL import Image, ImageDraw

# degrees; 50.90625 / 360 * 640 = 90.5 exactly: rounds to 90 (even), not 91
ROTATIONS = [197.57286141, 50.90625, 301.25, 12.0078125]
DRIVE = '2011_09_26/2011_09_26_drive_0001_sync'
KITTI_FRAMES = [('0000000003', '0.7830', '0.5 -0.25 0.3'), ('0000000005', '-2.4150', '-0.8125 0.375 -0.6'),
                ('0000000007', '3.0010', '0.0 0.9 0.95')]


def picture(w, h, rng):
    im = Image.new('RGB', (w, h), tuple(rng.randrange(40, 200) for _ in range(3)))
    d = ImageDraw.Draw(im)
    for _ in range(60):
        x, y = rng.randrange(w), rng.randrange(h)
        s = rng.randrange(3, max(4, w // 6))
        d.rectangle([x, y, x + s, y + rng.randrange(3, max(4, h // 6))],
                    fill=tuple(rng.randrange(256) for _ in range(3)))
    return im


def npy_f64(path, values):
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (%d,), }" % len(values)
    header += ' ' * (63 - (10 + len(header)) % 64) + '\n'
    with open(path, 'wb') as f:
        f.write(b'\x93NUMPY\x01\x00' + struct.pack('<H', len(header)) + header.encode('latin-1'))
        f.write(struct.pack('<%dd' % len(values), *values))


def vigor(root, rng):
    for city in ('SanFrancisco', 'Chicago'):
        os.makedirs(os.path.join(root, city, 'panorama'))
        os.makedirs(os.path.join(root, city, 'satellite'))
        os.makedirs(os.path.join(root, 'splits_new', city))
        sats = ['satellite_%s_%d.png' % (city, k) for k in range(5)]
        for s in sats:
            picture(640, 640, rng).save(os.path.join(root, city, 'satellite', s))
        with open(os.path.join(root, 'splits_new', city, 'satellite_list.txt'), 'w') as f:
            f.write(''.join(s + '\n' for s in sats))
        lines = []
        for k in range(2):
            pano = '%s_pano_%d.png' % (city, k)
            picture(256, 128, rng).save(os.path.join(root, city, 'panorama', pano))
            fields = [pano]
            for j in range(4):   # SAT DLAT DLON: pixels of the 640 px image, the camera inside
                fields += [sats[(k + j) % 5], '%.4f' % rng.uniform(-300, 300), '%.4f' % rng.uniform(-300, 300)]
            lines.append(' '.join(fields))
        with open(os.path.join(root, 'splits_new', city, 'pano_label_balanced.txt'), 'w') as f:
            f.write(''.join(l + '\n' for l in lines))
    npy_f64(os.path.join(root, 'crossarea_orientation_test.npy'), ROTATIONS)


def kitti(root, rng):
    drive = os.path.join(root, 'raw_data', DRIVE)
    os.makedirs(os.path.join(drive, 'image_02', 'data'))
    os.makedirs(os.path.join(drive, 'oxts', 'data'))
    os.makedirs(os.path.join(root, 'satmap', DRIVE))
    test = []
    for frame, yaw, rest in KITTI_FRAMES:
        picture(311, 94, rng).save(os.path.join(drive, 'image_02', 'data', frame + '.png'))
        picture(512, 512, rng).save(os.path.join(root, 'satmap', DRIVE, frame + '.png'))
        with open(os.path.join(drive, 'oxts', 'data', frame + '.txt'), 'w') as f:
            f.write('49.015 8.43 116.4 0.012 -0.004 %s' % yaw + ' 0.1' * 24 + '\n')
        test.append('%s/%s.png %s' % (DRIVE, frame, rest))
    with open(os.path.join(root, 'test1_files.txt'), 'w') as f:
        f.write(''.join(l + '\n' for l in test))
    with open(os.path.join(root, 'train_files.txt'), 'w') as f:
        f.write('%s/%s.png\n' % (DRIVE, KITTI_FRAMES[0][0]))


# The five control points of CCVPE's Oxford map (UTM -> map pixel), as its loader fits them.
OXFORD_CONTROL = [((619400., 5736195.), (900., 900.)), ((619400., 5734600.), (492., 18168.)),
                  ((620795., 5736195.), (15966., 1260.)), ((620795., 5734600.), (15553., 18528.)),
                  ((620100., 5735400.), (8255., 9688.))]
# camera pixels on the 1800 px fake map, yaw (radians, 0 = west, clockwise)
OXFORD_FRAMES = [((700.3, 950.8), 0.3), ((1020.6, 610.2), 2.9), ((1240.1, 1300.5), -1.2)]


def oxford(root, rng):
    import numpy as np
    X = np.hstack([np.array([p for p, _ in OXFORD_CONTROL]), np.ones((5, 1))])
    Y = np.hstack([np.array([q for _, q in OXFORD_CONTROL]), np.ones((5, 1))])
    A = np.linalg.lstsq(X, Y, rcond=None)[0]          # [E N 1] A = [u v 1]
    M = A[:2, :2].T
    c = A[2, :2]
    os.makedirs(os.path.join(root, '2015-08-14-14-54-57', 'ground'))
    picture(1800, 1800, rng).save(os.path.join(root, 'satellite_map_new.png'))
    lines, yaws = [], []
    for (u, v), yaw in OXFORD_FRAMES:
        e, n = np.linalg.solve(M, np.array([u, v]) - c)
        name = '2015-08-14-14-54-57/ground/%.4f_%.4f.png' % (e, n)
        picture(240, 160, rng).save(os.path.join(root, name))
        lines.append('%s satellite/none.png %.6f %.6f' % (name, e, n))
        yaws.append(yaw)
    for k in (1, 2, 3):   # the loader reads all three test files: the same frames thrice
        with open(os.path.join(root, 'test%d_j.txt' % k), 'w') as f:
            f.write(''.join(l + '\n' for l in lines))
    npy_f64(os.path.join(root, 'test_yaw.npy'), yaws * 3)


def main(d):
    rng = random.Random(2029)
    vigor(os.path.join(d, 'VIGOR'), rng)
    kitti(os.path.join(d, 'KITTI'), rng)
    oxford(os.path.join(d, 'Oxford'), rng)


if __name__ == '__main__':
    main(sys.argv[1])
