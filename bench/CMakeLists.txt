add_executable(skinffd_bench evaluator_bench.cpp)
target_include_directories(skinffd_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(skinffd_bench PRIVATE skinffd::fitter benchmark::benchmark)
