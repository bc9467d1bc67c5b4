# The rig file: runtime + standard library only, so a game links
# skinffd::runtime and skinffd::rig_file and nothing else.
add_library(skinffd_rig_file STATIC
  rig_file.cpp
  crc32.cpp
  atomic_file.cpp
)
add_library(skinffd::rig_file ALIAS skinffd_rig_file)
target_link_libraries(skinffd_rig_file PUBLIC skinffd::runtime)

# Interchange formats for the tools: manifest, glTF, OBJ.
add_library(skinffd_formats STATIC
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
