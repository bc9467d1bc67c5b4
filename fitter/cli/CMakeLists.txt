# The fit report and tables: the program's presentation of a FitResult, its
# own target so the tests check what the program prints.
add_library(skinffd_cli_report STATIC fit_report.cpp)
target_link_libraries(skinffd_cli_report PUBLIC skinffd::fitter PRIVATE nlohmann_json::nlohmann_json)

add_executable(skinffd skinffd_main.cpp
  cli_common.cpp
  examples_command.cpp
  export_command.cpp
)
target_link_libraries(skinffd PRIVATE skinffd_cli_report skinffd::fitter skinffd::formats CLI11::CLI11)
install(TARGETS skinffd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
