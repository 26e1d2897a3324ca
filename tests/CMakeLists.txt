find_package(Catch2 2 REQUIRED)

include(Catch)

set(CCVPE_MODELS_DIR ${CMAKE_BINARY_DIR}/models)

file(GLOB CCVPE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(ccvpe_tests main.cpp ${CCVPE_TEST_SOURCES})
target_link_libraries(ccvpe_tests PRIVATE ccvpe::ccvpe nlohmann_json::nlohmann_json ZLIB::ZLIB)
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

add_test(NAME converter COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tests/test_convert.py)

add_test(NAME cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.py
  $<TARGET_FILE:ccvpe-cli> ${CCVPE_MODELS_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli PROPERTIES FIXTURES_REQUIRED models TIMEOUT 600)
