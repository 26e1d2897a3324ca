# The Python module ccvpe (CCVPE_PYTHON=ON): ccvpe.<abi>.so and its stub
# ccvpe.pyi in CCVPE_PYTHON_OUTPUT_DIR (build/python: PYTHONPATH=build/python),
# or where setup.py asks (pip install ./python).
find_package(pybind11 2.6 CONFIG REQUIRED)
execute_process(COMMAND ${Python3_EXECUTABLE} -c "import numpy" RESULT_VARIABLE no_numpy OUTPUT_QUIET ERROR_QUIET)
if(no_numpy)
  message(FATAL_ERROR "CCVPE_PYTHON: ${Python3_EXECUTABLE} cannot import numpy (Debian: apt-get install "
                      "python3-numpy, and -DPython3_EXECUTABLE=/usr/bin/python3 if another python3 comes first)")
endif()

set(CCVPE_PYTHON_OUTPUT_DIR ${CMAKE_BINARY_DIR}/python CACHE PATH "Where the Python module is written")
pybind11_add_module(ccvpe_python ccvpe.cpp)
target_link_libraries(ccvpe_python PRIVATE ccvpe::ccvpe)
set_target_properties(ccvpe_python PROPERTIES OUTPUT_NAME ccvpe LIBRARY_OUTPUT_DIRECTORY ${CCVPE_PYTHON_OUTPUT_DIR})
target_compile_options(ccvpe_python PRIVATE $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra>)
configure_file(ccvpe.pyi ${CCVPE_PYTHON_OUTPUT_DIR}/ccvpe.pyi COPYONLY)
