# Statistical validation tests of your own, built against the installed
# granular package with its test helpers (granular/testing.hpp):
#   cmake -S . -B build -DCMAKE_PREFIX_PATH=/where/granular/is/installed
#   cmake --build build && ctest --test-dir build --output-on-failure
cmake_minimum_required(VERSION 3.25)
project(validation_test LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(granular 0.1 REQUIRED COMPONENTS testing)
enable_testing()
add_executable(validation_test validation_test.cpp)
target_link_libraries(validation_test PRIVATE granular::testing GTest::gtest_main)
# The scenes shipped with the package: <prefix>/share/granular/scenes
# (granular_DIR is <prefix>/lib/cmake/granular).
get_filename_component(GRANULAR_PREFIX "${granular_DIR}/../../.." ABSOLUTE)
target_compile_definitions(validation_test PRIVATE SCENE_DIR="${GRANULAR_PREFIX}/share/granular/scenes")
include(GoogleTest)
gtest_discover_tests(validation_test)
