cmake_minimum_required(VERSION 3.16)
# Makes ${OUT}/<family>-s1.ccvpe for the three families (and vigor-zero-s1,
# the same VIGOR weights with zero ground padding) unless already there.
# -DMODELS=vigor;kitti limits the set; -DEMULATOR="qemu-aarch64;-L;..." runs a
# cross-built generator.
file(MAKE_DIRECTORY ${OUT})
foreach(spec "vigor;vigor;--circular" "kitti;kitti;" "oxford;oxford;" "vigor-zero;vigor;--no-circular")
  list(GET spec 0 name)
  if(DEFINED MODELS AND NOT name IN_LIST MODELS)
    continue()
  endif()
  list(GET spec 1 family)
  list(GET spec 2 padding)
  set(model ${OUT}/${name}-s1.ccvpe)
  if(EXISTS ${model})
    continue()
  endif()
  set(npz ${OUT}/${name}-s1.npz)
  execute_process(COMMAND ${EMULATOR} ${GENERATOR} --variant ${family} --seed 1
      --manifest ${DATA}/manifest-${family}.json --bnstats ${DATA}/bnstats-${family}-seed1.npz --out ${npz}
    RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "ccvpe-seeded-weights failed for ${family}")
  endif()
  execute_process(COMMAND ${PYTHON} ${CONVERTER} ${npz} ${model} --variant ${family} ${padding} RESULT_VARIABLE rc)
  file(REMOVE ${npz})
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "ccvpe-convert failed for ${name}")
  endif()
  message(STATUS "made ${model}")
endforeach()
