# SPDX-License-Identifier: MIT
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

# The runtime's tests link the runtime alone (their rigs come from
# runtime_rigs.h, not the fitter; Eigen, header-only, is the double-precision
# reference), so the runtime is tested as an engine gets it, and on a
# cross-compiled target without the fitter's libraries (.ci/portability).
add_executable(runtime_tests
  runtime_math_test.cpp
  lattice_ffd_test.cpp
  deformer_test.cpp
  kernel_levels_test.cpp
  vertex_order_test.cpp
)
target_link_libraries(runtime_tests PRIVATE skinffd::deformer Eigen3::Eigen GTest::gtest_main)
gtest_discover_tests(runtime_tests DISCOVERY_TIMEOUT 60)

# The C API from C programs (compiled as C99), in the tree so the sanitizer
# build checks them too: tests/consumer/pose_rig.c poses a twist-arm rig the
# fixture fits and must give `skinffd eval`'s mesh; tests/consumer/
# pose_paths.c checks the pose entries, the rest data and the crowd against
# each other and against hand computations on Cesium Man (the tests CApi.*
# below; on aarch64, .ci/portability runs both on rigs the host fitted).
enable_language(C)
add_executable(c_api_test consumer/pose_rig.c)
set_target_properties(c_api_test PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(c_api_test PRIVATE -pedantic)
target_link_libraries(c_api_test PRIVATE skinffd::c m)
set(SKINFFD_C_API_WORK "${CMAKE_CURRENT_BINARY_DIR}/c_api")
add_executable(c_api_paths_test consumer/pose_paths.c)
set_target_properties(c_api_paths_test PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(c_api_paths_test PRIVATE -pedantic)
target_link_libraries(c_api_paths_test PRIVATE skinffd::c m)
if(SKINFFD_RUNTIME_ONLY)
  return()  # the runtime's tests alone (SKINFFD_RUNTIME_TESTS)
endif()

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

# The C API's tests (c_api_test and c_api_paths_test above).
add_test(NAME CApi.FitAndEvalTheTwistArm COMMAND bash -c
  "rm -rf '${SKINFFD_C_API_WORK}' && mkdir -p '${SKINFFD_C_API_WORK}' && \
   '$<TARGET_FILE:skinffd>' fit '${SKINFFD_SHARED_DATA}/twist-arm/examples.json' -o '${SKINFFD_C_API_WORK}/arm.rig' \
     --ffd-model table --lattice 1x3x1 --lattice-basis bspline --ffd-smoothness 0 --refine 0 >/dev/null && \
   '$<TARGET_FILE:skinffd>' eval '${SKINFFD_C_API_WORK}/arm.rig' \
     --examples '${SKINFFD_SHARED_DATA}/twist-arm/examples.json' --out-dir '${SKINFFD_C_API_WORK}/eval' >/dev/null")
set_tests_properties(CApi.FitAndEvalTheTwistArm PROPERTIES FIXTURES_SETUP c_api_rig)
add_test(NAME CApi.PoseTheTwistArmFromC COMMAND bash -c
  "for a in 0 15 50 85 100; do n=$(printf twist_%03d $a); \
     '$<TARGET_FILE:c_api_test>' '${SKINFFD_C_API_WORK}/arm.rig' forearm 0 $a 0 '${SKINFFD_C_API_WORK}/c_'$n.obj && \
     python3 '${CMAKE_CURRENT_SOURCE_DIR}/consumer/compare_obj.py' '${SKINFFD_C_API_WORK}/eval/'$n.obj \
       '${SKINFFD_C_API_WORK}/c_'$n.obj 1e-6 || exit 1; done")
set_tests_properties(CApi.PoseTheTwistArmFromC PROPERTIES FIXTURES_REQUIRED c_api_rig)
# The shared library exports the header's functions and nothing else: every
# SKINFFD_API declaration, by name, and no other defined dynamic symbol.
add_test(NAME CApi.ExportsTheHeadersFunctionsOnly COMMAND bash -c
  "set -o pipefail; \
   declared=$(sed -n 's/^SKINFFD_API[^(]*[ *]\\(skinffd_[a-z0-9_]*\\)(.*/\\1/p' \
     '${PROJECT_SOURCE_DIR}/bindings/c/include/skinffd/skinffd.h' | sort) && \
   exported=$(nm -D --defined-only '$<TARGET_FILE:skinffd_c>' | awk '{print $3}' | sort) && \
   [ -n \"$declared\" ] && diff <(echo \"$declared\") <(echo \"$exported\")")
# The pose entries against each other and the header's conventions, on a rig
# whose rest rotations are not the identity: Cesium Man's sculpted walk
# (tests/data/make_cesium_walk.sh's steps) with a 1x1x1 lattice of
# correctives per joint region (so ordering its vertices by driver set, check
# 9, moves them).
# The set-up's output goes to a log, shown if a step fails.
add_test(NAME CApi.PosePathsAgreeOnCesiumMan COMMAND bash -c
  "w='${CMAKE_CURRENT_BINARY_DIR}/c_api_paths' && rm -rf \"$w\" && mkdir -p \"$w\" && \
   step() { \"$@\" >>\"$w/log\" 2>&1 || { cat \"$w/log\"; exit 1; }; } && \
   step '$<TARGET_FILE:skinffd>' examples --from-gltf '${SKINFFD_SHARED_DATA}/khronos/cesium_man.gltf' --frames 16 \
     --holdout 8 -o \"$w/walk\" && step '$<TARGET_FILE:skinffd_sculpt_walk>' \"$w/walk\" && \
   step '$<TARGET_FILE:skinffd>' fit \"$w/walk/examples.json\" -o \"$w/walk.rig\" --ffd-layout regions --lattice 1x1x1 \
     --lattice-basis bernstein --ffd-model linear --ffd-smoothness 0 --refine 0 && \
   '$<TARGET_FILE:c_api_paths_test>' \"$w/walk.rig\"")

# The runtime benchmark's FittedRig rows on the twist-arm rig above
# (tests/bench/fitted_rig_rows.sh): they run, and bench_table.py rates them.
if(SKINFFD_BUILD_BENCH)
  add_test(NAME Bench.FittedRigRowsRunOnARigFile COMMAND bash "${CMAKE_CURRENT_SOURCE_DIR}/bench/fitted_rig_rows.sh"
    "$<TARGET_FILE:skinffd_bench>" "${PROJECT_SOURCE_DIR}/bench/bench_table.py" "${SKINFFD_C_API_WORK}/arm.rig"
    "${CMAKE_CURRENT_BINARY_DIR}/bench")
  set_tests_properties(Bench.FittedRigRowsRunOnARigFile PROPERTIES FIXTURES_REQUIRED c_api_rig)
endif()

# The installed package, consumed by projects outside the tree
# (tests/consumer/run.sh). Not under the sanitizers: the consumers are built
# without them.
if(NOT SKINFFD_SANITIZE AND NOT SKINFFD_FUZZ)
  add_test(NAME Install.ConsumerProjectsMatchEval COMMAND bash "${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.sh"
    "${PROJECT_SOURCE_DIR}" "${PROJECT_BINARY_DIR}" "${CMAKE_CURRENT_BINARY_DIR}/consumer" "${SKINFFD_SHARED_DATA}")
  set_tests_properties(Install.ConsumerProjectsMatchEval PROPERTIES TIMEOUT 900)
endif()

# Blender's own glTF importer plays the export as `skinffd eval` gives it
# (tests/blender/run.sh; `.ci/setup --tests` installs Debian's blender and
# chromium). They write the pictures in docs/ (see docs/README.md).
# Not under the sanitizers: it tests the file, not the fitter's memory.
if(NOT SKINFFD_SANITIZE AND NOT SKINFFD_FUZZ)
  add_test(NAME Blender.ImportPlaysAsEval COMMAND bash "${CMAKE_CURRENT_SOURCE_DIR}/blender/run.sh"
    "$<TARGET_FILE:skinffd>" "${SKINFFD_SHARED_DATA}" "${CMAKE_CURRENT_SOURCE_DIR}/data"
    "${CMAKE_CURRENT_BINARY_DIR}/blender")
  set_tests_properties(Blender.ImportPlaysAsEval PROPERTIES TIMEOUT 600)
  # The HTML report in headless Chromium (tests/report/run.sh).
  add_test(NAME Report.HtmlRendersInChromium COMMAND bash "${CMAKE_CURRENT_SOURCE_DIR}/report/run.sh"
    "$<TARGET_FILE:skinffd>" "${CMAKE_CURRENT_SOURCE_DIR}/data" "${CMAKE_CURRENT_BINARY_DIR}/report")
  set_tests_properties(Report.HtmlRendersInChromium PROPERTIES TIMEOUT 600)
endif()

# What an engine takes (runtime, rig-file reader, C API) includes the C++
# standard library, OpenMP and intrinsics only, and none of the tools' headers.
add_test(NAME Dependencies.EngineIncludesTheStandardLibraryOnly
  COMMAND python3 "${CMAKE_CURRENT_SOURCE_DIR}/dependencies/check_engine_includes.py" "${PROJECT_SOURCE_DIR}")

# The rig file against docs/rig-file.md: a reader and evaluator written from
# the spec alone (standard-library Python) against `skinffd eval`.
add_test(NAME RigSpec.IndependentReaderAgreesWithEval
  COMMAND python3 "${CMAKE_CURRENT_SOURCE_DIR}/rig_spec/check_rig.py" "$<TARGET_FILE:skinffd>"
    "${CMAKE_CURRENT_BINARY_DIR}/rig_spec_work")
set_tests_properties(RigSpec.IndependentReaderAgreesWithEval PROPERTIES TIMEOUT 600
  ENVIRONMENT "SKINFFD_SHARED_DATA=${SKINFFD_SHARED_DATA};PYTHONDONTWRITEBYTECODE=1")

# The Python module (bindings/python) with Debian's python3 and numpy.
if(SKINFFD_PYTHON)
  add_test(NAME Python.Bindings COMMAND ${SKINFFD_PYTHON_EXECUTABLE} -m unittest -v test_bindings
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(Python.Bindings PROPERTIES ENVIRONMENT
    "PYTHONPATH=$<TARGET_FILE_DIR:skinffd_python>;SKINFFD_CLI=$<TARGET_FILE:skinffd>;SKINFFD_SHARED_DATA=${SKINFFD_SHARED_DATA};PYTHONDONTWRITEBYTECODE=1")
endif()
