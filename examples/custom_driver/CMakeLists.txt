# A driver of your own, built against the installed granular package:
#   cmake -S . -B build -DCMAKE_PREFIX_PATH=/where/granular/is/installed
cmake_minimum_required(VERSION 3.25)
project(custom_driver LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(granular 0.1 REQUIRED)
add_executable(custom_driver main.cpp)
target_link_libraries(custom_driver PRIVATE granular::granular)
