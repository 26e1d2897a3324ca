cmake_minimum_required(VERSION 3.16)
project(ccvpe VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CCVPE_BUILD_TESTS "Build the test suite" ON)
option(CCVPE_BUILD_CLI "Build the ccvpe command-line tool" ON)
# Off: only the base, runtime, format, image (without image files) and model
# layers, their tests and ccvpe-golden-case (network inputs from .npy); no
# OpenCV, GeographicLib, GDAL, Eigen or CLI. The ARM64 cross build
# (cmake/aarch64-linux-gnu.cmake, tools/test-aarch64.sh) uses it.
option(CCVPE_WITH_OPENCV "Build image I/O, geodesy, applications, maps and the CLI (OpenCV, GeographicLib, GDAL)" ON)
option(CCVPE_PYTHON "Build the Python module ccvpe (python/, pybind11) and its tests" OFF)
if(NOT CCVPE_WITH_OPENCV)
  set(CCVPE_BUILD_CLI OFF)
  if(CCVPE_PYTHON)
    message(FATAL_ERROR "CCVPE_PYTHON needs CCVPE_WITH_OPENCV=ON")
  endif()
endif()
# Off: one binary for every CPU of the architecture, the kernels picked at run
# time (include/ccvpe/isa.hpp). On: the rest of the code is also compiled for
# this machine's CPU; the installed interface carries no ISA flag either way.
option(CCVPE_NATIVE "Also compile the non-kernel code for this machine's CPU (-march=native)" OFF)
# On: tools/layer_bench, each layer shape of the three families on this
# project's kernels and on oneDNN's (docs/layer-bench.md); needs oneDNN
# (Debian: libdnnl-dev). Nothing else uses oneDNN.
option(CCVPE_BENCH_ONEDNN "Build tools/layer_bench against oneDNN" OFF)
set(CCVPE_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined or thread")
option(CCVPE_FUZZ "Build the libFuzzer targets in fuzz/ (clang++ only; implies CCVPE_SANITIZE=address,undefined)" OFF)
if(CCVPE_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "CCVPE_FUZZ needs clang++ (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  if(NOT CCVPE_SANITIZE)
    set(CCVPE_SANITIZE address,undefined)
  endif()
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(CCVPE_PYTHON)
  # The static libraries go into the module, a shared object: every target
  # (whichever libraries the library is split into) compiled with -fPIC.
  set(CMAKE_POSITION_INDEPENDENT_CODE ON)
endif()

if(CCVPE_SANITIZE)
  # Every finding fails: UBSan would otherwise report and carry on. Set before
  # any target, so every target (kernels included) is instrumented.
  add_compile_options(-fsanitize=${CCVPE_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${CCVPE_SANITIZE})
endif()

find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(ZLIB REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
if(CCVPE_WITH_OPENCV)
  find_package(Eigen3 3.4 REQUIRED NO_MODULE)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
  # GeographicLib::GeographicLib (Debian ships a find module only).
  include(cmake/ccvpeGeographicLib.cmake)
endif()

# ---- the library: one folder of src/ a layer, each its own target
# ccvpe::<folder> (docs/architecture.md "Layers": which may use which;
# ctest layers checks it). ccvpe::ccvpe links them all.
set(CCVPE_WARNINGS $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra>)
set(CCVPE_LAYERS)
# ccvpe_add_layer(NAME SOURCES...): the static library ccvpe_NAME, exported as
# ccvpe::NAME, with the public headers of include/ccvpe/.
function(ccvpe_add_layer name)
  add_library(ccvpe_${name} ${ARGN})
  add_library(ccvpe::${name} ALIAS ccvpe_${name})
  set_target_properties(ccvpe_${name} PROPERTIES EXPORT_NAME ${name})
  target_include_directories(ccvpe_${name} PUBLIC
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:include>)
  target_compile_options(ccvpe_${name} PRIVATE ${CCVPE_WARNINGS})
  if(CCVPE_NATIVE)
    # PRIVATE: programs that link the library are not forced onto this CPU.
    target_compile_options(ccvpe_${name} PRIVATE -march=native)
  endif()
  if(CCVPE_FUZZ)
    # Coverage feedback from the library's own code for the fuzz targets.
    target_compile_options(ccvpe_${name} PRIVATE -fsanitize=fuzzer-no-link)
  endif()
  set_property(GLOBAL APPEND PROPERTY CCVPE_LAYERS ccvpe_${name})
endfunction()

add_subdirectory(src/base)
add_subdirectory(src/runtime)
add_subdirectory(src/format)
add_subdirectory(src/image)
add_subdirectory(src/model)
if(CCVPE_WITH_OPENCV)
  add_subdirectory(src/geo)
  find_package(GDAL 3 REQUIRED)
  add_subdirectory(src/maps)
  add_subdirectory(src/apps)
endif()
get_property(CCVPE_LAYERS GLOBAL PROPERTY CCVPE_LAYERS)

# ccvpe::ccvpe: every layer (without OpenCV: base, runtime, format, image and model).
add_library(ccvpe INTERFACE)
add_library(ccvpe::ccvpe ALIAS ccvpe)
if(CCVPE_WITH_OPENCV)
  target_link_libraries(ccvpe INTERFACE ccvpe_apps)
else()
  target_link_libraries(ccvpe INTERFACE ccvpe_model)
endif()

if(CCVPE_WITH_OPENCV)
# Tools on the library.
# Crop read time of a tiled GeoTIFF (medians of several runs).
add_executable(ccvpe-map-bench tools/map_bench.cpp)
target_link_libraries(ccvpe-map-bench PRIVATE ccvpe_maps GDAL::GDAL)

# Many estimates from several threads, watching RSS and reproducibility (tests: soak_short).
add_executable(ccvpe-soak tools/soak.cpp)
target_link_libraries(ccvpe-soak PRIVATE ccvpe)
# The tracker on synthetic drives: errors, coverage, status and step time (docs/tracking.md).
add_executable(ccvpe-track-bench tools/track_bench.cpp)
target_link_libraries(ccvpe-track-bench PRIVATE ccvpe)
target_include_directories(ccvpe-track-bench PRIVATE tools)
endif()

# The layer shapes of the three families against oneDNN (docs/layer-bench.md).
if(CCVPE_BENCH_ONEDNN)
  find_package(dnnl CONFIG REQUIRED)
  add_executable(layer_bench tools/layer_bench.cpp)
  set_target_properties(layer_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tools)
  target_link_libraries(layer_bench PRIVATE ccvpe_model DNNL::dnnl OpenMP::OpenMP_CXX)
  target_compile_definitions(layer_bench PRIVATE "CCVPE_BUILD_TYPE=\"${CMAKE_BUILD_TYPE}\"")
  target_compile_options(layer_bench PRIVATE ${CCVPE_WARNINGS})
endif()

# Test support, only with the tests: writing .npz (tests/support) and the
# seeded checkpoints, and build/models/vigor-s1.ccvpe, the seeded VIGOR model
# of the golden tests, made and converted here (README's first command).
# Python runs the converter there and the tests; with CCVPE_PYTHON the same
# interpreter builds and tests the module: it needs numpy and pytest
# (Debian's /usr/bin/python3; pass -DPython3_EXECUTABLE=... where another
# python3 comes first on PATH).
if(CCVPE_PYTHON)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
elseif(CCVPE_BUILD_TESTS)
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
endif()
if(CCVPE_BUILD_TESTS)
add_library(ccvpe_testsupport STATIC tests/support/npz_writer.cpp)
target_include_directories(ccvpe_testsupport PUBLIC tests/support)
target_link_libraries(ccvpe_testsupport PUBLIC ccvpe_format PRIVATE ZLIB::ZLIB)
add_executable(ccvpe-seeded-weights tools/seeded_weights.cpp)
target_link_libraries(ccvpe-seeded-weights PRIVATE ccvpe_format ccvpe_testsupport nlohmann_json::nlohmann_json ZLIB::ZLIB)
add_custom_target(sample-model
  COMMAND ${CMAKE_COMMAND}
    -DGENERATOR=$<TARGET_FILE:ccvpe-seeded-weights>
    -DCONVERTER=${PROJECT_SOURCE_DIR}/tools/ccvpe-convert
    -DPYTHON=${Python3_EXECUTABLE}
    -DDATA=${PROJECT_SOURCE_DIR}/tests/data
    -DOUT=${CMAKE_BINARY_DIR}/models
    -DMODELS=vigor
    "-DEMULATOR=${CMAKE_CROSSCOMPILING_EMULATOR}"
    -P ${PROJECT_SOURCE_DIR}/tests/make_models.cmake
  DEPENDS ccvpe-seeded-weights
  COMMENT "Making the seeded sample model"
  VERBATIM)  # EMULATOR is a ;-list
# One golden-layout case from its network inputs (.npy), no image I/O:
# tools/test-aarch64.sh runs it under emulation.
add_executable(ccvpe-golden-case tools/golden_case.cpp)
target_link_libraries(ccvpe-golden-case PRIVATE ccvpe_model nlohmann_json::nlohmann_json)
endif()

if(CCVPE_BUILD_CLI)
  add_subdirectory(src/cli)
endif()

if(CCVPE_PYTHON)
  add_subdirectory(python)
endif()

if(CCVPE_FUZZ)
  add_subdirectory(fuzz)
endif()

if(CCVPE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS ccvpe ${CCVPE_LAYERS} EXPORT ccvpeTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ccvpe DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
if(CCVPE_BUILD_CLI)
  install(TARGETS ccvpe-cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(PROGRAMS tools/ccvpe-convert DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES src/model/families.json DESTINATION ${CMAKE_INSTALL_DATADIR}/ccvpe)  # read by ccvpe-convert
install(PROGRAMS tools/ccvpe-lists DESTINATION ${CMAKE_INSTALL_BINDIR})
install(EXPORT ccvpeTargets NAMESPACE ccvpe:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ccvpe)
if(CCVPE_WITH_OPENCV)
  install(FILES cmake/ccvpeGeographicLib.cmake DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ccvpe)
endif()
configure_package_config_file(src/ccvpeConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ccvpe)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ccvpe)
