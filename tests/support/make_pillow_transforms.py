#!/usr/bin/env python3
"""Pillow's geometry on a grid of sizes, angles and shifts, saved as the
fixtures of tests/test_image_transform.cpp (run once; Debian bookworm's
python3-pil 9.4.0 wrote the committed files):

    make_pillow_transforms.py DIR

For every size WxH: DIR/src_WxH.png (a seeded textured RGB image), and
DIR/rotate_WxH.png / DIR/translate_WxH.png: the outputs of Image.rotate(a)
(defaults: NEAREST, same size) for every angle of ANGLES and of
Image.transform(size, AFFINE, (1, 0, dx, 0, 1, dy), BILINEAR) for every shift
of SHIFTS, side by side in that order. DIR/kitti.png: SatGrdDatasetTest's
chain (rotate, two bilinear shifts, rotate, torchvision's center_crop) on
src_KITTI. DIR/cases.txt names every parameter with repr().
"""
import os
import random
import sys

from PIL import Image

SIZES = [(37, 23), (31, 31), (16, 45), (64, 64)]
ANGLES = [0.0, 90.0, 180.0, 270.0, -90.0, 360.0, 0.7, -0.7, 10.0, -10.0, 33.3, 45.0, 123.456789, -179.3,
          200.5, 359.99, 1e-20, 7.5]
SHIFTS = [(0.0, 0.0), (0.5, -0.5), (0.3, 0.7), (-2.25, 1.75), (12.6, -3.1), (-40.0, 5.5), (3.0, 0.0),
          (26.0000001, 6.2601)]
KITTI = ((96, 80), -74.3268, (24.5193, 5.9027), (-10.7137, 3.3308), 6.1234, 64)


def source(w, h, rng):
    px = []
    for y in range(h):
        for x in range(w):
            for c in range(3):
                px.append((x * (5 + 3 * c) + y * (11 - 2 * c) + rng.randrange(64)) % 256)
    return Image.frombytes('RGB', (w, h), bytes(px))


def tiled(images):
    w, h = images[0].size
    out = Image.new('RGB', (w * len(images), h))
    for i, im in enumerate(images):
        out.paste(im, (i * w, 0))
    return out


def main(d):
    rng = random.Random(29)
    lines = ['angles ' + ' '.join(repr(a) for a in ANGLES),
             'shifts ' + ' '.join('%r,%r' % s for s in SHIFTS)]
    for w, h in SIZES:
        src = source(w, h, rng)
        src.save(os.path.join(d, 'src_%dx%d.png' % (w, h)))
        tiled([src.rotate(a) for a in ANGLES]).save(os.path.join(d, 'rotate_%dx%d.png' % (w, h)))
        tiled([src.transform(src.size, Image.AFFINE, (1, 0, dx, 0, 1, dy), resample=Image.BILINEAR)
               for dx, dy in SHIFTS]).save(os.path.join(d, 'translate_%dx%d.png' % (w, h)))
        lines.append('size %d %d' % (w, h))
    (w, h), rot1, align, shift, rot2, crop = KITTI
    src = source(w, h, rng)
    src.save(os.path.join(d, 'src_kitti.png'))
    im = src.rotate(rot1)
    im = im.transform(im.size, Image.AFFINE, (1, 0, align[0], 0, 1, align[1]), resample=Image.BILINEAR)
    im = im.transform(im.size, Image.AFFINE, (1, 0, shift[0], 0, 1, shift[1]), resample=Image.BILINEAR)
    im = im.rotate(rot2)
    left, top = int(round((w - crop) / 2.0)), int(round((h - crop) / 2.0))   # torchvision center_crop
    im.crop((left, top, left + crop, top + crop)).save(os.path.join(d, 'kitti.png'))
    lines.append('kitti %r %r %r %r %r %r %d' % (rot1, align[0], align[1], shift[0], shift[1], rot2, crop))
    with open(os.path.join(d, 'cases.txt'), 'w') as f:
        f.write('\n'.join(lines) + '\n')


if __name__ == '__main__':
    main(sys.argv[1])
