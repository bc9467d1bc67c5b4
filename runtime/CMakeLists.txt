# The runtime: standard library only (OpenMP and SIMD intrinsics aside).
add_library(skinffd_runtime STATIC
  rig.cpp
  skeleton_pose.cpp
  lattice_ffd.cpp
  deformer.cpp
)
add_library(skinffd::runtime ALIAS skinffd_runtime)
target_include_directories(skinffd_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skinffd_runtime PUBLIC OpenMP::OpenMP_CXX)
