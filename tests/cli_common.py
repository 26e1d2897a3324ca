"""What the CLI test scripts share: their arguments, the golden sample's
paths and a runner.

    <script> CCVPE_BINARY MODELS_DIR DATA_DIR
"""
import os
import subprocess
import sys

CCVPE, MODELS, DATA = sys.argv[1:4]
GOLDEN = os.path.join(DATA, 'golden', 'vigor-pano')
GROUND = os.path.join(GOLDEN, 'ground.png')
AERIAL = os.path.join(GOLDEN, 'aerial.png')
VIGOR = os.path.join(MODELS, 'vigor-s1.ccvpe')
KITTI = os.path.join(MODELS, 'kitti-s1.ccvpe')


def run(*args, **kw):
    """ccvpe ARGS... -> (exit code, stdout, stderr); kw go to subprocess.run."""
    p = subprocess.run([CCVPE, *args], capture_output=True, text=True, **kw)
    return p.returncode, p.stdout, p.stderr
