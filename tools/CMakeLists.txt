add_executable(granular_cli
  granular/main.cpp
  granular/cmd_run.cpp
  granular/cmd_bench.cpp
)
set_target_properties(granular_cli PROPERTIES OUTPUT_NAME granular)
target_link_libraries(granular_cli PRIVATE granular::granular CLI11::CLI11 nlohmann_json::nlohmann_json)
install(TARGETS granular_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
