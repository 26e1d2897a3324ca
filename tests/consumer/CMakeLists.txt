# A program that links the installed ccvpe package with plain flags (no -m
# ISA option of its own): tests/install_test.cmake builds and runs it.
cmake_minimum_required(VERSION 3.16)
project(ccvpe_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(ccvpe REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE ccvpe::ccvpe)
