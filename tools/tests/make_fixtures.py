#!/usr/bin/env python3
"""Regenerate the small checkpoint fixtures in tools/tests/data/.

Needs torch and numpy (Debian: apt-get install python3-torch python3-numpy,
then run with /usr/bin/python3):

    /usr/bin/python3 tools/tests/make_fixtures.py

The committed files were made with Debian's torch 1.13.1 and numpy 1.24.
Each is a few hundred bytes to a few KB.  test_convert.py checks the values
written here, so keep the two in step.

  small.pt      OrderedDict state_dict with _metadata, as Module.state_dict()
                gives it: 'dense.weight' arange(24)*0.5 [2,3,4];
                'transposed' arange(12).reshape(3,4).t() (strides 1,4);
                'base' arange(20)+100 and 'view' = base[5:11].view(2,3)
                (same storage, offset 5); 'strided' arange(30).reshape(5,6)
                [::2, 1::2] (offset 1, strides 12,2); 'scalar' 3.25 (0-d);
                'bn.num_batches_tracked' int64 7.
  nested.pt     {'epoch': 3, 'state_dict': {'module.a': [1,2], 'module.b': [3]}}
  float64.pt    {'w': float64 [2]}
  legacy.pt     small state_dict saved with _use_new_zipfile_serialization=False
  malicious.pt  a torch-layout zip whose data.pkl calls os.system (must be
                refused without running anything; built with pickle alone)
  small.npz     numpy.savez: 'w' float32 [2,3] arange/4, 'n' int64 scalar 5
  fortran.npz   numpy.savez: 'w' float32 Fortran-order [2,3]
  float64.npz   numpy.savez: 'w' float64 [3]
"""
import collections
import os
import pickle
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, 'data')


class _Evil(object):
    def __reduce__(self):
        return (os.system, ('echo ccvpe-convert-fixture-was-executed > ccvpe_pwned_marker',))


def make_malicious(path):
    # the same archive layout torch.save writes, with a hostile data.pkl
    payload = pickle.dumps(collections.OrderedDict([('w', _Evil())]), protocol=2)
    with zipfile.ZipFile(path, 'w', zipfile.ZIP_STORED) as z:
        z.writestr('malicious/data.pkl', payload)
        z.writestr('malicious/version', '3\n')


def main():
    import numpy as np
    import torch
    os.makedirs(DATA, exist_ok=True)

    sd = collections.OrderedDict()
    sd['dense.weight'] = torch.arange(24, dtype=torch.float32).reshape(2, 3, 4) * 0.5
    sd['transposed'] = torch.arange(12, dtype=torch.float32).reshape(3, 4).t()
    base = torch.arange(20, dtype=torch.float32) + 100
    sd['base'] = base
    sd['view'] = base[5:11].view(2, 3)
    sd['strided'] = torch.arange(30, dtype=torch.float32).reshape(5, 6)[::2, 1::2]
    sd['scalar'] = torch.tensor(3.25)
    sd['bn.num_batches_tracked'] = torch.tensor(7, dtype=torch.int64)
    assert not sd['transposed'].is_contiguous()
    assert sd['view'].storage_offset() == 5
    assert sd['strided'].stride() == (12, 2) and sd['strided'].storage_offset() == 1
    sd._metadata = collections.OrderedDict([('', {'version': 1}), ('dense', {'version': 1}),
                                            ('bn', {'version': 2})])
    torch.save(sd, os.path.join(DATA, 'small.pt'))

    nested = {'epoch': 3, 'state_dict': collections.OrderedDict(
        [('module.a', torch.tensor([1.0, 2.0])), ('module.b', torch.tensor([3.0]))])}
    torch.save(nested, os.path.join(DATA, 'nested.pt'))

    torch.save(collections.OrderedDict([('w', torch.tensor([1.0, 2.0], dtype=torch.float64))]),
               os.path.join(DATA, 'float64.pt'))

    torch.save(collections.OrderedDict([('w', torch.tensor([1.0, 2.0]))]),
               os.path.join(DATA, 'legacy.pt'), _use_new_zipfile_serialization=False)

    make_malicious(os.path.join(DATA, 'malicious.pt'))

    np.savez(os.path.join(DATA, 'small.npz'),
             w=(np.arange(6, dtype=np.float32) / 4).reshape(2, 3),
             n=np.array(5, dtype=np.int64))
    np.savez(os.path.join(DATA, 'fortran.npz'),
             w=np.asfortranarray(np.arange(6, dtype=np.float32).reshape(2, 3)))
    np.savez(os.path.join(DATA, 'float64.npz'), w=np.arange(3, dtype=np.float64))

    for name in sorted(os.listdir(DATA)):
        print('%-14s %6d bytes' % (name, os.path.getsize(os.path.join(DATA, name))))


if __name__ == '__main__':
    main()
