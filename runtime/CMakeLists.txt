# SPDX-License-Identifier: MIT
# The runtime: standard library only (OpenMP and SIMD intrinsics aside).
add_library(skinffd_runtime STATIC
  rig.cpp
  rig_arrays.cpp
  skeleton_pose.cpp
  lattice_ffd.cpp
  deformer.cpp
  crowd.cpp
  vertex_order.cpp
  kernel_scalar.cpp
)
# The scalar kernel's normalisation loop vectorises only without errno.
set_source_files_properties(kernel_scalar.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno")
# Each SIMD kernel is compiled for its own instruction set and only called
# after a run-time CPU check (Evaluator, __builtin_cpu_supports); everything
# else stays baseline x86-64. Other targets build the portable kernel alone
# (runtime/kernel.h, SKINFFD_X86_KERNELS).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  target_sources(skinffd_runtime PRIVATE kernel_avx2.cpp kernel_avx512.cpp)
  set_source_files_properties(kernel_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma;-mf16c")
  set_source_files_properties(kernel_avx512.cpp PROPERTIES COMPILE_OPTIONS
    "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mavx2;-mfma;-mprefer-vector-width=512")
endif()
# The deformer alone (exported as skinffd::deformer); skinffd::runtime, what
# an engine links, adds the rig-file reader (formats/CMakeLists.txt).
add_library(skinffd::deformer ALIAS skinffd_runtime)
# In the tree: #include "runtime/deformer.h". Installed: <skinffd/runtime/deformer.h>.
target_include_directories(skinffd_runtime PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set_target_properties(skinffd_runtime PROPERTIES EXPORT_NAME deformer)
if(SKINFFD_OPENMP)
  target_link_libraries(skinffd_runtime PUBLIC OpenMP::OpenMP_CXX)
else()
  # The vertex loops' `#pragma omp` lines are then plain comments.
  target_compile_options(skinffd_runtime PRIVATE -Wno-unknown-pragmas)
endif()

# The headers an engine includes (kernel_args.h: the kernel arguments the
# Evaluator holds; kernel.h, the kernels, stays internal).
set(SKINFFD_RUNTIME_HEADERS status.h rig.h rig_arrays.h rig_math.h skeleton_pose.h lattice_ffd.h deformer.h crowd.h
  vertex_order.h kernel_args.h)
install(FILES ${SKINFFD_RUNTIME_HEADERS} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/skinffd/runtime COMPONENT runtime)
