# libFuzzer targets (top-level option CCVPE_FUZZ, clang only): the library is
# then built with -fsanitize=address,undefined and fuzzer-no-link coverage.
# fuzz/run.sh configures, builds and runs them on fuzz/corpus/<target>.
set(CCVPE_FUZZ_TARGETS weights npy npz geo csv image preprocess)
foreach(t IN LISTS CCVPE_FUZZ_TARGETS)
  add_executable(fuzz_${t} fuzz_${t}.cpp)
  target_link_libraries(fuzz_${t} PRIVATE ccvpe::ccvpe ZLIB::ZLIB)
  target_compile_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
endforeach()
list(TRANSFORM CCVPE_FUZZ_TARGETS PREPEND fuzz_ OUTPUT_VARIABLE CCVPE_FUZZ_EXES)
add_custom_target(fuzz-all)
add_dependencies(fuzz-all ${CCVPE_FUZZ_EXES})

# The seed corpus generator (its output is committed in fuzz/corpus).
if(TARGET ccvpe_testsupport)  # writing .npz seeds needs the test support
  add_executable(ccvpe-fuzz-seeds make_seeds.cpp)
  target_link_libraries(ccvpe-fuzz-seeds PRIVATE ccvpe::ccvpe ccvpe_testsupport ZLIB::ZLIB)
endif()
