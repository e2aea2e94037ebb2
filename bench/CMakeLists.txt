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
