add_executable(skinffd skinffd_main.cpp
  cli_common.cpp
  examples_command.cpp
  export_command.cpp
)
target_link_libraries(skinffd PRIVATE skinffd::fitter skinffd::formats CLI11::CLI11)
