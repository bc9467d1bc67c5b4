# SPDX-License-Identifier: MIT
# A project outside the tree that uses the installed skinffd the way an
# engine would: find_package, link skinffd::runtime (C++) and skinffd::c (C).
# tests/consumer/run.sh configures it against a fresh `cmake --install`.
cmake_minimum_required(VERSION 3.25)
project(skinffd_consumer LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(skinffd 0.4 REQUIRED)

add_executable(pose_rig pose_rig.cpp)
target_compile_options(pose_rig PRIVATE -Wall -Wextra -Werror)
target_link_libraries(pose_rig PRIVATE skinffd::runtime)

add_executable(pose_rig_c pose_rig.c)
set_target_properties(pose_rig_c PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(pose_rig_c PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries(pose_rig_c PRIVATE skinffd::c m)

# The tools' components, where the install has them (a full build's).
option(SKINFFD_CONSUMER_FITTER "Also build against the fitter component" OFF)
if(SKINFFD_CONSUMER_FITTER)
  find_package(skinffd 0.4 REQUIRED COMPONENTS fitter)
  add_executable(measure_rig measure_rig.cpp)
  target_compile_options(measure_rig PRIVATE -Wall -Wextra -Werror)
  target_link_libraries(measure_rig PRIVATE skinffd::fitter)
endif()
