# runtime: tensors, execution context, GEMM, layers and their per-ISA
# kernels; no OpenCV, GeographicLib or CLI code.
#
# kernels/kernels.cpp is compiled once per ISA level, each copy in its own
# namespace and with only that level's flags (kernels.hpp says why); cpu.cpp
# picks one at run time.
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
set(CCVPE_KERNEL_LEVELS ${CCVPE_KERNEL_LEVELS} PARENT_SCOPE)  # tests/CMakeLists.txt runs each level
set(kernel_objects)
foreach(level ${CCVPE_KERNEL_LEVELS})
  add_library(ccvpe_kernels_${level} OBJECT kernels/kernels.cpp)
  target_compile_definitions(ccvpe_kernels_${level} PRIVATE CCVPE_KERNEL_ISA=${level})
  # Fused multiply-adds where the level has them; omp simd without the OpenMP runtime.
  target_compile_options(ccvpe_kernels_${level} PRIVATE ${CCVPE_KERNEL_FLAGS_${level}} -ffp-contract=fast
    -fopenmp-simd ${CCVPE_WARNINGS})
  if(BUILD_SHARED_LIBS)
    set_target_properties(ccvpe_kernels_${level} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  endif()
  list(APPEND kernel_objects $<TARGET_OBJECTS:ccvpe_kernels_${level}>)
endforeach()

ccvpe_add_layer(runtime
  tensor.cpp
  context.cpp
  cpu.cpp
  gemm.cpp
  conv2d.cpp
  conv_depthwise.cpp
  conv_gemm.cpp
  conv_implicit.cpp
  conv_shifted.cpp
  conv_winograd.cpp
  deconv.cpp
  linear.cpp
  elementwise.cpp
  ${kernel_objects}
)
target_link_libraries(ccvpe_runtime PUBLIC ccvpe_base PRIVATE OpenMP::OpenMP_CXX)
