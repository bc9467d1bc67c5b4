add_executable(skinffd skinffd_main.cpp)
target_link_libraries(skinffd PRIVATE skinffd::fitter skinffd::formats CLI11::CLI11)
