find_package(Catch2 2 REQUIRED)

include(Catch)

set(CCVPE_MODELS_DIR ${CMAKE_BINARY_DIR}/models)

file(GLOB CCVPE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(ccvpe_tests main.cpp ${CCVPE_TEST_SOURCES})
target_link_libraries(ccvpe_tests PRIVATE ccvpe::ccvpe nlohmann_json::nlohmann_json ZLIB::ZLIB)
# tools/synthetic_drive.hpp: the synthetic drives of ccvpe-track-bench (test_tracking_recovery.cpp)
target_include_directories(ccvpe_tests PRIVATE ${PROJECT_SOURCE_DIR}/tools)
target_compile_definitions(ccvpe_tests PRIVATE
  CCVPE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  CCVPE_TEST_MODELS="${CCVPE_MODELS_DIR}"
  CCVPE_CONVERTER="${PROJECT_SOURCE_DIR}/tools/ccvpe-convert"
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
  -P ${CMAKE_CURRENT_SOURCE_DIR}/make_models.cmake)
set_tests_properties(make_models PROPERTIES FIXTURES_SETUP models TIMEOUT 900)

catch_discover_tests(ccvpe_tests PROPERTIES FIXTURES_REQUIRED models TIMEOUT 900)

# 24 estimates from 4 threads: results reproducible, RSS flat after two warm-up blocks (tools/soak.cpp).
add_test(NAME soak_short COMMAND ccvpe-soak --model ${CCVPE_MODELS_DIR}/vigor-s1.ccvpe
  --data ${CMAKE_CURRENT_SOURCE_DIR}/data --estimates 24 --workers 4 --block 8 --warmup-blocks 2)
set_tests_properties(soak_short PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)

add_test(NAME converter COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tests/test_convert.py)

add_test(NAME cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
add_test(NAME cli_eval COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_eval_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_eval PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
add_test(NAME lists COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tests/test_lists.py)

add_test(NAME cli_track COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_track_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_track PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
