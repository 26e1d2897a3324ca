# Cross build for 64-bit ARM Linux with Debian's g++-aarch64-linux-gnu, run
# under qemu-user (tools/test-aarch64.sh):
#   cmake -S . -B build-aarch64 -G Ninja -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake \
#         -DCCVPE_WITH_OPENCV=OFF
# Libraries come from Debian's multiarch arm64 packages (zlib1g-dev:arm64 in
# /usr/lib/aarch64-linux-gnu); header-only packages (nlohmann-json, Catch2)
# and the host's programs (python3) are shared with the native build.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
# ctest and the build's own tools run the ARM binaries through this. Two
# arm64 C libraries sit side by side: the cross toolchain's
# (/usr/aarch64-linux-gnu/lib, whose ld.so -L selects) and the multiarch
# libc6:arm64 that zlib1g:arm64 pulls in (/lib/aarch64-linux-gnu, on ld.so's
# default path). Mixing that libc with the other ld.so hangs the first
# pthread_create (GLIBC_PRIVATE differs between the two builds), so the
# toolchain's libraries come first.
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L /usr/aarch64-linux-gnu -E LD_LIBRARY_PATH=/usr/aarch64-linux-gnu/lib)
# Never the host's x86-64 libraries.
set(CMAKE_IGNORE_PATH /usr/lib/x86_64-linux-gnu /lib/x86_64-linux-gnu)
