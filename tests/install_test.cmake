# Installs the build (cmake --install) into a fresh prefix, checks that the
# exported targets carry no -m ISA flag, then builds tests/consumer against
# the package with plain flags and runs one estimate, whose cell must equal
# the CLI's (EXPECT_CELL "row col").
#   cmake -DBUILD=... -DSOURCE=... -DWORK=... -DMODEL=... -DGROUND=... -DAERIAL=... -DEXPECT_CELL=... -P install_test.cmake
file(REMOVE_RECURSE ${WORK})
execute_process(COMMAND ${CMAKE_COMMAND} --install ${BUILD} --prefix ${WORK}/prefix RESULT_VARIABLE rc OUTPUT_QUIET)
if(rc)
  message(FATAL_ERROR "cmake --install failed (${rc})")
endif()
file(GLOB targets ${WORK}/prefix/lib*/cmake/ccvpe/ccvpeTargets*.cmake)
if(NOT targets)
  message(FATAL_ERROR "no exported ccvpeTargets*.cmake under ${WORK}/prefix")
endif()
foreach(f ${targets})
  file(READ ${f} text)
  string(REGEX MATCH "-m(arch|tune|avx|fma|sse|bmi|prefer-vector-width)[^ ;\"]*" flag "${text}")
  if(flag)
    message(FATAL_ERROR "${f} carries the ISA flag ${flag}: programs linking ccvpe would be forced onto it")
  endif()
endforeach()
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE}/tests/consumer -B ${WORK}/consumer -G Ninja
                        -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH=${WORK}/prefix
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc)
  message(FATAL_ERROR "configuring the consumer failed:\n${out}")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK}/consumer RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc)
  message(FATAL_ERROR "building the consumer failed:\n${out}")
endif()
execute_process(COMMAND ${WORK}/consumer/consumer ${MODEL} ${GROUND} ${AERIAL} RESULT_VARIABLE rc OUTPUT_VARIABLE out
                ERROR_VARIABLE err)
if(rc)
  message(FATAL_ERROR "the consumer failed (${rc}): ${err}")
endif()
if(NOT out MATCHES "cell ${EXPECT_CELL} " OR NOT out MATCHES "track frames 2 status [a-z]+ lat 40\\.7")
  message(FATAL_ERROR "the consumer printed '${out}', expected cell ${EXPECT_CELL} and two tracked frames")
endif()
message(STATUS "consumer: ${out}")
