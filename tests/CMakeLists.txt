include(GoogleTest)

# One helper builds every test binary. LABELS lets ctest -L select groups
# (unit, physics, slow).
function(granular_test name)
  cmake_parse_arguments(T "" "LABEL;TIMEOUT" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE granular::granular granular::io GTest::gtest_main GSL::gsl ${T_LIBS})
  target_compile_definitions(${name} PRIVATE
    GRANULAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    GRANULAR_BINARY_DIR="${PROJECT_BINARY_DIR}")
  if(NOT T_LABEL)
    set(T_LABEL unit)
  endif()
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 600)
  endif()
  gtest_discover_tests(${name} PROPERTIES LABELS ${T_LABEL} TIMEOUT ${T_TIMEOUT}
                       DISCOVERY_TIMEOUT 60)
endfunction()

granular_test(scene_test SOURCES scene_test.cpp)
granular_test(engine_edge_test SOURCES engine_edge_test.cpp)
# The cell lists' two storages (engine_core.hpp, a private header).
granular_test(cells_test SOURCES cells_test.cpp LIBS hdf5::hdf5)
target_include_directories(cells_test PRIVATE ${PROJECT_SOURCE_DIR}/libgranular/src)
# The event queues: the calendar queue pops in the 4-ary heap's order (event_queue.hpp, a private header).
granular_test(event_queue_test SOURCES event_queue_test.cpp)
target_include_directories(event_queue_test PRIVATE ${PROJECT_SOURCE_DIR}/libgranular/src)
# The cells' Z order and the tie rank: the same bits in either order (engine_core.hpp, a private header).
granular_test(cell_order_test SOURCES cell_order_test.cpp)
target_include_directories(cell_order_test PRIVATE ${PROJECT_SOURCE_DIR}/libgranular/src)
# The allocator of large arrays: 2 MB-aligned, advised onto huge pages (granular/large_pages.hpp).
granular_test(large_pages_test SOURCES large_pages_test.cpp)
# The pair-scan kernels agree to the bit (pair_scan.hpp, a private header).
granular_test(pair_scan_test SOURCES pair_scan_test.cpp)
target_include_directories(pair_scan_test PRIVATE ${PROJECT_SOURCE_DIR}/libgranular/src)
if(TARGET granular_cli)  # the `granular` command, run end to end
  granular_test(ensemble_test SOURCES ensemble_test.cpp LIBS granular::estimators granular::io nlohmann_json::nlohmann_json)
  add_dependencies(ensemble_test granular_cli)
  granular_test(cli_test SOURCES cli_test.cpp)
  target_link_libraries(cli_test PRIVATE nlohmann_json::nlohmann_json)
  add_dependencies(cli_test granular_cli)
  # Event streams (docs/format.md): record, read, replay, kill, damage; runs
  # `granular` and /usr/bin/python3 tests/read_stream.py.
  granular_test(stream_test SOURCES stream_writer_test.cpp stream_reader_test.cpp stream_replay_test.cpp
                stream_test_util.cpp)
  target_link_libraries(stream_test PRIVATE nlohmann_json::nlohmann_json hdf5::hdf5)
  add_dependencies(stream_test granular_cli)
  # Full disks (a 64 KiB tmpfs; skipped where it cannot be mounted), signals,
  # bounds and strict numbers (docs/reliability.md).
  granular_test(reliability_test SOURCES reliability_test.cpp)
  target_link_libraries(reliability_test PRIVATE nlohmann_json::nlohmann_json)
  add_dependencies(reliability_test granular_cli)
  # Self-describing files and the kind of file every command names (docs/format.md).
  granular_test(results_format_test SOURCES results_format_test.cpp LIBS granular::estimators hdf5::hdf5)
  add_dependencies(results_format_test granular_cli)
endif()

# The validation-test helpers (granular/testing.hpp, docs/testing.md).
granular_test(testing_helpers_test SOURCES testing_helpers_test.cpp LIBS granular::testing)
# Integrity of checkpoints, restored states and results files (docs/format.md).
granular_test(io_integrity_test SOURCES io_integrity_test.cpp LIBS granular::estimators hdf5::hdf5)

# Physics validation of the engine (docs/validation-engine.md).
granular_test(collision_rule_test SOURCES collision_rule_test.cpp LABEL physics TIMEOUT 900)
granular_test(elastic_gas_test SOURCES elastic_gas_test.cpp LIBS granular::testing LABEL physics TIMEOUT 900)
granular_test(haff_test SOURCES haff_test.cpp LIBS granular::testing LABEL physics TIMEOUT 900)
granular_test(chute_test SOURCES chute_test.cpp LIBS granular::testing LABEL physics TIMEOUT 900)
# restart_test writes a non-checkpoint HDF5 file itself, hence hdf5.
granular_test(restart_test SOURCES restart_test.cpp LIBS hdf5::hdf5 LABEL physics TIMEOUT 900)
# init.kind = "compress": dense states, jamming densities, box and chute, keys, `granular run`'s summary.
granular_test(compress_test SOURCES compress_test.cpp LIBS nlohmann_json::nlohmann_json LABEL physics)
if(TARGET granular_cli)
  add_dependencies(compress_test granular_cli)
endif()
# The edges of the scene space (docs/extremes.md): stalls, limits, injection
# waits, the lattice, long-run precision.
granular_test(extremes_test SOURCES extremes_test.cpp LABEL physics TIMEOUT 900)
# Resting grains (docs/physics.md "Grains at rest"): piles come to rest, wake,
# carry their weight (a force balance solved with Eigen), and restart
# bit-identically; runs `granular run --until-rest`.
granular_test(rest_test SOURCES rest_test.cpp LIBS Eigen3::Eigen LABEL physics)
if(TARGET granular_cli)
  add_dependencies(rest_test granular_cli)
endif()
# Resting grains seen by observers and estimators, recorded in streams and
# replayed; runs `granular run --estimators --record` and `granular estimate`.
granular_test(rest_observer_test SOURCES rest_observer_test.cpp stream_test_util.cpp LIBS granular::estimators LABEL physics)
if(TARGET granular_cli)
  add_dependencies(rest_observer_test granular_cli)
endif()

# Estimators: the framework, the conformance suite run on every
# registered estimator, and the physics checks (docs/estimators.md).
granular_test(estimator_blocking_test SOURCES estimator_blocking_test.cpp LIBS granular::estimators)
granular_test(estimator_conformance_test SOURCES estimator_conformance_test.cpp LIBS granular::estimators)
granular_test(estimator_configs_test SOURCES estimator_configs_test.cpp LIBS granular::estimators)
granular_test(estimator_momentum_test SOURCES estimator_momentum_test.cpp LIBS granular::estimators LABEL physics TIMEOUT 900)

# Fits: power laws and conductivity on synthetic data with known
# answers (docs/fits.md).
granular_test(fit_powerlaw_test SOURCES fit_powerlaw_test.cpp LABEL physics)
target_link_libraries(fit_powerlaw_test PRIVATE granular::fit)
granular_test(fit_conductivity_test SOURCES fit_conductivity_test.cpp LABEL physics)
target_link_libraries(fit_conductivity_test PRIVATE granular::fit)
granular_test(estimator_stress_test SOURCES estimator_stress_test.cpp LIBS granular::estimators LABEL physics TIMEOUT 900)
granular_test(estimator_chute_test SOURCES estimator_chute_test.cpp LIBS granular::estimators LABEL physics TIMEOUT 900)
if(TARGET granular_cli)
  granular_test(estimator_cli_test SOURCES estimator_cli_test.cpp LIBS granular::estimators)
  add_dependencies(estimator_cli_test granular_cli)
endif()
# Plug-in estimators in the command (docs/estimators.md, "Plug-ins"): the
# example plug-in built here, and a library that registers nothing.
if(TARGET granular_cli)
  add_library(test_estimator_plugin MODULE ${PROJECT_SOURCE_DIR}/examples/estimator_plugin/sieve_impact.cpp)
  target_link_libraries(test_estimator_plugin PRIVATE granular::estimators)
  granular_test(plugin_test SOURCES plugin_test.cpp LIBS granular::estimators)
  add_dependencies(plugin_test granular_cli test_estimator_plugin)
  target_compile_definitions(plugin_test PRIVATE GRANULAR_PLUGIN_FILE="$<TARGET_FILE:test_estimator_plugin>"
                                                 GRANULAR_NOT_A_PLUGIN="$<TARGET_FILE:granular_fit>")
endif()
# Estimators and fits from the command line (docs/estimators.md, docs/fits.md).
granular_test(estimator_free_times_test SOURCES estimator_free_times_test.cpp LIBS granular::estimators LABEL physics TIMEOUT 900)
granular_test(estimator_histogram_test SOURCES estimator_histogram_test.cpp LIBS Boost::headers)
granular_test(estimator_diffusion_test SOURCES estimator_diffusion_test.cpp LIBS granular::estimators LABEL physics TIMEOUT 900)
granular_test(estimator_correlation_test SOURCES estimator_correlation_test.cpp LIBS granular::estimators LABEL physics TIMEOUT 900)
# How long to run (planning.hpp) and whether the error bars are honest: a small chute's
# short run predicts a 4x longer one; replicas' spread against their errors (docs/validation.md).
granular_test(estimator_planning_test SOURCES estimator_planning_test.cpp LIBS granular::estimators LABEL physics)
if(TARGET granular_cli)
  granular_test(fit_cli_test SOURCES fit_cli_test.cpp LIBS granular::estimators granular::fit nlohmann_json::nlohmann_json hdf5::hdf5)
  add_dependencies(fit_cli_test granular_cli)
  # Not a test: writes the 10^7-flight file that times `granular fit` (docs/fits.md).
  add_executable(fit_bench_file fit_bench_file.cpp)
  target_link_libraries(fit_bench_file PRIVATE hdf5::hdf5)
  # `granular report` and tools/reproduce.sh --quick (docs/reproduce.md).
  granular_test(report_test SOURCES report_test.cpp LIBS nlohmann_json::nlohmann_json LABEL slow TIMEOUT 1200)
  add_dependencies(report_test granular_cli)
  # The report's error bars on synthetic results files (docs/reproduce.md "Table entries").
  granular_test(report_errors_test SOURCES report_errors_test.cpp LIBS nlohmann_json::nlohmann_json hdf5::hdf5)
  add_dependencies(report_errors_test granular_cli)
endif()
