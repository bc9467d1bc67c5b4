include(GoogleTest)

# Where the npm package gltf-validator is installed (.ci/setup installs it;
# tests/gltf_validator/validate.sh installs it on first use otherwise).
set(SKINFFD_NPM_PREFIX "${PROJECT_BINARY_DIR}/npm" CACHE PATH "npm prefix holding gltf-validator")

# Tests read the shared data at ../shared/data relative to the project root.
set(SKINFFD_SHARED_DATA "${PROJECT_SOURCE_DIR}/../shared/data")
set(SKINFFD_TEST_DATA "${CMAKE_CURRENT_SOURCE_DIR}/data")

function(skinffd_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE skinffd::fitter skinffd::formats GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    SKINFFD_SHARED_DATA="${SKINFFD_SHARED_DATA}"
    SKINFFD_TEST_DATA="${SKINFFD_TEST_DATA}"
    SKINFFD_CLI="$<TARGET_FILE:skinffd>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

skinffd_test(runtime_tests
  runtime_math_test.cpp
  lattice_ffd_test.cpp
  deformer_test.cpp
  kernel_levels_test.cpp
)
skinffd_test(formats_tests
  obj_mesh_test.cpp
  gltf_skin_test.cpp
  example_manifest_test.cpp
  rig_file_test.cpp
)
skinffd_test(fitter_tests
  weight_solver_test.cpp
  golden_section_test.cpp
  ffd_fit_test.cpp
  ffd_selection_test.cpp
)
skinffd_test(pipeline_tests
  pipeline_test.cpp
)
target_link_libraries(pipeline_tests PRIVATE skinffd_cli_report nlohmann_json::nlohmann_json)
target_link_libraries(formats_tests PRIVATE nlohmann_json::nlohmann_json)
skinffd_test(gltf_io_tests
  gltf_io_test.cpp
  sculpt_walk_test.cpp
)
target_link_libraries(gltf_io_tests PRIVATE nlohmann_json::nlohmann_json TinyGLTF::TinyGLTF)
target_compile_definitions(gltf_io_tests PRIVATE
  SKINFFD_GLTF_VALIDATE="${CMAKE_CURRENT_SOURCE_DIR}/gltf_validator/validate.sh"
  SKINFFD_NPM_PREFIX="${SKINFFD_NPM_PREFIX}")
add_dependencies(gltf_io_tests skinffd)
skinffd_test(hostile_inputs_tests hostile_inputs_test.cpp)
target_link_libraries(hostile_inputs_tests PRIVATE nlohmann_json::nlohmann_json)
add_dependencies(hostile_inputs_tests skinffd)

# The Cesium Man walk set's sculpt (tests/data/sculpt_walk.cpp,
# tests/data/make_cesium_walk.sh): a program, so the set can be regenerated
# without the test suite; gltf_io_tests runs it (sculpt_walk_test.cpp).
add_executable(skinffd_sculpt_walk data/sculpt_walk.cpp)
target_link_libraries(skinffd_sculpt_walk PRIVATE skinffd::formats skinffd::runtime)
target_compile_definitions(gltf_io_tests PRIVATE SKINFFD_SCULPT_WALK="$<TARGET_FILE:skinffd_sculpt_walk>")
add_dependencies(gltf_io_tests skinffd_sculpt_walk)
