# SPDX-License-Identifier: MIT
add_executable(skinffd_bench evaluator_bench.cpp)
target_include_directories(skinffd_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)
# The runtime benchmark links the runtime and the rig-file reader alone (its
# rigs: tests/runtime_rigs.h, or a fitted rig file, SKINFFD_BENCH_RIG).
target_link_libraries(skinffd_bench PRIVATE skinffd::runtime skinffd::rig_file benchmark::benchmark)
add_executable(skinffd_weight_bench weight_solver_bench.cpp)
target_link_libraries(skinffd_weight_bench PRIVATE skinffd::fitter benchmark::benchmark)
add_executable(skinffd_ffd_bench ffd_fit_bench.cpp)
target_include_directories(skinffd_ffd_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(skinffd_ffd_bench PRIVATE skinffd::fitter skinffd_fit_command benchmark::benchmark)
target_compile_definitions(skinffd_ffd_bench PRIVATE SKINFFD_SHARED_DATA="${PROJECT_SOURCE_DIR}/../shared/data"
  SKINFFD_TEST_DATA="${PROJECT_SOURCE_DIR}/tests/data")
