# SPDX-License-Identifier: MIT
# The rig file: runtime + standard library only, so a game links
# skinffd::runtime and skinffd::rig_file and nothing else (the atomic,
# fsynced writer is POSIX: it is the tools', below).
add_library(skinffd_rig_file STATIC
  rig_file.cpp
  crc32.cpp
  file_read.cpp
)
add_library(skinffd::rig_file ALIAS skinffd_rig_file)
target_link_libraries(skinffd_rig_file PUBLIC skinffd::deformer)
set_target_properties(skinffd_rig_file PROPERTIES EXPORT_NAME rig_file)
# skinffd::runtime is what an engine links: the deformer and the reader, as
# the installed package's skinffd::runtime (cmake/install.cmake exports it).
add_library(skinffd_runtime_package INTERFACE)
target_link_libraries(skinffd_runtime_package INTERFACE skinffd_runtime skinffd_rig_file)
set_target_properties(skinffd_runtime_package PROPERTIES EXPORT_NAME runtime)
add_library(skinffd::runtime ALIAS skinffd_runtime_package)
install(FILES rig_file.h file_read.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/skinffd/formats COMPONENT runtime)

if(SKINFFD_RUNTIME_ONLY)
  return()
endif()

# Interchange formats for the tools: manifest, glTF, OBJ.
add_library(skinffd_formats STATIC
  atomic_file.cpp
  obj_mesh.cpp
  gltf_document.cpp
  json_text.cpp
  gltf_skin.cpp
  example_manifest.cpp
  gltf_animation.cpp
  example_set_writer.cpp
  gltf_export.cpp
)
add_library(skinffd::formats ALIAS skinffd_formats)
target_link_libraries(skinffd_formats
  PUBLIC skinffd::rig_file
  PRIVATE TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json)
# Installed for the tools component, whose headers keep the tree's spelling
# ("formats/example_set.h") under include/skinffd.
target_include_directories(skinffd_formats INTERFACE $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/skinffd>)
set_target_properties(skinffd_formats PROPERTIES EXPORT_NAME formats)
install(FILES atomic_file.h example_manifest.h example_set.h example_set_writer.h gltf_animation.h gltf_export.h
  gltf_skin.h obj_mesh.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/skinffd/formats COMPONENT tools)
