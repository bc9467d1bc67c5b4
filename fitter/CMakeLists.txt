add_library(skinffd_fitter STATIC
  weight_solver.cpp
  ffd_fit.cpp
  bake.cpp
  ffd_selection.cpp
  fit_pipeline.cpp
  rig_error.cpp
)
add_library(skinffd::fitter ALIAS skinffd_fitter)
# Eigen would otherwise split large products over OpenMP threads, and the
# summation order, so the last bits of a fit, would depend on the thread
# count. The fitter parallelises explicitly, per vertex, instead.
target_compile_definitions(skinffd_fitter PUBLIC EIGEN_DONT_PARALLELIZE)
target_link_libraries(skinffd_fitter
  PUBLIC skinffd::runtime skinffd::formats Eigen3::Eigen OpenMP::OpenMP_CXX)

add_subdirectory(cli)
