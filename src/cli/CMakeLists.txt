# The command line ccvpe (CCVPE_BUILD_CLI).
add_executable(ccvpe-cli main.cpp track.cpp eval.cpp eval_pairs.cpp eval_record.cpp eval_report.cpp)
set_target_properties(ccvpe-cli PROPERTIES OUTPUT_NAME ccvpe RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
find_package(CLI11 REQUIRED)
# The CLI only parses, calls the library and formats: no GeographicLib, GDAL or PROJ of its own
# (tests/check_front_ends.py).
target_link_libraries(ccvpe-cli PRIVATE ccvpe nlohmann_json::nlohmann_json CLI11::CLI11)
