add_executable(granular_cli
  granular/main.cpp
  granular/cmd_run.cpp
  granular/cmd_bench.cpp
  granular/cmd_info.cpp
  granular/cmd_replay.cpp
  granular/cmd_estimate.cpp
  granular/cmd_merge.cpp
  granular/cmd_fit.cpp
  granular/cmd_report.cpp
)
set_target_properties(granular_cli PROPERTIES OUTPUT_NAME granular)
target_link_libraries(granular_cli PRIVATE granular::granular granular::estimators granular::fit CLI11::CLI11 nlohmann_json::nlohmann_json)
# `granular bench` loads the shipped chute scene from the source tree when present.
target_compile_definitions(granular_cli PRIVATE GRANULAR_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
install(TARGETS granular_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
