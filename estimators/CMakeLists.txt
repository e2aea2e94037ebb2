# granular_estimators: observers that accumulate statistics from the engine's
# events (profiles, stress, collision-direction bias, energy, ...). They know
# no file format: granular::io writes and reads their named arrays.
# SHARED so that every estimator's self-registration (a static initialiser in
# its .cpp, GRANULAR_REGISTER_ESTIMATOR) runs whenever the library is loaded.
add_library(granular_estimators SHARED
  src/named_array.cpp
  src/blocking.cpp
  src/grid.cpp
  src/sums.cpp
  src/kinematics.cpp
  src/estimator.cpp
  src/registry.cpp
  src/plugin.cpp
  src/estimator_set.cpp
  src/event_log.cpp
  src/profiles.cpp
  src/fabric.cpp
  src/stress.cpp
  src/energy.cpp
  src/free_times.cpp
  src/free_times_merge.cpp
  src/free_times_results.cpp
  src/diffusion.cpp
  src/correlation.cpp
  src/planning.cpp
)
add_library(granular::estimators ALIAS granular_estimators)
target_include_directories(granular_estimators PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(granular_estimators
  PUBLIC granular::granular
  PRIVATE Eigen3::Eigen Boost::headers GSL::gsl nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
set_target_properties(granular_estimators PROPERTIES
  POSITION_INDEPENDENT_CODE ON
  EXPORT_NAME estimators)
# Nothing here relies on interposing the library's own functions; without this
# flag -fPIC forbids inlining them into the per-event path.
target_compile_options(granular_estimators PRIVATE -fno-semantic-interposition)

include(GNUInstallDirs)
install(TARGETS granular_estimators EXPORT granularTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/granular/estimators DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/granular)

# Cost per event of each estimator on the W = 50 chute (docs/performance.md).
if(GRANULAR_BUILD_TOOLS)
  add_executable(granular_estimators_bench bench/estimators_bench.cpp)
  target_link_libraries(granular_estimators_bench PRIVATE granular::estimators granular::io)
  target_compile_definitions(granular_estimators_bench PRIVATE GRANULAR_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
endif()

# What binning a free time costs: the free-times bins (LogAxis) against
# Boost.Histogram's axes and storages (Google Benchmark; docs/performance.md).
if(GRANULAR_BUILD_TOOLS)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(granular_histogram_bench bench/histogram_bench.cpp)
    target_link_libraries(granular_histogram_bench PRIVATE benchmark::benchmark Boost::headers)
  endif()
endif()
