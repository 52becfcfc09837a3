add_executable(fabmap main.cpp)
target_link_libraries(fabmap PRIVATE fabmap_engine spdlog::spdlog CLI11::CLI11)
