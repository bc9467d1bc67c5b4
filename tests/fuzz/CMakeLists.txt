# SPDX-License-Identifier: MIT
# libFuzzer targets (configure with CXX=clang++ -DSKINFFD_FUZZ=ON; see
# tests/fuzz/README.md). Each links the library it attacks.
foreach(target rig_file_fuzz obj_fuzz gltf_fuzz manifest_fuzz gltf_animation_fuzz gltf_export_fuzz)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE skinffd::fitter skinffd::formats)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(${target} PRIVATE SKINFFD_FUZZ_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
endforeach()
