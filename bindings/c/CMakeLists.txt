# SPDX-License-Identifier: MIT
# The C API (skinffd.h) as a shared library, libskinffd.so: what C, C#
# (P/Invoke), Rust and Lua (FFI) load. It exports the skinffd_* functions
# only; the C++ runtime inside is hidden.
# Before 1.0 every minor version may change the ABI (0.2.0 grew
# skinffd_output, 0.3.0 and 0.4.0 skinffd_rig_options), so the soname
# carries it: libskinffd.so.0.4.
if(PROJECT_VERSION_MAJOR EQUAL 0)
  set(SKINFFD_C_SOVERSION "0.${PROJECT_VERSION_MINOR}")
else()
  set(SKINFFD_C_SOVERSION "${PROJECT_VERSION_MAJOR}")
endif()
add_library(skinffd_c SHARED skinffd_c.cpp)
add_library(skinffd::c ALIAS skinffd_c)
target_link_libraries(skinffd_c PRIVATE skinffd::rig_file skinffd::runtime)
target_include_directories(skinffd_c PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# The header's version macros are checked against the project's (skinffd_c.cpp).
target_compile_definitions(skinffd_c PRIVATE SKINFFD_BUILDING_C_API
  SKINFFD_PROJECT_VERSION_MAJOR=${PROJECT_VERSION_MAJOR} SKINFFD_PROJECT_VERSION_MINOR=${PROJECT_VERSION_MINOR}
  SKINFFD_PROJECT_VERSION_PATCH=${PROJECT_VERSION_PATCH})
set_target_properties(skinffd_c PROPERTIES
  OUTPUT_NAME skinffd EXPORT_NAME c
  VERSION ${PROJECT_VERSION} SOVERSION ${SKINFFD_C_SOVERSION}
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
# Nothing of the static libraries' C++ symbols leaks out of the .so, nor
# libstdc++'s template typeinfo (the version script keeps skinffd_* only).
target_link_options(skinffd_c PRIVATE -Wl,--exclude-libs,ALL
  -Wl,--version-script=${CMAKE_CURRENT_SOURCE_DIR}/skinffd_c.map)
set_target_properties(skinffd_c PROPERTIES LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/skinffd_c.map)
install(FILES include/skinffd/skinffd.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/skinffd COMPONENT runtime)
