#!/usr/bin/env python3
"""Tests of tools/ccvpe-convert (standard library only; no torch, no numpy).

    python3 tools/tests/test_convert.py [-v]

The .pt/.npz fixtures in data/ were written by make_fixtures.py (torch);
the full-size checkpoints used here are built in-test: .npz through a small
.npy writer and .pt through a hand-written pickle of the same opcodes
torch.save emits, with zero-filled (deflated) data, so they stay fast.
"""
import collections
import contextlib
import importlib.machinery
import importlib.util
import io
import json
import math
import mmap
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import unittest
import zipfile
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, 'data')
SCRIPT = os.path.join(os.path.dirname(HERE), 'ccvpe-convert')


def _load_converter():
    loader = importlib.machinery.SourceFileLoader('ccvpe_convert', SCRIPT)
    spec = importlib.util.spec_from_loader('ccvpe_convert', loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


cc = _load_converter()
FAMILIES = ('vigor', 'kitti', 'oxford')


# ---- helpers ---------------------------------------------------------------

def numel(shape):
    n = 1
    for d in shape:
        n *= d
    return n


_ZERO = bytes(4 * max(numel(s) for f in FAMILIES
                      for s, _d in cc.expected_tensors(f).values()))


def f32(values):
    return struct.pack('<%df' % len(values), *values)


def synthetic(family, values=None, drop_optional=False):
    """name -> Tensor for the family's full state_dict, zero-filled (views
    of one shared buffer) except for the float tensors given in values."""
    values = values or {}
    out = collections.OrderedDict()
    for name, (shape, dtype) in cc.expected_tensors(family).items():
        if drop_optional and cc.is_dropped(name):
            continue
        isz = 8 if dtype == 'int64' else 4
        if name in values:
            data = f32(values[name])
            assert len(data) == numel(shape) * 4, name
        else:
            data = memoryview(_ZERO)[:numel(shape) * isz]
        out[name] = cc.Tensor(dtype, shape, data=data)
    return out


def npy_bytes(descr, shape, data, fortran=False):
    header = "{'descr': '%s', 'fortran_order': %s, 'shape': %r, }" % (
        descr, 'True' if fortran else 'False', tuple(shape))
    pad = 64 - (10 + len(header) + 1) % 64
    header = header + ' ' * pad + '\n'
    return b'\x93NUMPY\x01\x00' + struct.pack('<H', len(header)) + header.encode('latin1') + data


def write_npz(path, arrays, compress=True):
    """arrays: [(name, descr, shape, data bytes)]; zero data compresses to
    almost nothing with deflate, which keeps full-size files cheap."""
    mode = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, 'w', mode, compresslevel=1 if compress else None) as z:
        for name, descr, shape, data in arrays:
            with z.open(name + '.npy', 'w', force_zip64=True) as f:
                f.write(npy_bytes(descr, shape, b''))
                f.write(data)


def family_npz(path, family, values=None, rename=None):
    arrays = []
    for name, t in synthetic(family, values).items():
        arrays.append(((rename or {}).get(name, name),
                       '<i8' if t.dtype == 'int64' else '<f4', t.shape, t._data))
    write_npz(path, arrays)


class TorchPickle(object):
    """Writes the opcodes torch.save (protocol 2) uses for a state_dict."""

    def __init__(self):
        self.out = bytearray(b'\x80\x02')

    def glob(self, mod, name):
        self.out += b'c' + mod.encode() + b'\n' + name.encode() + b'\n'

    def uni(self, s):
        b = s.encode('utf-8')
        self.out += b'X' + struct.pack('<I', len(b)) + b

    def int(self, i):
        self.out += b'J' + struct.pack('<i', i)

    def tup(self, items):
        self.out += b'('
        for i in items:
            self.int(i)
        self.out += b't'

    def new_ordered_dict(self):
        self.glob('collections', 'OrderedDict')
        self.out += b')R'

    def state_dict(self, entries, metadata=True, build_on_tensor=False):
        """entries: [(name, storage class, key, storage numel, offset, size, stride)]"""
        self.new_ordered_dict()
        for name, stype, key, snumel, offset, size, stride in entries:
            self.uni(name)
            self.glob('torch._utils', '_rebuild_tensor_v2')
            self.out += b'(('
            self.uni('storage')
            self.glob('torch', stype)
            self.uni(key)
            self.uni('cpu')
            self.int(snumel)
            self.out += b'tQ'
            self.int(offset)
            self.tup(size)
            self.tup(stride)
            self.out += b'\x89'
            self.new_ordered_dict()
            self.out += b'tR'
            if build_on_tensor:
                self.out += b'}'
                self.uni('_loader')
                self.int(1)
                self.out += b'sb'
            self.out += b's'
        if metadata:
            self.out += b'}'
            self.uni('_metadata')
            self.new_ordered_dict()
            self.uni('')
            self.out += b'}'
            self.uni('version')
            self.int(1)
            self.out += b'sss'
            self.out += b'b'
        self.out += b'.'
        return bytes(self.out)


def c_strides(shape):
    st, acc = [], 1
    for d in reversed(shape):
        st.append(acc)
        acc *= d
    return tuple(reversed(st))


def family_pt(path, family, values=None):
    """A torch-format zip of the family: the float tensors share one zero
    storage (offset 0) unless given values (own storage), the counters one
    LongStorage."""
    values = values or {}
    entries, blobs = [], collections.OrderedDict()
    big = 0
    for name, (shape, dtype) in cc.expected_tensors(family).items():
        if dtype == 'int64':
            entries.append((name, 'LongStorage', 'n', 1, 0, shape, ()))
            blobs['n'] = bytes(8)
        elif name in values:
            key = 'v%d' % len(blobs)
            blobs[key] = f32(values[name])
            entries.append((name, 'FloatStorage', key, numel(shape), 0, shape, c_strides(shape)))
        else:
            big = max(big, numel(shape))
            entries.append((name, 'FloatStorage', 'z', None, 0, shape, c_strides(shape)))
    entries = [e if e[3] is not None else e[:3] + (big,) + e[4:] for e in entries]
    blobs['z'] = memoryview(_ZERO)[:4 * big]
    prefix = 'archive'
    with zipfile.ZipFile(path, 'w', zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        z.writestr(prefix + '/data.pkl', TorchPickle().state_dict(entries))
        for key, data in blobs.items():
            with z.open('%s/data/%s' % (prefix, key), 'w', force_zip64=True) as f:
                f.write(data)
        z.writestr(prefix + '/version', '3\n')


class Blob(object):
    """A tensor of a parsed weight file; bytes() reads its data."""

    def __init__(self, path, dtype, dims, start, nbytes):
        self.path, self.dtype, self.dims, self.start, self.nbytes = \
            path, dtype, dims, start, nbytes

    def __bytes__(self):
        with open(self.path, 'rb') as f:
            f.seek(self.start)
            return f.read(self.nbytes)

    def head(self, n):
        with open(self.path, 'rb') as f:
            f.seek(self.start)
            return f.read(min(n, self.nbytes))


def parse_weight_file(path):
    """Independent reader of weights_format.md version 1 (asserts as it goes).
    Maps the file instead of reading it: allocating 200 MB is slow here."""
    tc = unittest.TestCase()
    size = os.path.getsize(path)
    with open(path, 'rb') as f:
        head = f.read(56)
        tc.assertEqual(head[:8], b'CCVPEWTS')
        (version, flags, n_meta, n_tensors, data_offset, data_size,
         header_crc, data_crc) = struct.unpack_from('<IIQQQQII', head, 8)
        tc.assertEqual(version, 1)
        tc.assertEqual(flags, 0)
        tc.assertEqual(data_offset % 64, 0)
        tc.assertGreaterEqual(data_offset, 56)
        tc.assertEqual(size, data_offset + data_size)
        header = head + f.read(data_offset - 56)
        tc.assertEqual(zlib.crc32(header[56:]) & 0xffffffff, header_crc)
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        crc = 0
        for pos in range(data_offset, size, 1 << 24):
            crc = zlib.crc32(mm[pos:min(size, pos + (1 << 24))], crc)
        tc.assertEqual(crc & 0xffffffff, data_crc)
        pos = [56]

        def take(fmt):
            v = struct.unpack_from('<' + fmt, header, pos[0])
            pos[0] += struct.calcsize('<' + fmt)
            return v

        def string():
            n, = take('I')
            s = header[pos[0]:pos[0] + n].decode('utf-8')
            pos[0] += n
            return s
        meta = collections.OrderedDict()
        for _ in range(n_meta):
            key = string()
            t, = take('I')
            if t == 1:
                v, = take('q')
            elif t == 2:
                v, = take('d')
            elif t == 3:
                v = string()
            elif t in (4, 5):
                n, = take('Q')
                v = list(take('%d%s' % (n, 'q' if t == 4 else 'd')))
            else:
                raise AssertionError('metadata type %d' % t)
            tc.assertNotIn(key, meta)
            meta[key] = (t, v)
        tensors = collections.OrderedDict()
        spans = []
        for _ in range(n_tensors):
            name = string()
            dtype, ndim = take('II')
            dims = take('%dQ' % ndim)
            offset, nbytes = take('QQ')
            tc.assertIn(dtype, (0, 1))
            tc.assertEqual(offset % 64, 0)
            tc.assertEqual(nbytes, numel(dims) * (4 if dtype == 0 else 2))
            tc.assertLessEqual(offset + nbytes, data_size)
            tc.assertNotIn(name, tensors)
            tensors[name] = Blob(path, dtype, tuple(dims), data_offset + offset, nbytes)
            spans.append((offset, nbytes))
        tc.assertLessEqual(pos[0], data_offset)
        tc.assertEqual(header[pos[0]:].strip(b'\0'), b'')
        # blobs do not overlap and the bytes between (and after) them are zero
        end = 0
        for start, nbytes in sorted(spans):
            tc.assertGreaterEqual(start, end)
            tc.assertEqual(mm[data_offset + end:data_offset + start].strip(b'\0'), b'')
            end = start + nbytes
        tc.assertEqual(mm[data_offset + end:size].strip(b'\0'), b'')
    finally:
        mm.close()
    return dict(meta=meta, tensors=tensors, data_offset=data_offset, data_size=data_size,
                header_end=pos[0])


def shrink(shape):
    """A small stand-in shape: dims after the first capped at 2 for tensors
    over 4096 values (keeps what family detection looks at)."""
    if numel(shape) <= 4096:
        return shape
    return shape[:1] + tuple(min(d, 2) for d in shape[1:])


@contextlib.contextmanager
def shrunk_families():
    """Makes the converter expect small stand-in shapes for every family, so
    that the whole command line path (read, check, write, --info) runs on
    files of a few MB instead of 230 MB."""
    orig = cc.expected_tensors

    def small(family):
        return collections.OrderedDict((n, (shrink(s), d)) for n, (s, d) in orig(family).items())
    cc.expected_tensors = small
    try:
        yield
    finally:
        cc.expected_tensors = orig


def run_main(*args):
    """The command line in this process (sees shrunk_families)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cc.main(list(args))
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def run_cli(*args):
    p = subprocess.run([sys.executable, SCRIPT] + list(args), stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, universal_newlines=True)
    return p.returncode, p.stdout, p.stderr


class TmpDirTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp(prefix='ccvpe-convert-test-')

    def tearDown(self):
        shutil.rmtree(self.tmp, ignore_errors=True)

    def path(self, name):
        return os.path.join(self.tmp, name)

    def assertCliError(self, rc, err, path, *fragments):
        self.assertEqual(rc, 2, err)
        lines = err.strip().splitlines()
        self.assertEqual(len(lines), 1, err)
        self.assertTrue(lines[0].startswith('ccvpe-convert: error: %s: ' % path), err)
        for frag in fragments:
            self.assertIn(frag, lines[0])


# ---- the expected tensor lists ----------------------------------------------

class TestTensorLists(unittest.TestCase):
    def test_generated_lists_equal_manifests(self):
        for family in FAMILIES:
            with open(os.path.join(DATA, 'manifest-%s.json' % family)) as f:
                manifest = json.load(f, object_pairs_hook=collections.OrderedDict)
            want = [(k, tuple(v['shape']), v['dtype']) for k, v in manifest.items()]
            got = [(k, s, d) for k, (s, d) in cc.expected_tensors(family).items()]
            self.assertEqual(len(got), 818)
            self.assertEqual(got, want, family)

    def test_stored_lists(self):
        for family in FAMILIES:
            stored = cc.stored_tensors(family)
            self.assertEqual(len(stored), 716)
            self.assertTrue(all(d == 'float32' for _s, d in stored.values()))
            dropped = [n for n in cc.expected_tensors(family) if n not in stored]
            self.assertEqual(sum(n.endswith('.num_batches_tracked') for n in dropped), 98)
            self.assertEqual(sorted(n for n in dropped if '._fc.' in n),
                             ['grd_efficientnet._fc.bias', 'grd_efficientnet._fc.weight',
                              'sat_efficientnet._fc.bias', 'sat_efficientnet._fc.weight'])


# ---- reading checkpoints ----------------------------------------------------

class TestReadTorch(TmpDirTest):
    def test_small_pt(self):
        sd = cc.read_checkpoint(os.path.join(DATA, 'small.pt'))
        self.assertEqual(list(sd), ['dense.weight', 'transposed', 'base', 'view', 'strided',
                                    'scalar', 'bn.num_batches_tracked'])
        t = sd['dense.weight']
        self.assertEqual((t.dtype, t.shape), ('float32', (2, 3, 4)))
        self.assertEqual(t.tolist(), [i * 0.5 for i in range(24)])
        # transposed: arange(12).reshape(3,4).t(), strides (1, 4)
        t = sd['transposed']
        self.assertEqual(t.shape, (4, 3))
        self.assertEqual(t.tolist(), [float(r + 4 * c) for r in range(4) for c in range(3)])
        # shared storage with offset 5
        self.assertEqual(sd['base'].tolist(), [100.0 + i for i in range(20)])
        self.assertEqual(sd['view'].shape, (2, 3))
        self.assertEqual(sd['view'].tolist(), [105.0 + i for i in range(6)])
        # offset 1, strides (12, 2)
        self.assertEqual(sd['strided'].tolist(),
                         [float(6 * r + c) for r in (0, 2, 4) for c in (1, 3, 5)])
        self.assertEqual((sd['scalar'].shape, sd['scalar'].tolist()), ((), [3.25]))
        n = sd['bn.num_batches_tracked']
        self.assertEqual((n.dtype, n.shape, n.tolist()), ('int64', (), [7]))

    def test_metadata_attribute_is_not_a_tensor(self):
        sd = cc.read_checkpoint(os.path.join(DATA, 'small.pt'))
        self.assertNotIn('_metadata', sd)

    def test_nested_state_dict_and_module_prefix(self):
        sd = cc.read_checkpoint(os.path.join(DATA, 'nested.pt'))
        self.assertEqual(list(sd), ['a', 'b'])
        self.assertEqual(sd['a'].tolist(), [1.0, 2.0])

    def test_float64_tensor_is_read_but_not_accepted(self):
        sd = cc.read_checkpoint(os.path.join(DATA, 'float64.pt'))
        self.assertEqual(sd['w'].dtype, 'float64')
        tensors = synthetic('oxford')
        tensors['conv1.2.bias'] = cc.Tensor('float64', (1,), data=bytes(8))
        with self.assertRaises(cc.ConvertError) as e:
            cc.check_tensors(tensors, 'oxford')
        self.assertIn('conv1.2.bias dtype float64 (expected float32)', str(e.exception))

    def test_legacy_format_refused(self):
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(os.path.join(DATA, 'legacy.pt'))
        self.assertIn('torch>=1.6', str(e.exception))

    def test_malicious_pickle_refused(self):
        cwd = os.getcwd()
        os.chdir(self.tmp)
        try:
            with self.assertRaises(cc.ConvertError) as e:
                cc.read_checkpoint(os.path.join(DATA, 'malicious.pt'))
            self.assertIn('refusing to unpickle', str(e.exception))
            self.assertIn('system', str(e.exception))
            rc, _out, err = run_cli(os.path.join(DATA, 'malicious.pt'), self.path('o.bin'))
            self.assertCliError(rc, err, os.path.join(DATA, 'malicious.pt'), 'refusing')
            self.assertFalse(os.path.exists(os.path.join(self.tmp, 'ccvpe_pwned_marker')))
            self.assertFalse(os.path.exists(self.path('o.bin')))
        finally:
            os.chdir(cwd)

    def test_other_globals_refused(self):
        for mod, name in (('builtins', 'eval'), ('torch', 'load'), ('numpy', 'array'),
                          ('collections', 'defaultdict')):
            p = self.path('g.pt')
            pk = b'\x80\x02c' + mod.encode() + b'\n' + name.encode() + b'\n)R.'
            with zipfile.ZipFile(p, 'w') as z:
                z.writestr('g/data.pkl', pk)
            with self.assertRaises(cc.ConvertError) as e:
                cc.read_checkpoint(p)
            self.assertIn('%s.%s' % (mod, name), str(e.exception))

    def test_object_state_on_tensor_refused(self):
        p = self.path('b.pt')
        pk = TorchPickle().state_dict([('w', 'FloatStorage', '0', 1, 0, (1,), (1,))],
                                      build_on_tensor=True)
        with zipfile.ZipFile(p, 'w') as z:
            z.writestr('b/data.pkl', pk)
            z.writestr('b/data/0', bytes(4))
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(p)
        self.assertIn('object state on Tensor', str(e.exception))

    def test_big_endian_refused(self):
        p = self.path('be.pt')
        with zipfile.ZipFile(os.path.join(DATA, 'small.pt')) as src, \
                zipfile.ZipFile(p, 'w') as dst:
            prefix = src.namelist()[0].split('/')[0]
            for info in src.infolist():
                dst.writestr(info, src.read(info))
            dst.writestr(prefix + '/byteorder', 'big')
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(p)
        self.assertIn('byte order', str(e.exception))

    def test_little_endian_byteorder_record_accepted(self):
        p = self.path('le.pt')
        with zipfile.ZipFile(os.path.join(DATA, 'small.pt')) as src, \
                zipfile.ZipFile(p, 'w') as dst:
            prefix = src.namelist()[0].split('/')[0]
            for info in src.infolist():
                dst.writestr(info, src.read(info))
            dst.writestr(prefix + '/byteorder', 'little')
        self.assertEqual(cc.read_checkpoint(p)['view'].tolist()[0], 105.0)

    def test_tensor_beyond_storage_refused(self):
        p = self.path('oob.pt')
        pk = TorchPickle().state_dict([('w', 'FloatStorage', '0', 4, 2, (2, 2), (2, 1))])
        with zipfile.ZipFile(p, 'w') as z:
            z.writestr('oob/data.pkl', pk)
            z.writestr('oob/data/0', bytes(16))
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(p)
        self.assertIn('exceeds its storage', str(e.exception))

    def test_storage_record_size_checked(self):
        p = self.path('short.pt')
        pk = TorchPickle().state_dict([('w', 'FloatStorage', '0', 4, 0, (4,), (1,))])
        with zipfile.ZipFile(p, 'w') as z:
            z.writestr('short/data.pkl', pk)
            z.writestr('short/data/0', bytes(12))
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(p)
        self.assertIn('holds 12 bytes, expected 16', str(e.exception))

    def test_hand_written_pickle_reads_like_torch(self):
        # the writer used for the full-size tests agrees with the fixtures
        p = self.path('hw.pt')
        pk = TorchPickle().state_dict([
            ('t', 'FloatStorage', '0', 12, 0, (4, 3), (1, 4)),
            ('v', 'FloatStorage', '0', 12, 5, (2, 3), (3, 1)),
            ('n', 'LongStorage', '1', 1, 0, (), ()),
            ('expanded', 'FloatStorage', '0', 12, 2, (3, 2), (0, 1)),
            ('permuted', 'FloatStorage', '2', 24, 0, (2, 3, 4), (1, 8, 2)),
            ('longs', 'LongStorage', '3', 6, 0, (3, 2), (1, 3))])
        with zipfile.ZipFile(p, 'w') as z:
            z.writestr('hw/data.pkl', pk)
            z.writestr('hw/data/0', f32([float(i) for i in range(12)]))
            z.writestr('hw/data/1', struct.pack('<q', -3))
            z.writestr('hw/data/2', f32([float(i) for i in range(24)]))
            z.writestr('hw/data/3', struct.pack('<6q', *range(6)))
        sd = cc.read_checkpoint(p)
        self.assertEqual(sd['t'].tolist(), [float(r + 4 * c) for r in range(4) for c in range(3)])
        self.assertEqual(sd['v'].tolist(), [5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
        self.assertEqual(sd['n'].tolist(), [-3])
        self.assertEqual(sd['expanded'].tolist(), [2.0, 3.0] * 3)
        self.assertEqual(sd['permuted'].tolist(), [float(i + 8 * j + 2 * k) for i in range(2)
                                                   for j in range(3) for k in range(4)])
        self.assertEqual(sd['longs'].tolist(), [0, 3, 1, 4, 2, 5])

    def test_not_a_checkpoint(self):
        p = self.path('junk.pt')
        with open(p, 'wb') as f:
            f.write(b'hello world')
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(p)
        self.assertIn('not a zip', str(e.exception))
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(self.path('does-not-exist.pt'))
        self.assertIn('cannot read', str(e.exception))


class TestReadNpz(TmpDirTest):
    def test_small_npz_from_numpy(self):
        sd = cc.read_checkpoint(os.path.join(DATA, 'small.npz'))
        self.assertEqual(sorted(sd), ['n', 'w'])
        self.assertEqual((sd['w'].dtype, sd['w'].shape), ('float32', (2, 3)))
        self.assertEqual(sd['w'].tolist(), [0.0, 0.25, 0.5, 0.75, 1.0, 1.25])
        self.assertEqual((sd['n'].dtype, sd['n'].shape, sd['n'].tolist()), ('int64', (), [5]))

    def test_fortran_order_refused(self):
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(os.path.join(DATA, 'fortran.npz'))
        self.assertIn('Fortran', str(e.exception))

    def test_other_dtypes_refused(self):
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(os.path.join(DATA, 'float64.npz'))
        self.assertIn("'<f8'", str(e.exception))
        p = self.path('be.npz')
        write_npz(p, [('w', '>f4', (2,), bytes(8))])
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(p)
        self.assertIn('big-endian', str(e.exception))

    def test_written_npz_stored_and_deflated(self):
        for compress in (False, True):
            p = self.path('w.npz')
            write_npz(p, [('a.b', '<f4', (3,), f32([1.0, -2.0, 3.5])),
                          ('c', '<i8', (), struct.pack('<q', 9))], compress)
            sd = cc.read_checkpoint(p)
            self.assertEqual(sd['a.b'].tolist(), [1.0, -2.0, 3.5])
            self.assertEqual(sd['c'].tolist(), [9])

    def test_npz_size_mismatch_refused(self):
        p = self.path('short.npz')
        with zipfile.ZipFile(p, 'w') as z:
            z.writestr('w.npy', npy_bytes('<f4', (4,), bytes(12)))
        with self.assertRaises(cc.ConvertError) as e:
            cc.read_checkpoint(p)
        self.assertIn('w.npy', str(e.exception))


# ---- family detection and tensor checks -------------------------------------

class TestFamilies(unittest.TestCase):
    def test_detection(self):
        for family in FAMILIES:
            got, evidence = cc.detect_family(synthetic(family))
            self.assertEqual(got, family, evidence)

    def test_detection_inconclusive(self):
        t = synthetic('vigor')
        del t['grd_feature_to_descriptor1.0.weight']
        self.assertIsNone(cc.detect_family(t)[0])
        t = synthetic('vigor')
        t['grd_feature_to_descriptor1.2.weight'] = cc.Tensor('float32', (1, 8, 1, 1),
                                                             data=bytes(32))
        self.assertIsNone(cc.detect_family(t)[0])

    def test_full_set_accepted(self):
        for family in FAMILIES:
            names = cc.check_tensors(synthetic(family), family)
            self.assertEqual(names, list(cc.stored_tensors(family)))
            # the dropped tensors may be absent
            self.assertEqual(cc.check_tensors(synthetic(family, drop_optional=True), family),
                             names)

    def test_missing_extra_misshaped_named(self):
        t = synthetic('kitti')
        del t['conv3.0.bias']
        del t['sat_efficientnet._blocks.7._bn1.running_var']
        t['something.extra'] = cc.Tensor('float32', (2,), data=bytes(8))
        t['deconv2.weight'] = cc.Tensor('float32', (81, 40, 2, 2), data=bytes(4 * 81 * 160))
        with self.assertRaises(cc.ConvertError) as e:
            cc.check_tensors(t, 'kitti')
        msg = str(e.exception)
        self.assertIn('missing 2: sat_efficientnet._blocks.7._bn1.running_var, conv3.0.bias',
                      msg)
        self.assertIn('unexpected 1: something.extra', msg)
        self.assertIn('deconv2.weight [81,40,2,2] (expected [129,32,2,2])', msg)

    def test_misshaped_dropped_tensor_refused(self):
        t = synthetic('vigor')
        t['grd_efficientnet._fc.weight'] = cc.Tensor('float32', (10, 1280),
                                                     data=bytes(4 * 12800))
        with self.assertRaises(cc.ConvertError) as e:
            cc.check_tensors(t, 'vigor')
        self.assertIn('grd_efficientnet._fc.weight [10,1280]', str(e.exception))

    def test_dropped_counters_any_dtype(self):
        t = synthetic('kitti')
        n = 'sat_efficientnet._bn0.num_batches_tracked'
        t[n] = cc.Tensor('float32', (), data=bytes(4))
        self.assertEqual(len(cc.check_tensors(t, 'kitti')), 716)
        t[n] = cc.Tensor('float32', (1,), data=bytes(4))
        with self.assertRaises(cc.ConvertError) as e:
            cc.check_tensors(t, 'kitti')
        self.assertIn(n + ' [1] (expected [])', str(e.exception))

    def test_metadata_numbers(self):
        md = {k: v for k, _t, v in cc.family_metadata('kitti', 'zero', 'x.pt')}
        self.assertEqual(md['roll_steps'], [128, 64, 32, 16, 8, 8])
        self.assertEqual(md['orientation_channel_sign'], -1)
        self.assertEqual(md['metres_per_pixel'],
                         156543.03392 * math.cos(math.radians(49.015)) / 2 ** 18 / 2)
        self.assertAlmostEqual(md['metres_per_pixel'], 0.1958, places=4)
        md = {k: v for k, _t, v in cc.family_metadata('oxford', 'zero', 'x.pt')}
        self.assertEqual((md['ground_height'], md['ground_width']), (154, 231))
        self.assertEqual(md['matching_window'], 'centre')
        self.assertEqual(md['metres_per_pixel'], 0.092404 * 800 / 512)
        md = {k: v for k, _t, v in cc.family_metadata('vigor', 'circular', 'x.pt')}
        self.assertEqual(md['metres_per_pixel'], 0.113248 * 640 / 512)
        self.assertEqual(md['angle_convention'], 'ccw_pano_centre')
        self.assertEqual(list(md), list(cc.REQUIRED_METADATA))


# ---- values -----------------------------------------------------------------

class TestValues(TmpDirTest):
    def test_float16_rounding(self):
        vals = [0.0, -0.0, 1.0, -2.5, 1 / 3, 65504.0, 65519.0, -65519.0, 6.1e-5, 5.96e-8,
                2.98e-8, 1e-10, 1 + 2 ** -11, 1 + 3 * 2 ** -11, 3.14159265]
        le = f32(vals)
        got = cc.to_float16(le, 't')
        want = struct.pack('<%de' % len(vals), *struct.unpack('<%df' % len(vals), le))
        self.assertEqual(got, want)
        h = struct.unpack('<%dH' % len(vals), got)
        self.assertEqual(h[0], 0x0000)
        self.assertEqual(h[1], 0x8000)
        self.assertEqual(h[2], 0x3c00)
        self.assertEqual(h[5], 0x7bff)
        self.assertEqual(h[6], 0x7bff)        # 65519 rounds down to the largest f16
        self.assertEqual(h[12], 0x3c00)       # tie -> even
        self.assertEqual(h[13], 0x3c02)       # tie -> even (up)
        self.assertEqual(h[9], 0x0001)        # smallest subnormal

    def test_float16_range_error(self):
        with self.assertRaises(cc.ConvertError) as e:
            cc.to_float16(f32([1.0, 70000.0]), 'deconv1.bias')
        self.assertIn('deconv1.bias', str(e.exception))
        self.assertIn('index 1', str(e.exception))
        with self.assertRaises(cc.ConvertError):
            cc.to_float16(f32([-65520.0]), 'x')

    def test_nonfinite_detection(self):
        self.assertEqual(cc.find_nonfinite(f32([1.0, -3e38, 3.4e38, 0.0])), -1)
        self.assertEqual(cc.find_nonfinite(f32([1.0, 2.0, float('nan')])), 2)
        self.assertEqual(cc.find_nonfinite(f32([float('-inf'), 1.0])), 0)

    def test_f16_file_values(self):
        out = self.path('h.bin')
        vals = [1 / 3, -2.0, 1 + 2 ** -11, 1000.1]
        md = cc.family_metadata('vigor', 'circular', 's')
        cc.write_weight_file(out, md, [('a', cc.Tensor('float32', (2, 2), data=f32(vals))),
                                       ('b', cc.Tensor('float32', (3,), data=f32([1, 2, 3])))],
                             cc.DT_F16)
        parsed = parse_weight_file(out)
        a = parsed['tensors']['a']
        self.assertEqual((a.dtype, a.dims), (1, (2, 2)))
        self.assertEqual(bytes(a), struct.pack('<4e', *struct.unpack('<4f', f32(vals))))
        self.assertEqual(struct.unpack('<3e', bytes(parsed['tensors']['b'])), (1.0, 2.0, 3.0))


# ---- writing ----------------------------------------------------------------

class TestWrite(TmpDirTest):
    def test_layout_small(self):
        out = self.path('s.bin')
        md = cc.family_metadata('oxford', 'zero', 'src.pt')
        ts = [('x', cc.Tensor('float32', (3,), data=f32([1, 2, 3]))),
              ('y.weight', cc.Tensor('float32', (2, 1, 1, 5), data=f32(range(10)))),
              ('z', cc.Tensor('float32', (17,), data=f32([0.5] * 17)))]
        size = cc.write_weight_file(out, md, ts)
        self.assertEqual(size, os.path.getsize(out))
        p = parse_weight_file(out)
        self.assertEqual(list(p['tensors']), ['x', 'y.weight', 'z'])
        y = p['tensors']['y.weight']
        self.assertEqual((y.dtype, y.dims), (0, (2, 1, 1, 5)))
        self.assertEqual(bytes(y), f32(range(10)))
        self.assertEqual(bytes(p['tensors']['z']), f32([0.5] * 17))
        self.assertEqual([t.start - p['data_offset'] for t in p['tensors'].values()],
                         [0, 64, 128])
        with open(out, 'rb') as f:
            raw = f.read()
        off = p['data_offset']
        # blob offsets 0, 64, 128; padding between them zero; no trailing padding
        self.assertEqual(raw[off + 12:off + 64], bytes(52))
        self.assertEqual(raw[off + 64 + 40:off + 128], bytes(24))
        self.assertEqual(p['data_size'], 128 + 68)
        self.assertEqual(p['meta']['family'], (3, 'oxford'))
        self.assertEqual(p['meta']['source'], (3, 'src.pt'))
        self.assertFalse(os.path.exists(out + '.tmp'))


# ---- whole families, with stand-in shapes (fast) -----------------------------

MARKERS = {
    'vigor': {'conv1.2.bias': [0.25], 'grd_feature_to_descriptor6.2.bias': [-1.5]},
    'kitti': {'conv1_ori.2.bias': [1.0, -1.0], 'sat_efficientnet._bn1.bias': None},
    'oxford': {'deconv1.bias': [float(i) / 3 for i in range(16)]},
}


def markers(family):
    out = {}
    for name, v in MARKERS[family].items():
        if v is None:
            shape = cc.expected_tensors(family)[name][0]
            v = [float(i % 7) - 3 for i in range(numel(shape))]
        out[name] = v
    return out


class FamilyFileTest(TmpDirTest):
    def check_file(self, out, family, padding, source, values, f16=False):
        p = parse_weight_file(out)
        want = cc.stored_tensors(family)
        self.assertEqual([(n, d.dims) for n, d in p['tensors'].items()],
                         [(n, s) for n, (s, _d) in want.items()])
        self.assertTrue(all(d.dtype == (1 if f16 else 0) for d in p['tensors'].values()))
        meta = p['meta']
        self.assertEqual(list(meta), list(cc.REQUIRED_METADATA))
        for key, (t, v) in meta.items():
            self.assertEqual(t, cc.REQUIRED_METADATA[key], key)
        self.assertEqual(meta['family'][1], family)
        self.assertEqual(meta['ground_padding'][1], padding)
        self.assertEqual(meta['source'][1], source)
        self.assertEqual(meta['converter'][1], 'ccvpe-convert 1')
        self.assertEqual(meta['normalize_mean'][1], [0.485, 0.456, 0.406])
        self.assertEqual(meta['normalize_std'][1], [0.229, 0.224, 0.225])
        f = cc.FAMILIES[family]
        self.assertEqual([meta['ground_height'][1], meta['ground_width'][1]],
                         list(f['ground_size']))
        self.assertEqual(meta['aerial_size'][1], 512)
        self.assertEqual(meta['ground_feature_size'][1], list(f['feature_size']))
        self.assertEqual(meta['descriptor_channels'][1], list(f['descriptor_channels']))
        self.assertEqual(meta['roll_steps'][1], list(f['roll_steps']))
        self.assertEqual(meta['aerial_descriptor_length'][1], f['D'])
        self.assertEqual(meta['orientations'][1], f['R'])
        self.assertEqual(meta['metres_per_pixel'][1], f['metres_per_pixel'])
        for name, v in values.items():
            want_bytes = f32(v)
            if f16:
                want_bytes = struct.pack('<%de' % len(v), *struct.unpack('<%df' % len(v),
                                                                           want_bytes))
            self.assertEqual(bytes(p['tensors'][name]), want_bytes, name)
        self.assertEqual(p['tensors']['conv6.0.weight'].head(32), bytes(32))
        return p


class TestFamiliesCli(FamilyFileTest):
    """The command line on whole (stand-in size) families, in this process."""

    def setUp(self):
        FamilyFileTest.setUp(self)
        self._shrunk = shrunk_families()
        self._shrunk.__enter__()

    def tearDown(self):
        self._shrunk.__exit__(None, None, None)
        FamilyFileTest.tearDown(self)

    def test_npz_each_family(self):
        for family in FAMILIES:
            src = self.path('%s.npz' % family)
            family_npz(src, family, markers(family))
            out = self.path('%s.ccvpe' % family)
            rc, stdout, err = run_main(src, out)
            self.assertEqual(rc, 0, err)
            self.assertIn('%s model, 716 tensors' % family, stdout)
            self.check_file(out, family, 'circular' if family == 'vigor' else 'zero',
                            '%s.npz' % family, markers(family))
            self.assertEqual(sorted(os.listdir(self.tmp)),
                             sorted(['%s.npz' % family, '%s.ccvpe' % family]))
            os.remove(src)
            os.remove(out)

    def test_pt_each_family(self):
        for family in FAMILIES:
            src = self.path('%s.pt' % family)
            family_pt(src, family, markers(family))
            out = self.path('%s.ccvpe' % family)
            rc, _stdout, err = run_main(src, out, '--variant', family)
            self.assertEqual(rc, 0, err)
            self.check_file(out, family, 'circular' if family == 'vigor' else 'zero',
                            '%s.pt' % family, markers(family))
            os.remove(src)
            os.remove(out)

    def test_padding_options(self):
        src = self.path('v.pt')
        family_pt(src, 'vigor', markers('vigor'))
        out = self.path('v.ccvpe')
        self.assertEqual(run_main(src, out, '--no-circular')[0], 0)
        self.check_file(out, 'vigor', 'zero', 'v.pt', markers('vigor'))
        self.assertEqual(run_main(src, out, '--circular')[0], 0)
        self.check_file(out, 'vigor', 'circular', 'v.pt', markers('vigor'))
        src = self.path('k.npz')
        family_npz(src, 'kitti')
        rc, _o, err = run_main(src, out, '--circular')
        self.assertCliError(rc, err, src, '--circular is only valid for the vigor')
        self.assertEqual(run_main(src, out, '--no-circular')[0], 0)
        self.check_file(out, 'kitti', 'zero', 'k.npz', {})

    def test_f16_file(self):
        src = self.path('o.pt')
        family_pt(src, 'oxford', markers('oxford'))
        out = self.path('o16.ccvpe')
        rc, stdout, err = run_main(src, out, '--dtype', 'f16')
        self.assertEqual(rc, 0, err)
        self.assertIn('float16', stdout)
        self.check_file(out, 'oxford', 'zero', 'o.pt', markers('oxford'), f16=True)
        rc, info, err = run_main('--info', out)
        self.assertEqual(rc, 0, err)
        self.assertIn('tensors: 716 (float16 716)', info)
        family_pt(src, 'oxford', {'deconv1.bias': [1e5] * 16})
        rc, _o, err = run_main(src, out, '--dtype', 'f16')
        self.assertCliError(rc, err, src, 'tensor deconv1.bias', 'float16 range')
        self.assertEqual(sorted(os.listdir(self.tmp)), ['o.pt', 'o16.ccvpe'])

    def test_nan_rejected_and_nothing_left(self):
        for bad, what in ((float('nan'), 'NaN'), (float('inf'), 'inf')):
            src = self.path('nan.npz')
            out = self.path('nan.ccvpe')
            family_npz(src, 'oxford', {'conv1_ori.2.bias': [0.0, bad]})
            rc, _o, err = run_main(src, out)
            self.assertCliError(rc, err, src, 'conv1_ori.2.bias', what, 'index 1')
            self.assertEqual(os.listdir(self.tmp), ['nan.npz'])

    def test_failed_write_keeps_existing_out(self):
        out = self.path('keep.bin')
        with open(out, 'wb') as f:
            f.write(b'old')
        t = synthetic('vigor', {'grd_efficientnet._bn0.bias': [float('nan')] * 32})
        with self.assertRaises(cc.ConvertError):
            cc.convert_tensors(t, out)
        with open(out, 'rb') as f:
            self.assertEqual(f.read(), b'old')
        self.assertEqual(os.listdir(self.tmp), ['keep.bin'])

    def test_unwritable_out(self):
        src = self.path('v.npz')
        family_npz(src, 'vigor')
        out = os.path.join(self.tmp, 'no-such-dir', 'v.ccvpe')
        rc, _o, err = run_main(src, out)
        self.assertCliError(rc, err, out, 'cannot write')
        rc, _o, err = run_main(src, self.tmp)
        self.assertCliError(rc, err, self.tmp, 'is a directory')

    def test_cli_errors(self):
        src = self.path('v.npz')
        family_npz(src, 'vigor', rename={'conv2.2.bias': 'conv2.2.biass'})
        out = self.path('v.ccvpe')
        rc, _o, err = run_main(src, out)
        self.assertCliError(rc, err, src, 'missing 1: conv2.2.bias',
                            'unexpected 1: conv2.2.biass')
        family_npz(src, 'vigor')
        rc, _o, err = run_main(src, out, '--variant', 'oxford')
        self.assertCliError(rc, err, src, '--variant oxford', 'vigor model')
        small = os.path.join(DATA, 'small.npz')
        rc, _o, err = run_main(small, out)
        self.assertCliError(rc, err, small, 'cannot tell the model family')
        rc, _o, err = run_main(small, out, '--variant', 'kitti')
        self.assertCliError(rc, err, small, 'missing 716', 'unexpected 2')
        legacy = os.path.join(DATA, 'legacy.pt')
        rc, _o, err = run_main(legacy, out)
        self.assertCliError(rc, err, legacy, 'torch>=1.6')
        rc, _o, err = run_main(src, out, '--circular', '--no-circular')
        self.assertEqual(rc, 2)
        rc, _o, err = run_main(src)
        self.assertEqual(rc, 2)
        rc, _o, err = run_main('--info', out, src)
        self.assertEqual(rc, 2)
        self.assertEqual(sorted(os.listdir(self.tmp)), ['v.npz'])

    def make(self):
        out = self.path('i.ccvpe')
        cc.convert_tensors(synthetic('kitti', markers('kitti')), out, source='k.pt')
        return out

    def test_info_output(self):
        out = self.make()
        rc, info, err = run_main('--info', out)
        self.assertEqual(rc, 0, err)
        values = sum(numel(s) for s, _d in cc.stored_tensors('kitti').values())
        for frag in ('format version 1', 'header_crc32 0x', 'data_crc32 0x',
                     'metadata (18):', 'family                   = kitti',
                     'roll_steps               = [128, 64, 32, 16, 8, 8]',
                     'orientation_channel_sign = -1',
                     'metres_per_pixel', '2^18', 'source                   = k.pt',
                     'tensors: 716 (float32 716), %d values, %d bytes' % (values, 4 * values),
                     'matches the kitti model'):
            self.assertIn(frag, info)
        rc, listing, err = run_main('--info', out, '--list')
        self.assertEqual(rc, 0, err)
        self.assertIn('conv1_ori.2.bias float32 [2] @', listing)
        self.assertEqual(len(listing.splitlines()), len(info.splitlines()) + 716)

    def test_info_detects_damage(self):
        out = self.make()
        size = os.path.getsize(out)

        def flip(pos):
            with open(out, 'r+b') as f:
                f.seek(pos)
                b = f.read(1)
                f.seek(pos)
                f.write(bytes([b[0] ^ 1]))
        flip(size - 3)
        rc, _o, err = run_main('--info', out)
        self.assertCliError(rc, err, out, 'data CRC mismatch')
        flip(size - 3)
        flip(70)
        rc, _o, err = run_main('--info', out)
        self.assertCliError(rc, err, out, 'header CRC mismatch')
        flip(70)
        self.assertEqual(run_main('--info', out)[0], 0)
        with open(out, 'r+b') as f:
            f.seek(8)
            f.write(struct.pack('<I', 2))
        rc, _o, err = run_main('--info', out)
        self.assertCliError(rc, err, out, 'version 2')
        with open(out, 'r+b') as f:
            f.seek(8)
            f.write(struct.pack('<I', 1))
            f.truncate(size - 1)
        rc, _o, err = run_main('--info', out)
        self.assertCliError(rc, err, out, 'data_offset + data_size')
        rc, _o, err = run_main('--info', os.path.join(DATA, 'small.pt'))
        self.assertCliError(rc, err, os.path.join(DATA, 'small.pt'), 'bad magic')

    def test_info_checks_tensor_set(self):
        out = self.path('x.ccvpe')
        md = cc.family_metadata('vigor', 'circular', 's')
        cc.write_weight_file(out, md, [('x', cc.Tensor('float32', (3,), data=f32([1, 2, 3])))])
        rc, _o, err = run_main('--info', out)
        self.assertCliError(rc, err, out, 'missing 716', 'unexpected 1: x')


# ---- full size, through the real command line (slower) ----------------------

class TestFullSize(FamilyFileTest):
    def test_npz_vigor(self):
        src = self.path('vigor.npz')
        family_npz(src, 'vigor', markers('vigor'))
        out = self.path('vigor.ccvpe')
        rc, stdout, err = run_cli(src, out)
        self.assertEqual(rc, 0, err)
        self.assertIn('vigor model, 716 tensors, float32, ground_padding circular', stdout)
        self.check_file(out, 'vigor', 'circular', 'vigor.npz', markers('vigor'))
        rc, info, err = run_cli('--info', out)
        self.assertEqual(rc, 0, err)
        self.assertIn('tensors: 716 (float32 716), 54918835 values, 219675340 bytes', info)
        self.assertIn('matches the vigor model', info)

    def test_pt_kitti(self):
        src = self.path('kitti.pt')
        family_pt(src, 'kitti', markers('kitti'))
        out = self.path('kitti.ccvpe')
        rc, _stdout, err = run_cli(src, out, '--variant', 'kitti')
        self.assertEqual(rc, 0, err)
        self.check_file(out, 'kitti', 'zero', 'kitti.pt', markers('kitti'))
        rc, _o, err = run_cli(src, out, '--circular')
        self.assertCliError(rc, err, src, '--circular')


if __name__ == '__main__':
    unittest.main()
