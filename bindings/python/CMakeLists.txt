# SPDX-License-Identifier: MIT
# The Python module `skinffd` (Debian's pybind11-dev and python3-numpy, for
# Debian's /usr/bin/python3 unless PYTHON_EXECUTABLE says otherwise).
if(NOT DEFINED PYTHON_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(PYTHON_EXECUTABLE /usr/bin/python3)
endif()
find_package(pybind11 2.6 CONFIG REQUIRED)
# NO_EXTRAS: no link-time optimisation (slow to link, nothing measured to gain).
pybind11_add_module(skinffd_python NO_EXTRAS skinffd_python.cpp)
set_target_properties(skinffd_python PROPERTIES OUTPUT_NAME skinffd)
target_link_libraries(skinffd_python PRIVATE skinffd_fit_command skinffd::fitter skinffd::formats)
# Installed into the prefix's site-packages-style folder; point PYTHONPATH
# at it (README).
install(TARGETS skinffd_python LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/python3/dist-packages COMPONENT tools)
# The interpreter the module is built for, for the test (tests/CMakeLists.txt).
set(SKINFFD_PYTHON_EXECUTABLE ${PYTHON_EXECUTABLE} CACHE INTERNAL "python3 the module is built for")
