#!/usr/bin/env python3
"""Pillow itself on a grid of odd sizes, for test_preprocess.cpp:

    pillow_resize.py DIR

writes DIR/in_K.png (a random RGB image, seeded) and DIR/out_K.raw (its
Image.resize((ow, oh), Image.BILINEAR), the reference's resize, as raw RGB
bytes) for every case K, and DIR/cases.txt: one 'K w h ow oh' line each.
"""
import os
import random
import sys

from PIL import Image

SOURCES = [(1, 1), (5, 3), (7, 15), (33, 17), (48, 64), (37, 101), (640, 320)]
TARGETS = [(1, 1), (3, 2), (15, 7), (17, 33), (64, 48), (512, 512), (640, 320)]

d = sys.argv[1]
rng = random.Random(2026)
with open(os.path.join(d, 'cases.txt'), 'w') as cases:
    k = 0
    for w, h in SOURCES:
        for ow, oh in TARGETS:
            if (w, h) == (ow, oh) or (w * h > 1000 and ow * oh > 100000):
                continue
            im = Image.frombytes('RGB', (w, h), bytes(rng.randrange(256) for _ in range(3 * w * h)))
            im.save(os.path.join(d, 'in_%d.png' % k))
            with open(os.path.join(d, 'out_%d.raw' % k), 'wb') as f:
                f.write(im.resize((ow, oh), Image.BILINEAR).tobytes())
            cases.write('%d %d %d %d %d\n' % (k, w, h, ow, oh))
            k += 1
