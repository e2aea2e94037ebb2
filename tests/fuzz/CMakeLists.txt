# libFuzzer targets (clang only; GRANULAR_FUZZ=ON adds the sanitizer flags to
# every target of the build, so the readers themselves are instrumented).
# run-tests.sh builds them in build-san/ (with the sanitizer tests) and runs
# each for a fixed time on a seed corpus made from the shipped scenes and a
# small recorded run (docs/reliability.md, "Sanitizers and fuzzing").
function(granular_fuzzer name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE granular::granular granular::io hdf5::hdf5 ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endfunction()

granular_fuzzer(fuzz_scene)
granular_fuzzer(fuzz_stream)
granular_fuzzer(fuzz_checkpoint)
granular_fuzzer(fuzz_results granular::estimators)
add_custom_target(fuzzers DEPENDS fuzz_scene fuzz_stream fuzz_checkpoint fuzz_results)
