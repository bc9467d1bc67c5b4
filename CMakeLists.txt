# SPDX-License-Identifier: MIT
cmake_minimum_required(VERSION 3.25)
project(skinffd VERSION 0.4.0 LANGUAGES CXX)

# Release by default: the runtime is a performance product and the fitter's
# least-squares solves are slow without optimisation.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(SKINFFD_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SKINFFD_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(SKINFFD_SANITIZE "Build everything with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(SKINFFD_FUZZ "Build the libFuzzer targets (clang only)" OFF)
# ThreadSanitizer, for the runtime's OpenMP loops (the vertex blocks, the
# crowd's instances): clang with LLVM's OpenMP, whose Archer tool tells TSan
# what libomp's barriers order (run with OMP_TOOL_LIBRARIES=libarcher.so;
# .ci/portability). With SKINFFD_RUNTIME_ONLY.
option(SKINFFD_TSAN "Build with ThreadSanitizer (clang, libomp + Archer)" OFF)
# The runtime alone: the runtime, the rig-file reader and the C API, needing
# the standard library (and OpenMP, below) and nothing else; no fitter, no
# tools, no tests.
option(SKINFFD_RUNTIME_ONLY "Build only the runtime, the rig-file reader and the C API" OFF)
# OpenMP threads the runtime's vertex loop above 16k vertices (2 threads:
# 1.9x one at 100k vertices, README). Off: the caller's thread runs it all,
# for engines with their own job system.
option(SKINFFD_OPENMP "Thread the runtime's vertex loop with OpenMP" ON)
# With the runtime alone, its own tests only, on request (they need GTest and
# Eigen's headers for the double-precision reference): what a cross-compiled
# target runs (.ci/portability).
option(SKINFFD_RUNTIME_TESTS "With SKINFFD_RUNTIME_ONLY: build the runtime's tests and the C API's test program" OFF)
if(SKINFFD_RUNTIME_ONLY)
  set(SKINFFD_BUILD_TESTS ${SKINFFD_RUNTIME_TESTS})
  set(SKINFFD_BUILD_BENCH OFF)
  set(SKINFFD_FUZZ OFF)
elseif(NOT SKINFFD_OPENMP)
  message(FATAL_ERROR "SKINFFD_OPENMP=OFF is for the runtime alone (SKINFFD_RUNTIME_ONLY=ON): the fitter needs OpenMP")
endif()
# The Python module (bindings/python): pybind11 and numpy from Debian. Not
# with the sanitizers, whose runtime a plain python3 cannot load.
option(SKINFFD_PYTHON "Build the Python module (pybind11)" ON)
if(SKINFFD_RUNTIME_ONLY OR SKINFFD_SANITIZE OR SKINFFD_FUZZ)
  set(SKINFFD_PYTHON OFF)
endif()
include(GNUInstallDirs)
# Every library position-independent: the C API's libskinffd.so and the
# Python module link them (the cost in the kernels is nil on x86-64).
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

add_compile_options(-Wall -Wextra)
if(SKINFFD_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(SKINFFD_TSAN)
  if(NOT SKINFFD_RUNTIME_ONLY OR NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "SKINFFD_TSAN needs SKINFFD_RUNTIME_ONLY=ON and clang (LLVM's OpenMP with Archer)")
  endif()
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()
if(SKINFFD_FUZZ)
  # Instrument every library for coverage; the fuzz targets add the driver.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

if(SKINFFD_OPENMP)
  find_package(OpenMP REQUIRED COMPONENTS CXX)
endif()
if(NOT SKINFFD_RUNTIME_ONLY)
  # The tools' dependencies, needed only for the tools.
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
  find_package(nlohmann_json 3.10 REQUIRED)
  find_package(TinyGLTF REQUIRED)
  find_package(CLI11 REQUIRED)
endif()

add_subdirectory(runtime)
add_subdirectory(formats)
add_subdirectory(bindings/c)
if(NOT SKINFFD_RUNTIME_ONLY)
  add_subdirectory(fitter)
endif()
if(SKINFFD_PYTHON)
  add_subdirectory(bindings/python)
endif()
include(cmake/install.cmake)

if(SKINFFD_BUILD_TESTS)
  if(SKINFFD_RUNTIME_ONLY)
    find_package(Eigen3 3.3 REQUIRED NO_MODULE)
  endif()
  find_package(GTest REQUIRED)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SKINFFD_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(SKINFFD_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
