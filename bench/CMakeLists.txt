# Micro-benchmarks of the engine's pieces (Google Benchmark). They include the
# engine's private headers (libgranular/src) and need no engine library.
find_package(benchmark QUIET)
if(benchmark_FOUND)
  add_executable(granular_engine_micro_bench engine_micro_bench.cpp)
  target_include_directories(granular_engine_micro_bench PRIVATE ${PROJECT_SOURCE_DIR}/libgranular/src)
  target_link_libraries(granular_engine_micro_bench PRIVATE granular::granular benchmark::benchmark)
else()
  message(STATUS "Google Benchmark not found: granular_engine_micro_bench is not built (libbenchmark-dev)")
endif()

# The long-run energy drift under each impulse rule (docs/extremes.md).
add_executable(granular_energy_drift energy_drift.cpp)
target_compile_definitions(granular_energy_drift PRIVATE GRANULAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(granular_energy_drift PRIVATE granular::granular)

# The replica calibration of the error bars at any size (docs/validation.md).
add_executable(granular_calibration_study calibration_study.cpp)
target_link_libraries(granular_calibration_study PRIVATE granular::granular granular::estimators GSL::gsl)
target_compile_definitions(granular_calibration_study PRIVATE GRANULAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
