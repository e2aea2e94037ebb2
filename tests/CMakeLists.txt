include(GoogleTest)

# One helper builds every test binary. LABELS lets ctest -L select groups
# (unit, physics, slow).
function(granular_test name)
  cmake_parse_arguments(T "" "LABEL;TIMEOUT" "SOURCES" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE granular::granular GTest::gtest_main GSL::gsl)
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
if(TARGET granular_cli)  # the `granular` command, run end to end
  granular_test(cli_test SOURCES cli_test.cpp)
  target_link_libraries(cli_test PRIVATE nlohmann_json::nlohmann_json)
  add_dependencies(cli_test granular_cli)
endif()
