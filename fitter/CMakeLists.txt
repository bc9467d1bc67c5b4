# SPDX-License-Identifier: MIT
add_library(skinffd_fitter STATIC
  weight_solver.cpp
  ffd_fit.cpp
  bake.cpp
  ffd_selection.cpp
  fit_pipeline.cpp
  region_ffd.cpp
  rig_error.cpp
)
add_library(skinffd::fitter ALIAS skinffd_fitter)
# Eigen would otherwise split large products over OpenMP threads, and the
# summation order, so the last bits of a fit, would depend on the thread
# count. The fitter parallelises explicitly, per vertex, instead.
target_compile_definitions(skinffd_fitter PUBLIC EIGEN_DONT_PARALLELIZE)
# CHOLMOD (Debian's libsuitesparse-dev) factorises the FFD normal equations;
# its supernodal kernels call BLAS (OpenBLAS where installed).
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
# BLAS itself (the library CHOLMOD calls) for the Gram matrices' products.
find_library(BLAS_LIBRARY blas REQUIRED)
target_include_directories(skinffd_fitter PRIVATE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(skinffd_fitter
  PUBLIC skinffd::runtime skinffd::formats Eigen3::Eigen OpenMP::OpenMP_CXX
  PRIVATE ${CHOLMOD_LIBRARY} ${BLAS_LIBRARY})

# Installed for the tools component (headers as "fitter/bake.h" under include/skinffd).
target_include_directories(skinffd_fitter INTERFACE $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/skinffd>)
set_target_properties(skinffd_fitter PROPERTIES EXPORT_NAME fitter)
install(FILES bake.h ffd_fit.h ffd_selection.h fit_pipeline.h golden_section.h region_ffd.h rig_error.h
  weight_solver.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/skinffd/fitter COMPONENT tools)

add_subdirectory(cli)
