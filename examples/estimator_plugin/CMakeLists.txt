# An estimator of your own as a plug-in of the `granular` command, built
# against the installed granular package:
#   cmake -S . -B build -DCMAKE_PREFIX_PATH=/where/granular/is/installed
#   cmake --build build
#   granular run SCENE --plugin build/libsieve_impact.so --estimators sieve-impact --out r.h5
cmake_minimum_required(VERSION 3.25)
project(estimator_plugin LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(granular 0.1 REQUIRED)
# MODULE: a library to dlopen, never linked into a program. It links
# granular::estimators (the Estimator base, the registry); at load time these
# resolve to the libraries the `granular` command already has loaded.
add_library(sieve_impact MODULE sieve_impact.cpp)
target_link_libraries(sieve_impact PRIVATE granular::estimators)
