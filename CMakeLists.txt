cmake_minimum_required(VERSION 3.16)
project(ccvpe VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CCVPE_BUILD_TESTS "Build the test suite" ON)
option(CCVPE_BUILD_CLI "Build the ccvpe command-line tool" ON)
option(CCVPE_NATIVE "Compile for this machine's CPU (-march=native)" ON)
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

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(ZLIB REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
# Debian ships GeographicLib's CMake support as a find module only.
list(APPEND CMAKE_MODULE_PATH /usr/share/cmake/geographiclib)
find_package(GeographicLib REQUIRED)

add_library(ccvpe
  src/tensor.cpp
  src/atomic_file.cpp
  src/parallel.cpp
  src/flops.cpp
  src/gemm.cpp
  src/layers.cpp
  src/efficientnet.cpp
  src/model.cpp
  src/pose.cpp
  src/matching.cpp
  src/geo.cpp
  src/hypotheses.cpp
  src/viz.cpp
  src/weights.cpp
  src/preprocess.cpp
  src/npy.cpp
  src/csv.cpp
  src/tracking.cpp
  src/evaluation.cpp
)
add_library(ccvpe::ccvpe ALIAS ccvpe)
target_include_directories(ccvpe PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(ccvpe
  PUBLIC Eigen3::Eigen ${OpenCV_LIBS}
  PRIVATE OpenMP::OpenMP_CXX ZLIB::ZLIB ${GeographicLib_LIBRARIES})
target_include_directories(ccvpe PRIVATE ${GeographicLib_INCLUDE_DIRS})
# Threads are ours (split over output rows); Eigen's own GEMM stays single-threaded.
target_compile_definitions(ccvpe PUBLIC EIGEN_DONT_PARALLELIZE)
target_compile_options(ccvpe PRIVATE $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra>)
if(CCVPE_NATIVE)
  target_compile_options(ccvpe PUBLIC -march=native)
endif()
if(CCVPE_SANITIZE)
  # Every finding fails: UBSan would otherwise report and carry on.
  add_compile_options(-fsanitize=${CCVPE_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${CCVPE_SANITIZE})
  target_compile_options(ccvpe PUBLIC -fsanitize=${CCVPE_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  target_link_options(ccvpe PUBLIC -fsanitize=${CCVPE_SANITIZE})
endif()
if(CCVPE_FUZZ)
  # Coverage feedback from the library's own code for the fuzz targets.
  target_compile_options(ccvpe PRIVATE -fsanitize=fuzzer-no-link)
  add_subdirectory(fuzz)
endif()

add_executable(ccvpe-seeded-weights tools/seeded_weights.cpp)
target_link_libraries(ccvpe-seeded-weights PRIVATE ccvpe nlohmann_json::nlohmann_json ZLIB::ZLIB)
# Many estimates from several threads, watching RSS and reproducibility (tests: soak_short).
add_executable(ccvpe-soak tools/soak.cpp)
target_link_libraries(ccvpe-soak PRIVATE ccvpe)
# The tracker on synthetic drives: errors, coverage, status and step time (README "Tracking a traversal").
add_executable(ccvpe-track-bench tools/track_bench.cpp)
target_link_libraries(ccvpe-track-bench PRIVATE ccvpe)
target_include_directories(ccvpe-track-bench PRIVATE tools)

# build/models/vigor-s1.ccvpe: the seeded VIGOR checkpoint of the golden
# tests, made and converted here (README's first command).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_custom_target(sample-model
  COMMAND ${CMAKE_COMMAND}
    -DGENERATOR=$<TARGET_FILE:ccvpe-seeded-weights>
    -DCONVERTER=${PROJECT_SOURCE_DIR}/tools/ccvpe-convert
    -DPYTHON=${Python3_EXECUTABLE}
    -DDATA=${PROJECT_SOURCE_DIR}/tests/data
    -DOUT=${CMAKE_BINARY_DIR}/models
    -DMODELS=vigor
    -P ${PROJECT_SOURCE_DIR}/tests/make_models.cmake
  DEPENDS ccvpe-seeded-weights
  COMMENT "Making the seeded sample model")

if(CCVPE_BUILD_CLI)
  add_executable(ccvpe-cli src/cli/main.cpp src/cli/track.cpp src/cli/eval.cpp)
  set_target_properties(ccvpe-cli PROPERTIES OUTPUT_NAME ccvpe)
  find_package(CLI11 REQUIRED)
  target_link_libraries(ccvpe-cli PRIVATE ccvpe nlohmann_json::nlohmann_json CLI11::CLI11)
endif()

if(CCVPE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS ccvpe EXPORT ccvpeTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/ccvpe DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
if(CCVPE_BUILD_CLI)
  install(TARGETS ccvpe-cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(PROGRAMS tools/ccvpe-convert DESTINATION ${CMAKE_INSTALL_BINDIR})
install(PROGRAMS tools/ccvpe-lists DESTINATION ${CMAKE_INSTALL_BINDIR})
install(EXPORT ccvpeTargets NAMESPACE ccvpe:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ccvpe)
configure_package_config_file(src/ccvpeConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ccvpe)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/ccvpeConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ccvpe)
