"""pip install --no-build-isolation ./python: builds the module ccvpe with CMake
(the repository's CMakeLists.txt, CCVPE_PYTHON=ON, as pybind11's cmake_example
does) and installs it with its stub ccvpe.pyi. Offline, with what Debian gives:
python3-dev python3-numpy python3-setuptools python3-wheel pybind11-dev and the
library's own packages (tools/setup.sh).

Environment: CMAKE_ARGS (extra -D options, e.g. -DCCVPE_NATIVE=ON),
CMAKE_BUILD_PARALLEL_LEVEL (build jobs; default: every CPU).
"""
import os
import subprocess
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)  # the repository: pip builds in place (pip >= 21.3)


class CMakeExtension(Extension):
    def __init__(self, name):
        super().__init__(name, sources=[])


class CMakeBuild(build_ext):
    def build_extension(self, ext):
        out = os.path.dirname(os.path.abspath(self.get_ext_fullpath(ext.name)))
        build = os.path.abspath(self.build_temp)
        os.makedirs(build, exist_ok=True)
        configure = ['cmake', '-S', ROOT, '-B', build, '-DCMAKE_BUILD_TYPE=Release', '-DCCVPE_PYTHON=ON',
                     '-DCCVPE_BUILD_TESTS=OFF', '-DCCVPE_BUILD_CLI=OFF', '-DPython3_EXECUTABLE=' + sys.executable,
                     '-DCCVPE_PYTHON_OUTPUT_DIR=' + out]
        configure += os.environ.get('CMAKE_ARGS', '').split()
        subprocess.run(configure, check=True)
        build_cmd = ['cmake', '--build', build, '--target', 'ccvpe_python']
        if 'CMAKE_BUILD_PARALLEL_LEVEL' not in os.environ:
            build_cmd += ['-j', str(os.cpu_count() or 1)]
        subprocess.run(build_cmd, check=True)


setup(
    name='ccvpe',
    version='0.1.0',
    description='CCVPE cross-view pose estimation (C++ inference) for Python: numpy in and out',
    python_requires='>=3.8',
    install_requires=['numpy'],
    ext_modules=[CMakeExtension('ccvpe')],
    cmdclass={'build_ext': CMakeBuild},
    zip_safe=False,
)
