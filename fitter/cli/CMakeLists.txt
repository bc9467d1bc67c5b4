# SPDX-License-Identifier: MIT
# The fit report and tables: the program's presentation of a FitResult, its
# own target so the tests check what the program prints.
add_library(skinffd_cli_report STATIC fit_report.cpp fit_report_html.cpp error_map.cpp)
target_link_libraries(skinffd_cli_report PUBLIC skinffd::fitter PRIVATE nlohmann_json::nlohmann_json)

# The fit subcommand and what every command shares, also linked by the
# Python binding (bindings/python).
add_library(skinffd_fit_command STATIC fit_command.cpp cli_common.cpp)
target_link_libraries(skinffd_fit_command PUBLIC skinffd_cli_report skinffd::fitter skinffd::formats CLI11::CLI11)

add_executable(skinffd skinffd_main.cpp
  examples_command.cpp
  export_command.cpp
)
target_compile_definitions(skinffd PRIVATE SKINFFD_VERSION="${PROJECT_VERSION}")
target_link_libraries(skinffd PRIVATE skinffd_fit_command skinffd_cli_report skinffd::fitter skinffd::formats CLI11::CLI11)
install(TARGETS skinffd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
