#!/usr/bin/env python3
"""tools/ccvpe-convert's two paths write the same bytes: the library's
tensor table and writer through the Python module (`import ccvpe`, on
PYTHONPATH) and its own standard-library ones (CCVPE_CONVERT_STDLIB=1).

    CCVPE_SEEDED_WEIGHTS=build/ccvpe-seeded-weights CCVPE_TEST_DATA=tests/data \\
    PYTHONPATH=build/python python3 tools/tests/test_convert_library.py

The checkpoints are the seeded ones tests/make_models.cmake converts (from
ccvpe-seeded-weights), in float32 and float16; small tensors add the
float16 rounding cases and the values a file cannot hold.
"""
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
os.environ['CCVPE_CONVERT_STDLIB'] = '1'
import test_convert as tc  # noqa: E402  (its converter, tc.cc, takes the standard-library path)
del os.environ['CCVPE_CONVERT_STDLIB']

stdlib = tc.cc
library = tc._load_converter()
FAMILIES = tc.FAMILIES


def read(path):
    with open(path, 'rb') as f:
        return f.read()


class LibraryPathTest(tc.TmpDirTest):
    def setUp(self):
        if library._LIB is None:
            self.fail('the ccvpe module is not importable (PYTHONPATH=build/python, -DCCVPE_PYTHON=ON)')
        self.assertIsNone(stdlib._LIB)
        tc.TmpDirTest.setUp(self)

    def test_same_tensor_tables(self):
        for family in FAMILIES:
            self.assertEqual(list(library.expected_tensors(family).items()),
                             list(stdlib.expected_tensors(family).items()), family)

    def test_seeded_checkpoints_same_bytes(self):
        generator, data = os.environ['CCVPE_SEEDED_WEIGHTS'], os.environ['CCVPE_TEST_DATA']
        for family in FAMILIES:
            npz = self.path(family + '.npz')
            subprocess.run([generator, '--variant', family, '--seed', '1',
                            '--manifest', os.path.join(data, 'manifest-%s.json' % family),
                            '--bnstats', os.path.join(data, 'bnstats-%s-seed1.npz' % family),
                            '--out', npz], check=True, stdout=subprocess.DEVNULL)
            for dtype in ('f32', 'f16'):
                outs = []
                for conv in (stdlib, library):
                    out = self.path('%s-%s-%d.ccvpe' % (family, dtype, len(outs)))
                    conv.convert(npz, out, dtype=dtype)
                    outs.append(out)
                self.assertEqual(read(outs[0]), read(outs[1]), '%s %s' % (family, dtype))
                for out in outs:
                    os.remove(out)
            os.remove(npz)

    def write_both(self, values, dtype):
        md = stdlib.family_metadata('kitti', 'zero', 'edge cases')
        results = []
        for conv in (stdlib, library):
            out = self.path('edge-%d.bin' % len(results))
            ts = [('t', conv.Tensor('float32', (len(values),), data=tc.f32(values))),
                  ('u.weight', conv.Tensor('float32', (1, 3, 1, 1), data=tc.f32([1.0, -0.0, 2.5])))]
            try:
                results.append((conv.write_weight_file(out, md, ts, dtype), read(out)))
            except conv.ConvertError as e:
                results.append(('error', str(e), e.path))
                self.assertFalse(os.path.exists(out) or os.path.exists(out + '.tmp'))
        return results

    def test_float16_rounding_same_bytes(self):
        edges = [0.0, -0.0, 1 + 2 ** -11, 1 + 3 * 2 ** -11, 2 ** -24, 2 ** -25, 3 * 2 ** -26, 2 ** -14,
                 65504.0, 65519.99, -65519.99, 1e-30, 1 / 3, 3.4e38 / 1e34]
        for dtype in (stdlib.DT_F32, stdlib.DT_F16):
            a, b = self.write_both(edges, dtype)
            self.assertEqual(a, b, dtype)
            self.assertNotEqual(a[0], 'error')

    def test_same_refusals(self):
        for values, dtype, fragment in (([1.0, float('nan')], stdlib.DT_F32, 'holds NaN at index 1'),
                                        ([float('-inf')], stdlib.DT_F16, 'holds -inf at index 0'),
                                        ([1.0, 70000.0], stdlib.DT_F16, 'float16 range'),
                                        ([-65520.0], stdlib.DT_F16, 'value -65520.0 at index 0')):
            a, b = self.write_both(values, dtype)
            self.assertEqual(a, b)
            self.assertEqual(a[0], 'error')
            self.assertIn(fragment, a[1])

    def test_unwritable_path_named(self):
        out = os.path.join(self.path('missing-dir'), 'x.ccvpe')
        t = library.Tensor('float32', (1,), data=tc.f32([1.0]))
        with self.assertRaises(library.ConvertError) as e:
            library.write_weight_file(out, [], [('x', t)])
        self.assertEqual(e.exception.path, out)
        self.assertTrue(str(e.exception).startswith('cannot write: '), e.exception)


if __name__ == '__main__':
    unittest.main()
