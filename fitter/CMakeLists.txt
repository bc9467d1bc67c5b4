add_library(skinffd_fitter STATIC
  weight_solver.cpp
  ffd_fit.cpp
  bake.cpp
  fit_pipeline.cpp
  rig_error.cpp
)
add_library(skinffd::fitter ALIAS skinffd_fitter)
target_link_libraries(skinffd_fitter
  PUBLIC skinffd::runtime skinffd::formats Eigen3::Eigen OpenMP::OpenMP_CXX
  PRIVATE nlohmann_json::nlohmann_json)

add_subdirectory(cli)
