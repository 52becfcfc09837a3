# A project outside this tree that uses the installed fabmap (tests/install_consumer.sh).
cmake_minimum_required(VERSION 3.25)
project(fabmap_consumer LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(fabmap 0.1 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE fabmap::storage fabmap::client)
