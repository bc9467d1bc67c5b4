# SPDX-License-Identifier: MIT
# Cross-compiling for 64-bit ARM Linux with Debian's g++-aarch64-linux-gnu;
# tests run under qemu-user (Debian's qemu-user) with the arm64 libraries of
# Debian's multiarch packages (libc6:arm64 puts the arm64 loader at
# /lib/ld-linux-aarch64.so.1, so qemu needs no -L). Used by .ci/cross-aarch64.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64)
# Headers and architecture-independent packages (Eigen, nlohmann-json) come
# from /usr; libraries from /usr/lib/aarch64-linux-gnu.
set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu /usr)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE BOTH)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)
