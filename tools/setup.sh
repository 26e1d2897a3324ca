#!/usr/bin/env bash
# Sets up a Debian machine for ccvpe-cpp and builds it: installs the Debian
# packages it needs (when missing), configures and builds in ./build, and
# makes the seeded sample model build/models/vigor-s1.ccvpe (random weights
# for checking the pipeline, see README.md).
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(cmake g++ ninja-build pkg-config python3 zlib1g-dev libeigen3-dev libopencv-dev
          libgeographiclib-dev catch2 nlohmann-json3-dev libcli11-dev libgdal-dev libproj-dev gdal-bin
          # the Python module (CCVPE_PYTHON) and its tests; pip, setuptools, wheel, venv: pip install ./python
          pybind11-dev python3-dev python3-numpy python3-pytest python3-pil
          python3-pip python3-setuptools python3-wheel python3-venv)
tools/install-packages.sh "${packages[@]}"

# Debian's python3 (the one the packages above serve) builds and tests the module.
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DCCVPE_PYTHON=ON -DPython3_EXECUTABLE=/usr/bin/python3 \
  ${CCVPE_CMAKE_ARGS:-}
cmake --build build -j"$(nproc)"
cmake --build build --target sample-model
