# The runtime: standard library only (OpenMP and SIMD intrinsics aside).
add_library(skinffd_runtime STATIC
  rig.cpp
  skeleton_pose.cpp
  lattice_ffd.cpp
  deformer.cpp
  kernel_scalar.cpp
  kernel_avx2.cpp
  kernel_avx512.cpp
)
# Each SIMD kernel is compiled for its own instruction set and only called
# after a run-time CPU check (Evaluator, __builtin_cpu_supports); everything
# else stays baseline x86-64.
# The scalar kernel's normalisation loop vectorises only without errno.
set_source_files_properties(kernel_scalar.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno")
set_source_files_properties(kernel_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
set_source_files_properties(kernel_avx512.cpp PROPERTIES COMPILE_OPTIONS
  "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mavx2;-mfma;-mprefer-vector-width=512")
add_library(skinffd::runtime ALIAS skinffd_runtime)
target_include_directories(skinffd_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skinffd_runtime PUBLIC OpenMP::OpenMP_CXX)
