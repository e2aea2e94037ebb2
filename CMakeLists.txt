cmake_minimum_required(VERSION 3.25)
# C is enabled because find_package(HDF5 COMPONENTS C) try-compiles C.
project(granular VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(GRANULAR_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(GRANULAR_BUILD_TESTS "Build the test suite" ON)
option(GRANULAR_BUILD_TOOLS "Build the granular command" ON)
option(GRANULAR_NATIVE "Optimise for the build machine (-march=native)" OFF)
set(GRANULAR_MPI AUTO CACHE STRING "Ensembles and sweeps over MPI ranks: AUTO (when MPI is found), ON, OFF")

add_compile_options(-Wall -Wextra)
if(GRANULAR_NATIVE)
  add_compile_options(-march=native)
endif()
if(GRANULAR_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
# libFuzzer targets in tests/fuzz (clang): everything instrumented for
# coverage, ASan and UBSan; run-tests.sh builds the sanitizer tests and the
# fuzzers from one such tree, build-san/.
option(GRANULAR_FUZZ "Build the libFuzzer targets (clang only)" OFF)
if(GRANULAR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "GRANULAR_FUZZ=ON needs clang (configure with CXX=clang++ CC=clang)")
  endif()
  # Third-party code left uninstrumented, with the reason: tests/fuzz/sanitize-ignore.txt.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined
                      -fsanitize-ignorelist=${CMAKE_SOURCE_DIR}/tests/fuzz/sanitize-ignore.txt)
  add_link_options(-fsanitize=address,undefined)
endif()

include(GNUInstallDirs)
# Relative RPATHs: the installed command finds its libraries beside it at any
# prefix (bin/../lib), and the libraries find each other ($ORIGIN).
file(RELATIVE_PATH GRANULAR_BIN_TO_LIB "/${CMAKE_INSTALL_BINDIR}" "/${CMAKE_INSTALL_LIBDIR}")
set(CMAKE_INSTALL_RPATH "$ORIGIN/${GRANULAR_BIN_TO_LIB};$ORIGIN")
list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(GSL REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(Ceres REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
set(GRANULAR_WITH_MPI OFF)
if(NOT GRANULAR_MPI STREQUAL "OFF")
  if(GRANULAR_MPI STREQUAL "ON")
    find_package(MPI REQUIRED COMPONENTS C)
  else()
    find_package(MPI QUIET COMPONENTS C)
  endif()
  if(MPI_C_FOUND)
    set(GRANULAR_WITH_MPI ON)
  endif()
endif()
message(STATUS "granular: ensembles over MPI: ${GRANULAR_WITH_MPI}")

add_subdirectory(libgranular)
add_subdirectory(estimators)
add_subdirectory(estimators/fit)
add_subdirectory(libgranular/io)
if(GRANULAR_BUILD_TOOLS)
  add_subdirectory(tools)
  add_subdirectory(bench)
endif()
# granular::testing (GoogleTest assertions for validation tests) needs GTest;
# the test suite needs granular::testing.
if(GRANULAR_BUILD_TESTS)
  find_package(GTest REQUIRED)
else()
  find_package(GTest QUIET)
endif()
if(GTest_FOUND)
  add_subdirectory(testing)
endif()
if(GRANULAR_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(GRANULAR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# --- installed CMake package: find_package(granular) -> granular::granular ---
include(CMakePackageConfigHelpers)
include(GNUInstallDirs)
install(EXPORT granularTargets NAMESPACE granular::
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/granular)
configure_package_config_file(cmake/granularConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/granularConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/granular)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/granularConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/granularConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/granularConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/granular)
install(DIRECTORY data/scenes DESTINATION ${CMAKE_INSTALL_DATADIR}/granular)
