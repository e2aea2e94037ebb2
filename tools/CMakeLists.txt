add_executable(granular_cli
  granular/main.cpp
  granular/cmd_run.cpp
  granular/cmd_bench.cpp
  granular/cmd_info.cpp
  granular/cmd_replay.cpp
  granular/cmd_estimate.cpp
  granular/cmd_merge.cpp
  granular/cmd_fit.cpp
  granular/fit_output.cpp
  granular/cmd_report.cpp
  granular/cmd_tradeoff.cpp
  granular/process.cpp
  granular/interrupt.cpp
  granular/bounds.cpp
  granular/cmd_plan.cpp
  granular/cmd_ensemble.cpp
  granular/merging.cpp
  granular/task_pool.cpp
  granular/progress.cpp
)
set_target_properties(granular_cli PROPERTIES OUTPUT_NAME granular)
target_link_libraries(granular_cli PRIVATE granular::granular granular::io granular::estimators granular::fit CLI11::CLI11 nlohmann_json::nlohmann_json hdf5::hdf5)
# The sweep file is parsed with toml++ built as libgranular builds it, with
# checks that throw (libgranular/src/toml_checked.hpp, the only header used
# from there); Debian's libtomlplusplus.so is not linked.
target_include_directories(granular_cli PRIVATE ${PROJECT_SOURCE_DIR}/libgranular/src
  $<TARGET_PROPERTY:tomlplusplus::tomlplusplus,INTERFACE_INCLUDE_DIRECTORIES>)
# Ensembles and sweeps spread their replicas over MPI ranks when MPI is found
# (Debian: libopenmpi-dev); without it they run in one process (docs/scaling.md).
if(GRANULAR_WITH_MPI)
  target_link_libraries(granular_cli PRIVATE MPI::MPI_C)
  target_compile_definitions(granular_cli PRIVATE GRANULAR_WITH_MPI=1)
endif()
# `granular bench` loads the shipped chute scene from the source tree when present.
target_compile_definitions(granular_cli PRIVATE GRANULAR_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
install(TARGETS granular_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# `granular report` runs tools/report/report.py: from the source tree in a build,
# from <prefix>/share/granular when installed (with the paper's reference values).
target_compile_definitions(granular_cli PRIVATE GRANULAR_REPORT_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/report/report.py")
install(PROGRAMS report/report.py report/tradeoff.py report/sweep.py DESTINATION ${CMAKE_INSTALL_DATADIR}/granular)
# `granular tradeoff` draws its figure with tools/report/tradeoff.py (found the same way).
target_compile_definitions(granular_cli PRIVATE GRANULAR_SCRIPT_DIR="${CMAKE_CURRENT_SOURCE_DIR}/report")
install(FILES ${PROJECT_SOURCE_DIR}/data/reference/denniston-li-1999.toml
              ${PROJECT_SOURCE_DIR}/data/reference/denniston-li-1999-curves.toml DESTINATION ${CMAKE_INSTALL_DATADIR}/granular)
