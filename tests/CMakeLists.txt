find_package(Catch2 2 REQUIRED)
if(CCVPE_WITH_OPENCV)
  find_package(PROJ REQUIRED CONFIG)  # the tests' independent path for positions
endif()

include(Catch)

set(CCVPE_MODELS_DIR ${CMAKE_BINARY_DIR}/models)

if(CCVPE_WITH_OPENCV)
  file(GLOB CCVPE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
  add_executable(ccvpe_tests main.cpp ${CCVPE_TEST_SOURCES})
  target_link_libraries(ccvpe_tests PRIVATE ccvpe::ccvpe ccvpe::maps ccvpe_testsupport GDAL::GDAL PROJ::proj nlohmann_json::nlohmann_json ZLIB::ZLIB
    GeographicLib::GeographicLib)
else()
  # The tests of the base, runtime, format, image and model layers that need no image files,
  # geodesy or maps.
  add_executable(ccvpe_tests main.cpp test_atomic_file.cpp test_csv.cpp test_family.cpp test_gemm.cpp
    test_golden.cpp test_layers.cpp test_matching.cpp test_npy.cpp test_pose.cpp test_tensor.cpp test_weights.cpp)
  target_link_libraries(ccvpe_tests PRIVATE ccvpe::model ccvpe_testsupport nlohmann_json::nlohmann_json ZLIB::ZLIB)
endif()
if(CCVPE_BUILD_CLI)
  # test_localizer.cpp runs `ccvpe track` to compare with the Localizer.
  target_compile_definitions(ccvpe_tests PRIVATE CCVPE_TEST_CLI="$<TARGET_FILE:ccvpe-cli>")
  add_dependencies(ccvpe_tests ccvpe-cli)
endif()
# tools/synthetic_drive.hpp: the synthetic drives of ccvpe-track-bench (test_tracking_recovery.cpp)
target_include_directories(ccvpe_tests PRIVATE ${PROJECT_SOURCE_DIR}/tools)
target_compile_definitions(ccvpe_tests PRIVATE
  CCVPE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  CCVPE_TEST_MODELS="${CCVPE_MODELS_DIR}"
  CCVPE_CONVERTER="${PROJECT_SOURCE_DIR}/tools/ccvpe-convert"
  CCVPE_FAMILIES_JSON="${PROJECT_SOURCE_DIR}/src/model/families.json"
  CCVPE_PYTHON="${Python3_EXECUTABLE}")

# Seeded checkpoints of the three families (the golden cases' weights), made
# as .npz by ccvpe-seeded-weights and converted by tools/ccvpe-convert: the
# converter's full-size path runs on every test run.
add_test(NAME make_models COMMAND ${CMAKE_COMMAND}
  -DGENERATOR=$<TARGET_FILE:ccvpe-seeded-weights>
  -DCONVERTER=${PROJECT_SOURCE_DIR}/tools/ccvpe-convert
  -DPYTHON=${Python3_EXECUTABLE}
  -DDATA=${CMAKE_CURRENT_SOURCE_DIR}/data
  -DOUT=${CCVPE_MODELS_DIR}
  "-DEMULATOR=${CMAKE_CROSSCOMPILING_EMULATOR}"
  -P ${CMAKE_CURRENT_SOURCE_DIR}/make_models.cmake)
set_tests_properties(make_models PROPERTIES FIXTURES_SETUP models TIMEOUT 900)

if(CMAKE_CROSSCOMPILING)
  # Discovery would run the binary under emulation at build time; one test
  # for the whole suite (run through CMAKE_CROSSCOMPILING_EMULATOR).
  add_test(NAME ccvpe_tests COMMAND ccvpe_tests)
  set_tests_properties(ccvpe_tests PROPERTIES FIXTURES_REQUIRED models TIMEOUT 7200)
else()
  catch_discover_tests(ccvpe_tests PROPERTIES FIXTURES_REQUIRED models TIMEOUT 900
    ENVIRONMENT "CCVPE_WEIGHT_CACHE=${CMAKE_BINARY_DIR}/weight-cache")
endif()
# ccvpe-golden-case (tools/test-aarch64.sh's runner) on a bundled case, and
# refusing a model of another family with a message naming both.
add_test(NAME golden_case COMMAND ccvpe-golden-case --case ${CMAKE_CURRENT_SOURCE_DIR}/data/golden/vigor-pano
  --model ${CCVPE_MODELS_DIR}/vigor-s1.ccvpe --threads 2)
add_test(NAME golden_case_wrong_model COMMAND ccvpe-golden-case --case ${CMAKE_CURRENT_SOURCE_DIR}/data/golden/kitti
  --model ${CCVPE_MODELS_DIR}/vigor-s1.ccvpe)
set_tests_properties(golden_case golden_case_wrong_model PROPERTIES FIXTURES_REQUIRED models TIMEOUT 3600)
set_tests_properties(golden_case PROPERTIES PASS_REGULAR_EXPRESSION "vigor-pano \\(vigor\\): logits .*; ok")
set_tests_properties(golden_case_wrong_model PROPERTIES
  PASS_REGULAR_EXPRESSION "vigor-s1.ccvpe: a vigor circular model, but .*/kitti/case.json asks for kitti zero-padding")
# The layer table of docs/architecture.md against the includes and the targets' links.
add_test(NAME layers COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.py ${PROJECT_SOURCE_DIR})
if(NOT CCVPE_WITH_OPENCV)
  return()  # the rest needs the image I/O, the CLI or the maps
endif()

# 24 estimates from 4 threads: results reproducible, RSS flat after two warm-up blocks (tools/soak.cpp).
add_test(NAME soak_short COMMAND ccvpe-soak --model ${CCVPE_MODELS_DIR}/vigor-s1.ccvpe
  --data ${CMAKE_CURRENT_SOURCE_DIR}/data --estimates 24 --workers 4 --block 8 --warmup-blocks 2)
set_tests_properties(soak_short PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)

# src/cli/ and python/ only parse, call the library and format (docs/architecture.md).
add_test(NAME front_ends COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_front_ends.py ${PROJECT_SOURCE_DIR})
add_test(NAME converter COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tests/test_convert.py)
add_test(NAME lists COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tests/test_lists.py)
# With the module, the tools take the library's geodesy, tensor table and writer
# (their standard-library fallbacks are checked against them); converter_via_library
# is the converter's own suite on that path.
if(CCVPE_PYTHON)
  set_tests_properties(lists PROPERTIES ENVIRONMENT "PYTHONPATH=$<TARGET_FILE_DIR:ccvpe_python>")
  add_test(NAME converter_via_library COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tests/test_convert.py)
  set_tests_properties(converter_via_library PROPERTIES ENVIRONMENT "PYTHONPATH=$<TARGET_FILE_DIR:ccvpe_python>")
  add_test(NAME converter_library COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tests/test_convert_library.py)
  set_tests_properties(converter_library PROPERTIES TIMEOUT 900 ENVIRONMENT
    "PYTHONPATH=$<TARGET_FILE_DIR:ccvpe_python>;CCVPE_SEEDED_WEIGHTS=$<TARGET_FILE:ccvpe-seeded-weights>;CCVPE_TEST_DATA=${CMAKE_CURRENT_SOURCE_DIR}/data")
endif()

# The command line's tests (CCVPE_BUILD_CLI).
if(CCVPE_BUILD_CLI)
add_test(NAME cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
add_test(NAME cli_eval COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_eval_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_eval PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)

# The paper's test protocols against the authors' own scripts' results (tests/data/protocol).
add_test(NAME protocols COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_protocols.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(protocols PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)

add_test(NAME cli_track COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_track_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_track PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)

# The hostile trial as a table (tests/hostile/run_hostile.py): outputs onto inputs, bad last rows, VRT gaps,
# signals, extreme motion, options; each row's status, message and the files it must leave alone.
add_test(NAME hostile COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/hostile/run_hostile.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data ${PROJECT_SOURCE_DIR}/tools/ccvpe-convert)
set_tests_properties(hostile PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
if(CCVPE_SANITIZE)  # shadow memory counts in peak RSS: the memory bounds are the release build's
  set_tests_properties(hostile PROPERTIES ENVIRONMENT CCVPE_SANITIZED=1)
endif()

# GDAL maps in estimate and track: rasters made with gdal-bin, errors, seams, peak RSS on a 30 x 30 tile VRT.
add_test(NAME cli_maps COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_maps_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_maps PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
if(CCVPE_SANITIZE)  # a sanitizer's shadow memory counts in peak RSS: the memory bound is the release build's
  set_tests_properties(cli_maps PROPERTIES ENVIRONMENT CCVPE_SANITIZED=1)
endif()
endif()

# The ODR trap (src/runtime/kernels/kernels.hpp): kernel objects define
# globals only in their own ISA namespace; no AVX outside them.
if(NOT BUILD_SHARED_LIBS)
  string(REPLACE ";" "," kernel_levels "${CCVPE_KERNEL_LEVELS}")
  set(no_avx_check ${CCVPE_NATIVE})
  if(NOT CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
    set(no_avx_check ON)  # the instruction check is x86's; ON skips it
  endif()
  list(TRANSFORM CCVPE_LAYERS REPLACE "(.+)" "$<TARGET_FILE:\\1>" OUTPUT_VARIABLE layer_files)  # every layer's library
  add_test(NAME kernel_symbols COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_kernel_symbols.py
    ${kernel_levels} ${no_avx_check} ${layer_files})
endif()

# The installed package: no ISA flag in its interface; a consumer built with
# plain flags links it and estimates the sample pair.
if(CCVPE_BUILD_CLI AND NOT CCVPE_SANITIZE)
  add_test(NAME install_consumer COMMAND ${CMAKE_COMMAND}
    -DBUILD=${CMAKE_BINARY_DIR} -DSOURCE=${PROJECT_SOURCE_DIR} -DWORK=${CMAKE_BINARY_DIR}/install-test
    -DMODEL=${CCVPE_MODELS_DIR}/vigor-s1.ccvpe -DGROUND=${CMAKE_CURRENT_SOURCE_DIR}/data/golden/vigor-pano/ground.png
    -DAERIAL=${CMAKE_CURRENT_SOURCE_DIR}/data/golden/vigor-pano/aerial.png "-DEXPECT_CELL=119 258"
    -P ${CMAKE_CURRENT_SOURCE_DIR}/install_test.cmake)
  set_tests_properties(install_consumer PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
endif()

# The runtime layer tests and the goldens once per lower kernel level (the
# suite above runs the CPU's best): CCVPE_ISA forced; skipped where the CPU
# lacks the level, and for the level the suite already runs at.
if(CCVPE_BUILD_CLI)
  foreach(level ${CCVPE_KERNEL_LEVELS})
    add_test(NAME level_${level} COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/run_at_level.py
      $<TARGET_FILE:ccvpe-cli> ${level} $<TARGET_FILE:ccvpe_tests>
      "layers:*,gemm*,matching*,[golden],model: estimate from the PNGs*")
    set_tests_properties(level_${level} PROPERTIES FIXTURES_REQUIRED models TIMEOUT 1200 SKIP_RETURN_CODE 77)
  endforeach()
endif()

# The docs' commands (tests/check_docs.py): every block of README.md and docs/*.md marked
# <!-- runnable --> runs, from a folder where build/ is this build; python blocks with the module.
if(CCVPE_BUILD_CLI)
  set(docs_python_module "")
  if(CCVPE_PYTHON)
    set(docs_python_module $<TARGET_FILE_DIR:ccvpe_python>)
  endif()
  add_test(NAME docs COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_docs.py
    ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR} "${docs_python_module}")
  set_tests_properties(docs PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
endif()

# The Python module (CCVPE_PYTHON=ON): pytest with the interpreter it was built for.
if(CCVPE_PYTHON)
  set(python_env "PYTHONPATH=$<TARGET_FILE_DIR:ccvpe_python>" "CCVPE_MODELS=${CCVPE_MODELS_DIR}"
      "CCVPE_DATA=${CMAKE_CURRENT_SOURCE_DIR}/data" "PYTHONDONTWRITEBYTECODE=1")
  if(CCVPE_BUILD_CLI)
    list(APPEND python_env "CCVPE_CLI=$<TARGET_FILE:ccvpe-cli>")
  endif()
  add_test(NAME python COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
    ${CMAKE_CURRENT_SOURCE_DIR}/python_test.py)
  set_tests_properties(python PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600 ENVIRONMENT "${python_env}")
endif()

# Every test's `ccvpe` keeps its packed weights in the build tree, not in the
# user's cache (weight_cache.hpp).
get_property(ccvpe_all_tests DIRECTORY PROPERTY TESTS)
foreach(t IN LISTS ccvpe_all_tests)
  set_property(TEST ${t} APPEND PROPERTY ENVIRONMENT "CCVPE_WEIGHT_CACHE=${CMAKE_BINARY_DIR}/weight-cache")
endforeach()
