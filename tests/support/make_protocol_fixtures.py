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
thetas) and train_files.txt. Images are drawn from a seeded random, in PNG.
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


def main(d):
    rng = random.Random(2029)
    vigor(os.path.join(d, 'VIGOR'), rng)
    kitti(os.path.join(d, 'KITTI'), rng)


if __name__ == '__main__':
    main(sys.argv[1])
