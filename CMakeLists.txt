cmake_minimum_required(VERSION 3.16)
project(ccvpe VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CCVPE_BUILD_TESTS "Build the test suite" ON)
option(CCVPE_BUILD_CLI "Build the ccvpe command-line tool" ON)
# Off: only the runtime, io (without image files) and model layers, their
# tests and ccvpe-golden-case (network inputs from .npy); no OpenCV,
# GeographicLib, GDAL, Eigen or CLI. The ARM64 cross build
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

# ---- runtime: tensors, execution context, GEMM, layers and their per-ISA
# kernels; no OpenCV, GeographicLib or CLI code.
#
# src/runtime/kernels/kernels.cpp is compiled once per ISA level, each copy
# in its own namespace and with only that level's flags (kernels.hpp says
# why); cpu.cpp picks one at run time.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(CCVPE_KERNEL_LEVELS baseline avx2 avx512)
  set(CCVPE_KERNEL_FLAGS_baseline "")
  set(CCVPE_KERNEL_FLAGS_avx2 -march=x86-64-v3 -mtune=generic)
  set(CCVPE_KERNEL_FLAGS_avx512 -march=x86-64-v4 -mtune=generic -mprefer-vector-width=512)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64|ARM64)$")
  set(CCVPE_KERNEL_LEVELS neon)
  set(CCVPE_KERNEL_FLAGS_neon "")
else()
  set(CCVPE_KERNEL_LEVELS baseline)
  set(CCVPE_KERNEL_FLAGS_baseline "")
endif()
set(CCVPE_KERNEL_OBJECTS)
foreach(level ${CCVPE_KERNEL_LEVELS})
  add_library(ccvpe_kernels_${level} OBJECT src/runtime/kernels/kernels.cpp)
  target_compile_definitions(ccvpe_kernels_${level} PRIVATE CCVPE_KERNEL_ISA=${level})
  # Fused multiply-adds where the level has them; omp simd without the OpenMP runtime.
  target_compile_options(ccvpe_kernels_${level} PRIVATE ${CCVPE_KERNEL_FLAGS_${level}} -ffp-contract=fast
    -fopenmp-simd $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra>)
  if(BUILD_SHARED_LIBS)
    set_target_properties(ccvpe_kernels_${level} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  endif()
  list(APPEND CCVPE_KERNEL_OBJECTS $<TARGET_OBJECTS:ccvpe_kernels_${level}>)
endforeach()

add_library(ccvpe_runtime
  src/runtime/tensor.cpp
  src/runtime/context.cpp
  src/runtime/cpu.cpp
  src/runtime/gemm.cpp
  src/runtime/conv2d.cpp
  src/runtime/conv_depthwise.cpp
  src/runtime/conv_gemm.cpp
  src/runtime/conv_implicit.cpp
  src/runtime/conv_shifted.cpp
  src/runtime/conv_winograd.cpp
  src/runtime/deconv.cpp
  src/runtime/linear.cpp
  src/runtime/elementwise.cpp
  ${CCVPE_KERNEL_OBJECTS}
)
add_library(ccvpe::runtime ALIAS ccvpe_runtime)
set_target_properties(ccvpe_runtime PROPERTIES EXPORT_NAME runtime)
target_include_directories(ccvpe_runtime PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(ccvpe_runtime PRIVATE OpenMP::OpenMP_CXX)
target_compile_options(ccvpe_runtime PRIVATE $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra>)

# ---- the layers above the runtime (README "Layout"): io -> model -> geo ->
# apps, each its own target; ccvpe::ccvpe links them all.
set(CCVPE_WARNINGS $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra>)

# io: the weight file container, .npy/.npz, images, CSV, atomic files.
add_library(ccvpe_io
  src/io/atomic_file.cpp
  src/io/crc32.cpp
  src/io/csv.cpp
  src/io/file_mapping.cpp
  src/io/files.cpp
  src/io/half.cpp
  src/io/npy.cpp
  src/io/zip.cpp
  src/io/preprocess.cpp
  src/io/image_transform.cpp
  src/io/weight_file.cpp
  src/io/weight_writer.cpp
)
target_link_libraries(ccvpe_io PUBLIC ccvpe_runtime PRIVATE ZLIB::ZLIB)
# Pillow's geometry and the reference's metrics round every product and sum on
# its own, as Python and Pillow do: no fused multiply-adds.
set_source_files_properties(src/io/image_transform.cpp src/apps/evaluation.cpp PROPERTIES COMPILE_OPTIONS $<$<CXX_COMPILER_ID:GNU,Clang>:-ffp-contract=off>)
if(CCVPE_WITH_OPENCV)
  # Image files (image_io.hpp, whose interface is cv::Mat).
  target_sources(ccvpe_io PRIVATE src/io/image_io.cpp)
  target_link_libraries(ccvpe_io PUBLIC ${OpenCV_LIBS})
endif()

# model: the family table (src/model/families.json, compiled in), the
# encoders, matching, decoders and reading a pose.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS src/model/families.json)  # edits reconfigure
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/src/model/families.json CCVPE_FAMILIES_JSON)
configure_file(src/model/families_json.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/families_json.cpp @ONLY)
add_library(ccvpe_model
  src/model/family.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/families_json.cpp
  src/model/efficientnet.cpp
  src/model/matching.cpp
  src/model/model.cpp
  src/model/pose.cpp
)
target_link_libraries(ccvpe_model PUBLIC ccvpe_io ccvpe_runtime PRIVATE nlohmann_json::nlohmann_json)

set(CCVPE_LAYERS ccvpe_io ccvpe_model)
if(CCVPE_WITH_OPENCV)
# geo: geo references, crops and local frames (GeographicLib).
add_library(ccvpe_geo src/geo/geo.cpp src/geo/enu.cpp)
target_link_libraries(ccvpe_geo PUBLIC ccvpe_model PRIVATE GeographicLib::GeographicLib)

# maps: every map a user keeps (map_source.hpp): decoded images with a
# world file or geo tile, and GDAL rasters in any CRS read by window (maps.hpp).
find_package(GDAL 3 REQUIRED)
add_library(ccvpe_maps src/maps/maps.cpp src/maps/map_source.cpp)
target_link_libraries(ccvpe_maps PUBLIC ccvpe_geo PRIVATE GDAL::GDAL GeographicLib::GeographicLib)

# apps: what users do with estimates: reports, hypotheses, tracking, the
# Localizer (the vehicle loop), evaluation, pictures.
add_library(ccvpe_apps
  src/apps/report.cpp
  src/apps/localizer.cpp
  src/apps/hypotheses.cpp
  src/apps/tracking.cpp
  src/apps/evaluation.cpp
  src/apps/viz.cpp
)
target_link_libraries(ccvpe_apps PUBLIC ccvpe_maps ccvpe_model nlohmann_json::nlohmann_json PRIVATE Eigen3::Eigen)
target_compile_definitions(ccvpe_apps PRIVATE EIGEN_DONT_PARALLELIZE)
list(APPEND CCVPE_LAYERS ccvpe_geo ccvpe_maps ccvpe_apps)
endif()

foreach(t ${CCVPE_LAYERS})
  string(REPLACE "ccvpe_" "" name ${t})
  add_library(ccvpe::${name} ALIAS ${t})
  set_target_properties(${t} PROPERTIES EXPORT_NAME ${name})
  target_include_directories(${t} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:include>)
  target_compile_options(${t} PRIVATE ${CCVPE_WARNINGS})
endforeach()

# ccvpe::ccvpe: every layer (without OpenCV: runtime, io and model).
add_library(ccvpe INTERFACE)
add_library(ccvpe::ccvpe ALIAS ccvpe)
if(CCVPE_WITH_OPENCV)
  target_link_libraries(ccvpe INTERFACE ccvpe_apps)
else()
  target_link_libraries(ccvpe INTERFACE ccvpe_model)
endif()
if(CCVPE_NATIVE)
  # PRIVATE: programs that link the library are not forced onto this CPU.
  foreach(t ccvpe_runtime ${CCVPE_LAYERS})
    target_compile_options(${t} PRIVATE -march=native)
  endforeach()
endif()
if(CCVPE_FUZZ)
  # Coverage feedback from the library's own code for the fuzz targets.
  foreach(t ccvpe_runtime ${CCVPE_LAYERS})
    target_compile_options(${t} PRIVATE -fsanitize=fuzzer-no-link)
  endforeach()
endif()

if(CCVPE_WITH_OPENCV)
# Tools on the library.
# Crop read time of a tiled GeoTIFF (medians of several runs).
add_executable(ccvpe-map-bench tools/map_bench.cpp)
target_link_libraries(ccvpe-map-bench PRIVATE ccvpe_maps GDAL::GDAL)

# Many estimates from several threads, watching RSS and reproducibility (tests: soak_short).
add_executable(ccvpe-soak tools/soak.cpp)
target_link_libraries(ccvpe-soak PRIVATE ccvpe)
# The tracker on synthetic drives: errors, coverage, status and step time (README "Tracking a traversal").
add_executable(ccvpe-track-bench tools/track_bench.cpp)
target_link_libraries(ccvpe-track-bench PRIVATE ccvpe)
target_include_directories(ccvpe-track-bench PRIVATE tools)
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
target_link_libraries(ccvpe_testsupport PUBLIC ccvpe_io PRIVATE ZLIB::ZLIB)
add_executable(ccvpe-seeded-weights tools/seeded_weights.cpp)
target_link_libraries(ccvpe-seeded-weights PRIVATE ccvpe_io ccvpe_testsupport nlohmann_json::nlohmann_json ZLIB::ZLIB)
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
  add_executable(ccvpe-cli src/cli/main.cpp src/cli/track.cpp src/cli/eval.cpp src/cli/eval_pairs.cpp
    src/cli/eval_record.cpp src/cli/eval_report.cpp)
  set_target_properties(ccvpe-cli PROPERTIES OUTPUT_NAME ccvpe)
  find_package(CLI11 REQUIRED)
  # The CLI only parses, calls the library and formats: no GeographicLib, GDAL or PROJ of its own
  # (tests/check_front_ends.py).
  target_link_libraries(ccvpe-cli PRIVATE ccvpe nlohmann_json::nlohmann_json CLI11::CLI11)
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
install(TARGETS ccvpe ccvpe_runtime ${CCVPE_LAYERS} EXPORT ccvpeTargets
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
