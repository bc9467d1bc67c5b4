# SPDX-License-Identifier: MIT
# `cmake --install`: the CMake package (find_package(skinffd)) and the
# pkg-config files. Components (cmake --install --component NAME):
#   runtime  skinffd::runtime (skinffd::deformer + skinffd::rig_file, the
#            standard library and OpenMP only) and skinffd::c (the C API's
#            libskinffd.so), their headers; always.
#   tools    skinffd::formats (manifest, glTF, OBJ, atomic writes; needs
#            TinyGLTF, nlohmann_json), skinffd::fitter (needs Eigen3 and
#            CHOLMOD), the `skinffd` program and the Python module.
# A full build installs both; SKINFFD_RUNTIME_ONLY installs the first.
include(CMakePackageConfigHelpers)
set(SKINFFD_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/skinffd)

# skinffd::runtime (skinffd_runtime_package, formats/CMakeLists.txt) is what
# an engine links: the deformer and the reader.
install(TARGETS skinffd_runtime skinffd_rig_file skinffd_runtime_package skinffd_c
  EXPORT skinffdRuntimeTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT runtime
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT runtime
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT skinffdRuntimeTargets NAMESPACE skinffd:: DESTINATION ${SKINFFD_CMAKE_DIR}
  FILE skinffd-runtime-targets.cmake COMPONENT runtime)
if(NOT SKINFFD_RUNTIME_ONLY)
  install(TARGETS skinffd_formats EXPORT skinffdFormatsTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT tools)
  install(EXPORT skinffdFormatsTargets NAMESPACE skinffd:: DESTINATION ${SKINFFD_CMAKE_DIR}
    FILE skinffd-formats-targets.cmake COMPONENT tools)
  install(TARGETS skinffd_fitter EXPORT skinffdFitterTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT tools)
  install(EXPORT skinffdFitterTargets NAMESPACE skinffd:: DESTINATION ${SKINFFD_CMAKE_DIR}
    FILE skinffd-fitter-targets.cmake COMPONENT tools)
endif()

configure_package_config_file(${CMAKE_CURRENT_LIST_DIR}/skinffdConfig.cmake.in
  ${PROJECT_BINARY_DIR}/skinffdConfig.cmake INSTALL_DESTINATION ${SKINFFD_CMAKE_DIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/skinffdConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_SOURCE_DIR}/LICENSE DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/skinffd COMPONENT runtime)
install(FILES ${PROJECT_BINARY_DIR}/skinffdConfig.cmake ${PROJECT_BINARY_DIR}/skinffdConfigVersion.cmake
  DESTINATION ${SKINFFD_CMAKE_DIR} COMPONENT runtime)

# pkg-config: skinffd (the C++ runtime, static) and skinffd-c (the C API).
# Relocatable: the prefix is found from the .pc file's own folder, so
# `cmake --install --prefix` anywhere gives working files.
file(RELATIVE_PATH SKINFFD_PC_TO_PREFIX /${CMAKE_INSTALL_LIBDIR}/pkgconfig /)
string(REGEX REPLACE "/$" "" SKINFFD_PC_TO_PREFIX "${SKINFFD_PC_TO_PREFIX}")
if(SKINFFD_OPENMP)
  set(SKINFFD_PC_OPENMP "-fopenmp")
else()
  set(SKINFFD_PC_OPENMP "")
endif()
configure_file(${CMAKE_CURRENT_LIST_DIR}/skinffd.pc.in ${PROJECT_BINARY_DIR}/skinffd.pc @ONLY)
configure_file(${CMAKE_CURRENT_LIST_DIR}/skinffd-c.pc.in ${PROJECT_BINARY_DIR}/skinffd-c.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/skinffd.pc ${PROJECT_BINARY_DIR}/skinffd-c.pc
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig COMPONENT runtime)
