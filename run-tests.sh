#!/usr/bin/env bash
# granular — the whole test suite: unit, physics validation, tools, and a
# custom driver built against the installed CMake package. Run ./setup.sh first.
set -euo pipefail
cd "$(dirname "$0")"
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}

cmake --build "$BUILD_DIR" -j "$JOBS"
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$JOBS"

# The installed package: install into a staging prefix, build the example
# driver against it with find_package(granular), and run it.
STAGE="$PWD/$BUILD_DIR/stage"
cmake --install "$BUILD_DIR" --prefix "$STAGE" >/dev/null
cmake -S examples/custom_driver -B "$BUILD_DIR/custom_driver" -G Ninja \
  -DCMAKE_PREFIX_PATH="$STAGE" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR/custom_driver" >/dev/null
"$BUILD_DIR/custom_driver/custom_driver" "$STAGE/share/granular/scenes/chute-w50-mu0.9-p0.5.toml" 200000

# The installed command at the staging prefix (relative RPATH, its scenes and
# scripts found beside it): run with estimators, fit, report.
G="$STAGE/bin/granular"
W="$BUILD_DIR/stage-run"
rm -rf "$W" && mkdir -p "$W"
"$G" --version
"$G" run "$STAGE/share/granular/scenes/chute-w50-mu0.9-p0.5.toml" --transient 3e5 --collisions 3e5 -q \
  --estimators profiles,stress,energy,free-times --set slices=100 --out "$W/results.h5" >/dev/null
"$G" fit "$W/results.h5" --quick --json "$W/fit.json" >/dev/null
"$G" report "$W/results.h5" --fit "$W/fit.json" --quick --out "$W/report" >/dev/null
test -s "$W/report/table.json"
echo "== installed command: run, fit, report at $STAGE"

# A plug-in estimator built against the installed package
# (examples/estimator_plugin), loaded by the installed command: online in
# `run`, offline in `estimate` on the recorded stream, and by the search path
# in `merge` of the two results.
cmake -S examples/estimator_plugin -B "$BUILD_DIR/estimator_plugin" -G Ninja \
  -DCMAKE_PREFIX_PATH="$STAGE" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR/estimator_plugin" >/dev/null
P="$BUILD_DIR/estimator_plugin/libsieve_impact.so"
"$G" run "$STAGE/share/granular/scenes/chute-w50-mu0.9-p0.5.toml" --transient 3e5 --collisions 3e5 -q \
  --plugin "$P" --estimators sieve-impact --set window=0.1 --record "$W/plugin-run.h5" --out "$W/plugin-a.h5" >/dev/null 2>&1
"$G" estimate "$W/plugin-run.h5" --plugin "$P" --estimators sieve-impact --set window=0.1 -q \
  --out "$W/plugin-b.h5" >/dev/null 2>&1
GRANULAR_PLUGIN_PATH="$BUILD_DIR/estimator_plugin" "$G" merge "$W/plugin-a.h5" "$W/plugin-b.h5" \
  --out "$W/plugin-ab.h5" >/dev/null
if "$G" merge "$W/plugin-a.h5" --out "$W/plugin-x.h5" 2>/dev/null; then
  echo "merge of a plug-in's results without the plug-in should fail" >&2; exit 1
fi
echo "== plug-in estimator: run, estimate, merge with the installed command"

# Validation tests of a user's own, built against the installed package with
# granular::testing (examples/validation_test).
cmake -S examples/validation_test -B "$BUILD_DIR/validation_test" -G Ninja \
  -DCMAKE_PREFIX_PATH="$STAGE" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR/validation_test" >/dev/null
"$BUILD_DIR/validation_test/validation_test" --gtest_brief=1
echo "== validation tests against the installed granular::testing"
# Sanitizers (docs/reliability.md, "Sanitizers and fuzzing"): the unit and
# stream tests built with ASan + UBSan (-O1, asserts on) in build-asan/, and
# the libFuzzer targets (clang) built in build-fuzz/ and run FUZZ_SECONDS each
# on seeds made from the shipped files. On by default (CI); GRANULAR_SANITIZERS=0
# skips both for a quick local run.
if [[ "${GRANULAR_SANITIZERS:-1}" != 0 ]]; then
  LAUNCHER=()
  if command -v ccache >/dev/null; then LAUNCHER=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache); fi
  ASAN_DIR=${ASAN_DIR:-build-asan}
  cmake -S . -B "$ASAN_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS_DEBUG="-O1 -g" \
    -DCMAKE_C_FLAGS_DEBUG="-O1 -g" -DGRANULAR_SANITIZE=ON "${LAUNCHER[@]}" >/dev/null
  SAN_TESTS=(scene_test engine_edge_test estimator_blocking_test estimator_conformance_test stream_test)
  cmake --build "$ASAN_DIR" -j "$JOBS" --target granular_cli "${SAN_TESTS[@]}"
  for t in "${SAN_TESTS[@]}"; do
    ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
      "$ASAN_DIR/tests/$t" --gtest_brief=1
  done
  echo "== ASan/UBSan: ${SAN_TESTS[*]} passed"

  FUZZ_DIR=${FUZZ_DIR:-build-fuzz}
  CC=clang CXX=clang++ cmake -S . -B "$FUZZ_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS_DEBUG="-O1 -g" \
    -DCMAKE_C_FLAGS_DEBUG="-O1 -g" -DGRANULAR_FUZZ=ON -DGRANULAR_BUILD_TESTS=OFF -DGRANULAR_BUILD_TOOLS=OFF \
    "${LAUNCHER[@]}" >/dev/null
  cmake --build "$FUZZ_DIR" -j "$JOBS" --target fuzzers
  tests/fuzz/run-fuzzers.sh "$BUILD_DIR/tools/granular" "$FUZZ_DIR" "${FUZZ_SECONDS:-20}"
  echo "== fuzzing: no finding"
fi
echo "== all tests passed"
